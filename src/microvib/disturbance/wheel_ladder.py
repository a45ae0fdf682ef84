"""A harmonic over a whole ladder of speeds at once: its detection, its order, its coefficient.

A harmonic too weak to stand out of any one record still builds up over a ladder of them: at order ``h`` every
segment ``j`` (speed ``nu_j``) holds it at ``h nu_j``, with an amplitude the model predicts up to ``C``:
``C Omega_j^2 |T_c(h nu_j, nu_j)|`` (:mod:`.wheel_modes`). In the wheel's angle (computed order tracking:
:func:`~.wheel_spectra.in_angle`) the harmonic is a line at ``h`` in every segment, whatever its speed.

Detection
---------
Per segment, channel and order, the Hann-windowed Fourier sum of the segment in angle, ``X_j(h)`` (for a rotating
channel of ``x_1 + i x_2``: its part that rotates forward, where the model's harmonics are), over what noise puts
there, ``E|X|^2 = S(h nu_j) f_s sum(w^2) / 2`` per axis (``S`` the floor's one-sided PSD): in noise alone
``Z_j = |X_j|^2 / E|X|^2`` is exponential with mean 1. The ladder's statistic is the matched sum

    ``Z(h) = sum_j w_j Z_j(h)``,   ``w_j`` proportional to the harmonic's own ``|X_j|^2 / E|X|^2`` for ``C = 1``,

so that the segments where a harmonic of this order would stand out most count most (the fastest, and those
where a mode carries it). In noise ``Z`` is a weighted sum of independent unit exponentials: its tail
probability is computed by the Lugannani-Rice saddlepoint approximation (:func:`weighted_exponential_sf`, within
a few percent of the exact law in the far tail). A channel's orders are searched on a grid a quarter of the
finest segment's resolution ``1 / (T nu)``; a peak is a harmonic when its tail probability is below
``FALSE_HARMONIC`` over the number of resolution cells searched (Bonferroni): the chance that noise alone puts
a harmonic in a channel is at most ``FALSE_HARMONIC``. A harmonic known from one channel is sought in another at
its order alone, with the chance ``FALSE_CHANNEL``.

Coefficient
-----------
With the harmonic's phasors ``P_j`` fitted by least squares in each segment (all harmonics together), ``|P_j|``
is Rice-distributed about ``C m_j``, ``m_j = Omega_j^2 |T_c|``, with ``sigma_j`` per quadrature. ``C`` is its
maximum-likelihood value (:func:`rice_fit`): unlike a least-squares fit of ``|P_j|``, it is not biased up by the
segments where the harmonic is near the noise. Its standard error is from the likelihood's curvature. The
harmonic's ladder SNR is ``C sqrt(sum m_j^2 / sigma_j^2)``: its amplitude's signal to noise summed in
quadrature over the speeds.
"""

from __future__ import annotations

import numpy as np
from scipy import optimize, special
from scipy.signal import windows as sps_windows

#: Chance that noise alone makes a harmonic anywhere in a channel's order range.
FALSE_HARMONIC = 1e-3
#: Chance that noise alone puts a harmonic found elsewhere on a channel, per harmonic and channel.
FALSE_CHANNEL = 1e-5
#: Grid steps per order resolution of the finest segment.
GRID_PER_RESOLUTION = 4
#: Zero padding of each segment's Fourier sum (the grid is then interpolated).
PAD = 4
#: A peak within this many resolution widths of one whose statistic is ``GUARD_RATIO`` times larger is not searched
#: as a harmonic of its own on that pass.
GUARD, GUARD_RATIO = 4.0, 100.0
#: Share of a segment tapered by the Tukey window of the search on what the harmonics found leave.
TUKEY_TAPER = 0.25


def weighted_exponential_sf(s, weights):
    """``P(sum_i w_i E_i > s)`` for independent unit exponentials ``E_i``: the Lugannani-Rice saddlepoint
    approximation.

    Parameters
    ----------
    s : ndarray (m,)
    weights : ndarray (k, m)
        Non-negative; each column one sum (zeros ignored).

    Returns (m,) tail probabilities (1 where ``s`` is at or below the mean: the test only looks above it).
    """
    s = np.atleast_1d(np.asarray(s, dtype=float))
    w = np.asarray(weights, dtype=float).reshape(-1, s.size)
    mean = w.sum(axis=0)
    top = w.max(axis=0)
    out = np.ones_like(s)
    upper = s > mean * (1 + 1e-9)
    if not np.any(upper):
        return out
    s_u, w_u, top_u = s[upper], w[:, upper], top[upper]
    # K'(t) = sum w / (1 - w t) = s has its root in (0, 1 / max w): bisect on v = t max w in (0, 1)
    lo, hi = np.zeros_like(s_u), np.ones_like(s_u)
    for _ in range(80):
        v = 0.5 * (lo + hi)
        t = v / top_u
        slope = np.sum(w_u / (1 - w_u * t), axis=0)
        above = slope > s_u
        hi = np.where(above, v, hi)
        lo = np.where(above, lo, v)
    t = 0.5 * (lo + hi) / top_u
    one = 1 - w_u * t
    cgf = -np.sum(np.log(one), axis=0)
    k2 = np.sum((w_u / one) ** 2, axis=0)
    r = np.sqrt(np.maximum(2 * (t * s_u - cgf), 1e-300))
    q = t * np.sqrt(k2)
    out[upper] = np.clip(special.ndtr(-r) + np.exp(-0.5 * r**2) / np.sqrt(2 * np.pi) * (1 / q - 1 / r), 0.0, 1.0)
    return out


def rice_fit(amplitude, model, sigma):
    """Maximum-likelihood ``C`` of ``|P_j| ~ Rice(C m_j, sigma_j)``, with its standard error and the ladder SNR.

    Parameters
    ----------
    amplitude, model, sigma : ndarray (b,)
        ``|P_j|``, ``m_j`` and the per-quadrature noise; entries that are not finite or have ``sigma <= 0`` or
        ``m <= 0`` are left out.

    Returns ``(C, sigma_C, snr, log-likelihood ratio against C = 0)``.
    """
    a, m, s = (np.asarray(v, dtype=float) for v in (amplitude, model, sigma))
    ok = np.isfinite(a) & np.isfinite(m) & (s > 0) & (m > 0)
    a, m, s = a[ok], m[ok], s[ok]
    if a.size == 0:
        return 0.0, np.inf, 0.0, 0.0

    def nll(c):
        x = a * c * m / s**2
        return -np.sum(np.log(special.i0e(x)) + x - (c * m) ** 2 / (2 * s**2))

    info = np.sum(m**2 / s**2)
    # least squares of the bias-corrected power as the start: E|P|^2 = C^2 m^2 + 2 sigma^2
    power = np.sum((a**2 - 2 * s**2) * m**2 / s**4) / np.sum(m**4 / s**4)
    c0 = np.sqrt(max(power, 0.0))
    span = max(c0, 3 / np.sqrt(info)) * 4
    res = optimize.minimize_scalar(nll, bounds=(0.0, span), method="bounded",
                                   options={"xatol": 1e-10 * span})
    c = float(res.x)
    h = max(c, 1 / np.sqrt(info)) * 1e-3
    curvature = (nll(c + h) - 2 * nll(c) + nll(c - h)) / h**2      # the likelihood is even in C
    if not curvature > 0:
        curvature = info                             # the Gaussian limit
    return c, float(1 / np.sqrt(curvature)), float(c * np.sqrt(info)), float(nll(0.0) - res.fun)


class OrderSpectra:
    """Each segment's Hann-windowed, zero-padded Fourier sums in the wheel's angle, per channel (module's detection).

    Parameters
    ----------
    segments : list of :class:`~.wheel_spectra.Segment`
    channels : list of str
    data : list of ndarray (n_j, 6), optional
        What to transform instead of each segment's own ``local`` (a residual, say).
    window : {"hann", "tukey"}
        Hann where strong harmonics are still in the data (its side lobes fall fast); a Tukey window tapered
        over a quarter of the segment where what is left of them is the floor: it loses 0.4 dB of a tone's SNR
        where Hann loses 1.8 dB, and its side lobes, like Hann's, fall as ``1 / k^3``, so that a mode's peak does
        not leak into a floor tens of decibels under it far away (a rectangle's fall as ``1 / k``).
    """

    def __init__(self, segments, channels, data=None, window="hann"):
        from .wheel_channels import CHANNEL_AXES
        from .wheel_spectra import in_angle, resample_in_angle

        self.speeds = np.array([s.speed_hz for s in segments])
        self.revolutions = np.array([abs(s.angle[-1] - s.angle[0]) / (2 * np.pi) for s in segments])
        self.channels = list(channels)
        self.entries = []
        for j, seg in enumerate(segments):
            per_rev, local = in_angle(seg) if data is None else resample_in_angle(seg, data[j])
            n = local.shape[0]
            w = np.hanning(n + 2)[1:-1] if window == "hann" else sps_windows.tukey(n, TUKEY_TAPER)
            size = 1 << int(np.ceil(np.log2(PAD * n)))
            power = {}
            for c in self.channels:
                axes = CHANNEL_AXES[c]
                if len(axes) == 2:
                    x = np.fft.fft(w * (local[:, axes[0]] + 1j * local[:, axes[1]]), size)[: size // 2]
                else:
                    x = np.fft.rfft(w * local[:, axes[0]], size)
                power[c] = (x.real**2 + x.imag**2).astype(np.float64)
            self.entries.append({"per_rev": per_rev, "order_per_bin": per_rev / size, "sum_w": float(w.sum()),
                                 "sum_w2": float(np.sum(w**2)), "power": power,
                                 "fs": per_rev * seg.speed_hz})

    def statistic(self, channel, orders, floor_psd, gain, band):
        """``(Z (m,), weights (k, m), expected SNR^2 per unit C, (k, m))`` of the module's matched statistic at
        ``orders`` (m,).

        ``floor_psd(channel, f, j)`` is the floor's one-sided PSD per axis at ``f`` [Hz] in segment ``j``;
        ``gain(channel, f, j)`` the harmonic's ``Omega_j^2 |T_c|`` there for ``C = 1``.
        """
        from .wheel_channels import ROTATING_CHANNELS

        rotating = channel in ROTATING_CHANNELS
        k, m = len(self.entries), orders.size
        z = np.zeros((k, m))
        lam = np.zeros((k, m))
        for j, e in enumerate(self.entries):
            f = orders * self.speeds[j]
            inside = (f >= band[0]) & (f <= band[1])
            if not np.any(inside):
                continue
            pos = orders[inside] / e["order_per_bin"]
            power = e["power"][channel]
            value = np.interp(pos, np.arange(power.size), power)
            noise = floor_psd(channel, f[inside], j) * e["fs"] * e["sum_w2"] / 2 * (2 if rotating else 1)
            signal = (gain(channel, f[inside], j) * e["sum_w"] * (1.0 if rotating else 0.5)) ** 2
            z[j, inside] = value / noise
            lam[j, inside] = signal / noise
        total = lam.sum(axis=0)
        with np.errstate(invalid="ignore", divide="ignore"):
            weights = np.where(total > 0, lam / total, 0.0)
        return np.sum(weights * z, axis=0), weights, lam


def search_cells(speeds, revolutions, band, min_segments=3):
    """The resolution cells of a channel's order search: the integral over the orders searched of the finest
    resolution among the segments whose band holds the order (``1 / revolutions``): the number of independent
    orders noise could make a peak at."""
    speeds, revolutions = np.asarray(speeds, float), np.asarray(revolutions, float)
    top = np.sort(speeds)
    h_lo, h_hi = band[0] / top[-min_segments], band[1] / top[min_segments - 1]
    h = np.geomspace(h_lo, h_hi, 2000)
    inside = (h[:, None] * speeds[None, :] >= band[0]) & (h[:, None] * speeds[None, :] <= band[1])
    finest = np.max(np.where(inside, revolutions[None, :], 0.0), axis=1)
    return float(max(np.trapezoid(finest, h), 1.0))


def search_orders(spectra: OrderSpectra, channel, floor_psd, gain, band, *, min_segments=3,
                  chance=FALSE_HARMONIC, exclude=(), progress=None):
    """The orders of ``channel`` whose ladder statistic noise alone exceeds with less than ``chance`` over the
    channel's whole search (module's detection).

    Returns a list of ``(order, order_sigma, false_alarm, statistic, expected SNR^2 per unit C (k,))``,
    strongest first. ``exclude``: orders already known, whose peaks are not reported again.
    """
    from scipy import stats

    speeds = spectra.speeds
    top = np.sort(speeds)
    if top.size < min_segments:
        return []
    h_lo = band[0] / top[-min_segments]
    h_hi = band[1] / top[min_segments - 1]
    finest = float(np.max(spectra.revolutions))
    step = 1.0 / (GRID_PER_RESOLUTION * finest)
    cells = search_cells(spectra.speeds, spectra.revolutions, band, min_segments)
    threshold = chance / cells
    grid = np.arange(h_lo, h_hi + step, step)
    found = []
    chunk = 50000
    for start in range(0, grid.size, chunk):
        orders = grid[max(start - 1, 0): start + chunk + 1]
        z, weights, lam = spectra.statistic(channel, orders, floor_psd, gain, band)
        count = np.sum(weights > 0, axis=0)
        peak = np.zeros(orders.size, bool)
        peak[1:-1] = (z[1:-1] >= z[:-2]) & (z[1:-1] > z[2:]) & (count[1:-1] >= min_segments)
        idx = np.nonzero(peak)[0]
        if idx.size == 0:
            continue
        # the thinnest tail a sum over this many segments can have: a peak it does not make rare is no harmonic
        idx = idx[stats.gamma.sf(z[idx], a=count[idx], scale=1.0 / count[idx]) < threshold]
        if idx.size == 0:
            continue
        p = weighted_exponential_sf(z[idx], weights[:, idx])
        for i, pi in zip(idx[p < threshold], p[p < threshold]):
            a, b, c = z[i - 1], z[i], z[i + 1]
            curvature = a - 2 * b + c
            shift = 0.5 * (a - c) / curvature if curvature < 0 else 0.0
            order = float(orders[i] + np.clip(shift, -1, 1) * step)
            # Cramer-Rao of a tone's order over R revolutions at a (least-squares) SNR^2 of 2 lam:
            # var h = 3 / (4 pi^2 lam R^2); lam = C^2 lam(1), C^2 from E[Z] = 1 + C^2 sum(lam^2) / sum(lam)
            c2 = max(b - 1, 0.0) * np.sum(lam[:, i]) / max(np.sum(lam[:, i] ** 2), 1e-300)
            info = np.sum(4 * np.pi**2 * c2 * lam[:, i] * spectra.revolutions**2 / 3)
            found.append((order, float(1 / np.sqrt(max(info, 1e-30))), float(pi), float(b), lam[:, i]))
    found.sort(key=lambda x: -x[3])
    kept = []
    for entry in found:                     # one peak per harmonic: the strongest within its resolution
        width = 2.0 / np.average(spectra.revolutions, weights=np.maximum(entry[4], 1e-300))
        # and none in the skirt of a far stronger one: a harmonic whose amplitude changes across a segment (a
        # run's Omega^2, a mode it crosses) has side bands there; a real neighbour shows once the strong one is
        # subtracted (the search on what the harmonics found leave)
        skirt = [k for k in kept if abs(entry[0] - k[0]) <= GUARD * width and k[3] > GUARD_RATIO * entry[3]]
        if (not skirt and all(abs(entry[0] - k[0]) > width for k in kept)
                and all(abs(entry[0] - h) > width for h in exclude)):
            kept.append(entry)
    if progress:
        progress(f"{channel}: {len(kept)} orders over the ladder's noise (search {h_lo:.3g}-{h_hi:.4g}, "
                 f"{cells:.3g} cells)")
    return kept
