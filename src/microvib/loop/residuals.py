"""What a fit's residual says: the delay that aligns two responses, and the structure a model lacks.

:func:`coarse_delay` finds a delay of tens of samples, far outside a local fit's reach, from the phase of the
measured response against the model's; :func:`residual_structure` reads a resonance, a delay or a gain trend
off ``H_measured / H_model``.
"""

from __future__ import annotations

import numpy as np

#: The coarse delay search covers +- this [s] (and at most 0.45 over the line spacing).
MAX_COARSE_DELAY = 0.05


def coarse_delay(f, H_measured, H_model, weight, max_delay: float = MAX_COARSE_DELAY) -> float:
    """The delay [s] that best aligns a measured response with a model's, line by line.

    Per line the complex ratio ``r(f)`` of the measured to the model (least squares over the 36 elements,
    weighted); the delay maximises ``|sum_f c(f) r(f) exp(i 2 pi f tau)|`` (``c`` the line's weight), a
    search over a grid of steps of a tenth of the highest line's period within ``+-max_delay`` (and 0.45
    over the line spacing, past which the lines alias), refined by a parabola through the best three.
    """
    w2 = weight**2
    num = np.sum(np.conj(H_model) * H_measured * w2, axis=(1, 2))
    den = np.sum(np.abs(H_model) ** 2 * w2, axis=(1, 2))
    good = den > 0
    f, r, c = f[good], num[good] / den[good], den[good]
    if f.size < 2:
        return 0.0
    spacing = float(np.min(np.diff(np.sort(f)))) if f.size > 1 else 1.0
    reach = min(max_delay, 0.45 / max(spacing, 1e-9))
    step = 0.1 / float(np.max(f))
    grid = np.arange(-reach, reach + step, step)
    score = np.abs(np.exp(2j * np.pi * np.outer(grid, f)) @ (c * r))
    k = int(np.argmax(score))
    if 0 < k < grid.size - 1:
        a, b, d = score[k - 1], score[k], score[k + 1]
        denom = a - 2 * b + d
        if denom < 0:
            return float(grid[k] + 0.5 * step * (a - d) / denom)
    return float(grid[k])


def residual_structure(f, H_measured, H_model, weight) -> dict:
    """What the residual ``H_m / H`` shows that the model lacks: a resonance, a delay, a gain trend.

    The per-line ratio ``r(f)`` (as :func:`coarse_delay`'s) should be 1 within the noise. It is tested for
    a second-order transmission ``g w_m^2 / (w_m^2 - w^2 + 2 i zeta w_m w)`` (a mount or sensor resonance,
    searched over frequency and damping ratio), a linear phase (a delay) and a linear trend of ``|r|``;
    each is reported where it explains most of the residual beyond the noise.

    Returns
    -------
    dict
        ``resonance``: (frequency [Hz], damping ratio) or None; ``delay_s``; ``gain_trend`` (relative
        change of ``|r|`` over the band); ``noise`` (the ratio's scatter from line to line); ``messages``.
    """
    w2 = weight**2
    num = np.sum(np.conj(H_model) * H_measured * w2, axis=(1, 2))
    den = np.sum(np.abs(H_model) ** 2 * w2, axis=(1, 2))
    r = num / den
    out = {"resonance": None, "delay_s": 0.0, "gain_trend": 0.0, "noise": 0.0, "messages": []}
    if f.size < 8:
        return out
    noise = float(np.median(np.abs(np.diff(r)))) / np.sqrt(2) + 1e-12    # line-to-line scatter
    out["noise"] = noise
    deviation = r - np.mean(r)
    excess = float(np.sqrt(np.mean(np.abs(r - 1) ** 2)))
    if excess < 4 * noise:
        return out
    # a resonance: the best second-order transmission (with a complex gain) over a grid
    best = None
    base = float(np.sum(np.abs(deviation) ** 2))
    for fm in np.geomspace(max(f.min() * 0.5, 1.0), f.max() * 2.0, 80):
        for zeta in (0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.4):
            w, wm = 2 * np.pi * f, 2 * np.pi * fm
            T = wm**2 / (wm**2 - w**2 + 2j * zeta * wm * w)
            design = np.stack([T, np.ones_like(T)], axis=1)
            coef, *_ = np.linalg.lstsq(design, r, rcond=None)
            left = float(np.sum(np.abs(r - design @ coef) ** 2))
            if best is None or left < best[0]:
                best = (left, fm, zeta, coef)
    left, fm, zeta, coef = best
    if left < 0.2 * base and abs(coef[0]) > 0.2 * abs(coef[1] + coef[0]) and f.min() <= fm * 1.2 \
            and fm <= f.max() * 1.5:
        out["resonance"] = (float(fm), float(zeta))
        out["messages"].append(f"the residual shows a resonance near {fm:.4g} Hz (damping ratio ~{zeta:g}) that the "
                               "model lacks: a mount or transducer resonance; declare it in [measurement] "
                               "(mount_frequency, mount_damping_ratio)")
    slope = np.polyfit(f, np.unwrap(np.angle(r)), 1)[0]
    delay = -slope / (2 * np.pi)
    if abs(slope) * float(np.ptp(f)) > max(10 * noise, 0.01):
        out["delay_s"] = float(delay)
        out["messages"].append(f"the residual's phase falls linearly: a delay of {1e3 * delay:.3g} ms the model "
                               "lacks")
    trend = np.polyfit(f, np.abs(r), 1)[0] * float(np.ptp(f))
    if abs(trend) > max(10 * noise, 0.01) and out["resonance"] is None:
        out["gain_trend"] = float(trend)
        out["messages"].append(f"the residual's magnitude changes by {100 * trend:+.3g} % over "
                               f"{f.min():.4g}-{f.max():.4g} Hz: a gain trend the model lacks (a filter in the "
                               "drive or the acquisition?)")
    return out
