"""The wheel's modes found in its floor, before any fit: the start values of :func:`~.wheel_mode_fit.fit_modes`.

From each segment's excess over a robust baseline (the median floor over speed, points that stand above it clipped),
the peaks of at least ``MIN_PEAK_DB`` and ``MIN_PEAK_Z`` standard deviations, each between its bands by a parabola:

* a rocking mode first: a pair of branches ``f_forward(nu), f_backward(nu)`` with ``f_forward f_backward = f0^2``,
  found by a search over ``f0`` and the gyroscopic ratio ``a`` that counts the peaks both branches explain where
  they are well apart (at a quarter of the speeds at least, on one channel at least), then ``f0, a`` by least
  squares to those peaks; a pair that does not split over the measured speeds is no whirl;
* then translation modes: a peak at one frequency at most speeds, which does not move with speed.

Each mode's damping is the median half-power width of its peaks, its share of a channel the height it needs there;
it is started only on the channels where it shows.
"""

from __future__ import annotations

import numpy as np
from scipy import optimize, signal as sps

from .wheel_modes import WHIRLS, WheelMode, whirl_frequency

MIN_PEAK_DB = 3.0
MIN_PEAK_Z = 5.0
#: A peak counts for a mode's branch within this fraction of its frequency (two of the floor's log bands).
MATCH = 0.03
#: Channels each kind of mode is looked for and passes.
MODE_CHANNELS = {"whirl": ("radial_force", "rocking_moment"), "axial": ("axial_force",),
                 "radial": ("radial_force", "rocking_moment")}
_START_DAMPING = 0.02
#: A second rocking mode is sought only this far (in log frequency) from the first.
SECOND_ROCKING = 0.2
#: A translation mode's peak moves less than this with speed [Hz per rev/s]; a whirl's branch moves by a / 2.
MAX_SLOPE = 0.1
#: A peak wider than this damping ratio is no mode: a bump of the source's spectrum.
MAX_DAMPING = 0.15


def baseline_at(knots_f, knot_logs, f):
    return np.interp(np.log(f), np.log(knots_f), knot_logs)


def initial_baseline(freq, floors, knots_f):
    """Log-ASD at the knots of a robust fit to the median floor over speed (iteratively clipping the modes)."""
    med = np.log(np.sqrt(np.nanmedian(floors, axis=0)))
    ok = np.isfinite(med)
    keep = ok.copy()
    coef = np.zeros(knots_f.size)
    for _ in range(5):
        basis = np.stack([baseline_at(knots_f, np.eye(knots_f.size)[k], freq[keep]) for k in range(knots_f.size)], 1)
        coef, *_ = np.linalg.lstsq(basis, med[keep], rcond=None)
        fit = baseline_at(knots_f, coef, freq)
        keep = ok & (med - fit < 0.2)                    # 1.7 dB above: a mode, left out
    return coef


def _peaks(freq, excess_db, weight):
    """Frequencies and heights [dB] of the peaks of ``excess_db`` (m,) above ``MIN_PEAK_DB`` and above
    ``MIN_PEAK_Z`` standard deviations of the band's own estimate (``1 / weight`` [dB])."""
    ok = np.isfinite(excess_db)
    e = np.where(ok, excess_db, -99)
    idx, props = sps.find_peaks(e, height=MIN_PEAK_DB, prominence=MIN_PEAK_DB / 2)
    keep = excess_db[idx] * weight[idx] > MIN_PEAK_Z
    idx = idx[keep]
    # each peak's frequency between the bands: a parabola through the three in log frequency
    inner = (idx > 0) & (idx < freq.size - 1)
    f = freq[idx].astype(float)
    a, b, c = e[idx[inner] - 1], e[idx[inner]], e[idx[inner] + 1]
    curvature = a - 2 * b + c
    shift = np.where(curvature < 0, 0.5 * (a - c) / np.where(curvature < 0, curvature, -1), 0.0)
    step = np.log(freq[idx[inner] + 1] / freq[idx[inner]])
    f[inner] = freq[idx[inner]] * np.exp(np.clip(shift, -0.5, 0.5) * step)
    return f, props["peak_heights"][keep]


def _start_gain(height_db, zeta):
    """A mode's share from the height of its peak in the floor: ``|1 + g rho|`` at the mode is about
    ``sqrt(1 + g^2 / 4 zeta^2)``."""
    amp = 10 ** (height_db / 20)
    return float(np.clip(2 * zeta * np.sqrt(max(amp**2 - 1, 0.05)), 0.02, 5.0))


def _half_power(freq, excess_db, f0):
    """The damping ratio of the peak of ``excess_db`` (m,) near ``f0`` from its half-power width, or None."""
    ok = np.isfinite(excess_db)
    if np.sum(ok) < 5:
        return None
    f, e = freq[ok], excess_db[ok]
    k = int(np.argmin(np.abs(f - f0)))
    lo, hi = max(k - 3, 0), min(k + 4, f.size)
    k = lo + int(np.argmax(e[lo:hi]))
    level = e[k] - 3.0
    if e[k] < MIN_PEAK_DB + 3:
        return None
    left = k
    while left > 0 and e[left] > level:
        left -= 1
    right = k
    while right < f.size - 1 and e[right] > level:
        right += 1
    if left == 0 or right == f.size - 1:
        return None
    interp = lambda a, b: np.exp(np.interp(level, sorted([e[a], e[b]]), np.log([f[a], f[b]][:: 1 if e[a] < e[b]  # noqa: E731
                                                                                      else -1])))
    width = interp(right, right - 1) - interp(left, left + 1)
    return float(np.clip(width / (2 * f[k]), 2e-4, 0.3)) if width > 0 else None


def find_modes(speeds, freq, excess, weights, channels):
    """Initial modes (transmission ``"mount"``) from each segment's excess over the baseline, ``excess[c]``
    (b, m) in dB."""
    peaks = {c: [_peaks(freq, excess[c][j], weights[c][j]) for j in range(speeds.size)] for c in channels}
    used = {c: [np.zeros(p[0].size, bool) for p in peaks[c]] for c in channels}
    modes = []

    def match(c, predicted):
        """Per segment: index of the unused peak within MATCH of predicted (b,), or -1."""
        out = np.full(speeds.size, -1)
        for j in range(speeds.size):
            f, _ = peaks[c][j]
            if f.size:
                k = int(np.argmin(np.abs(f - predicted[j])))
                if abs(f[k] - predicted[j]) < MATCH * predicted[j] and not used[c][j][k]:
                    out[j] = k
        return out

    def claim(c, hits):
        heights = [peaks[c][j][1][k] for j, k in enumerate(hits) if k >= 0]
        for j, k in enumerate(hits):
            if k >= 0:
                used[c][j][k] = True
        return float(np.median(heights)) if heights else None

    # rocking modes first, a pair of branches that move with speed; then translation modes, which do not
    whirl_channels = [c for c in MODE_CHANNELS["whirl"] if c in channels]
    f0_grid = np.geomspace(freq[0], freq[-1], int(np.log(freq[-1] / freq[0]) / 0.005))
    a_grid = np.linspace(0.05, 3.0, 60)
    for _ in range(2 if whirl_channels else 0):
        score = np.zeros((f0_grid.size, a_grid.size))
        best_channel = np.zeros((f0_grid.size, a_grid.size))
        branch_score = [np.zeros((f0_grid.size, a_grid.size)), np.zeros((f0_grid.size, a_grid.size))]
        for c in whirl_channels:
            width = max(max(p[0].size for p in peaks[c]), 1)
            free = np.full((speeds.size, width), np.nan)
            for j, (f, _) in enumerate(peaks[c]):
                free[j, :f.size] = np.where(used[c][j], np.nan, f)
            fwd = whirl_frequency("forward_whirl", f0_grid[:, None, None], a_grid[None, :, None], speeds[None, None, :])
            bwd = whirl_frequency("backward_whirl", f0_grid[:, None, None], a_grid[None, :, None], speeds[None, None, :])
            split = fwd / bwd - 1 > 4 * MATCH         # only where the two branches are well apart: else a fixed peak
            mine = np.zeros((f0_grid.size, a_grid.size))
            for n, pred in enumerate((fwd, bwd)):
                near = np.abs(free[None, None] - pred[..., None]) < MATCH * pred[..., None]
                hits = np.sum(np.any(near, axis=-1) & split, axis=-1)
                score += hits
                mine += hits
                branch_score[n] += hits
            best_channel = np.maximum(best_channel, mine)
        # both branches must show: a harmonic's line left in the floor moves with speed like a forward branch alone
        both = np.minimum(*branch_score) >= 0.25 * speeds.size
        score = np.where(both, score, 0)
        i, k = np.unravel_index(int(np.argmax(score)), score.shape)
        if best_channel[i, k] < 0.4 * speeds.size * 2:     # on one channel at least, both branches at most speeds
            break
        f0, a = _refine_whirl(float(f0_grid[i]), float(a_grid[k]), speeds,
                              [peaks[c] for c in whirl_channels], [used[c] for c in whirl_channels])
        top = float(np.max(speeds))
        if whirl_frequency("forward_whirl", f0, a, top) / whirl_frequency("backward_whirl", f0, a, top) - 1 < 4 * MATCH:
            break                                   # no splitting: a translation mode, found below
        if any(m.kind == "forward_whirl" and abs(np.log(m.frequency / f0)) < SECOND_ROCKING for m in modes):
            break                                   # the peaks a broad whirl left: the same rocking mode
        gains, zetas = {}, {}
        for kind in WHIRLS:
            branch = whirl_frequency(kind, f0, a, speeds)
            widths = [_half_power(freq, excess[c][j], branch[j]) for c in whirl_channels for j in range(speeds.size)]
            widths = [w for w in widths if w is not None]
            zetas[kind] = float(np.median(widths)) if widths else _START_DAMPING
        for c in whirl_channels:
            fw = claim(c, match(c, whirl_frequency("forward_whirl", f0, a, speeds)))
            bw = claim(c, match(c, whirl_frequency("backward_whirl", f0, a, speeds)))
            gains[c] = tuple(None if h is None else _start_gain(h, zetas[kind]) for h, kind in zip((fw, bw), WHIRLS))
        for n, kind in enumerate(WHIRLS):       # each whirl on the channels where it shows (both: the pair's)
            shares = {c: g[n] for c, g in gains.items() if g[n] is not None} or {
                c: g[1 - n] for c, g in gains.items() if g[1 - n] is not None}
            modes.append(WheelMode(kind, f0, zetas[kind], shares, a, "mount"))
    # translation modes: one frequency at most speeds
    for c in channels:
        pool = np.concatenate([p[0] for p in peaks[c]]) if peaks[c] else np.zeros(0)
        for f0 in np.sort(pool):
            hits = match(c, np.full(speeds.size, f0))
            if np.sum(hits >= 0) >= max(3, 0.5 * speeds.size):
                found = np.array([peaks[c][j][0][k] for j, k in enumerate(hits) if k >= 0])
                at = np.array([speeds[j] for j, k in enumerate(hits) if k >= 0])
                slope = np.polyfit(at, found, 1)[0] if np.ptp(at) > 0 else 0.0
                # one frequency at every speed: a whirl's branch moves by a / 2 per revolution per second or more
                if np.ptp(found) < 2 * MATCH * np.median(found) and abs(slope) < MAX_SLOPE:
                    f0 = float(np.median(found))
                    height = claim(c, hits)
                    kind = "axial" if c in ("axial_force", "axial_moment") else "radial"
                    zeta = _half_power(freq, np.nanmedian(excess[c], axis=0), f0)
                    if zeta is None or zeta > MAX_DAMPING:
                        continue                          # a bump, not a resonance
                    if not any(m.kind == kind and abs(m.frequency - f0) < MATCH * f0 for m in modes):
                        gains = {c: _start_gain(height, zeta)}      # the channels where it shows
                        modes.append(WheelMode(kind, f0, zeta, gains, 0.0, "mount"))
    return modes


def _refine_whirl(f0, a, speeds, peaks, used):
    """``(f0, a)`` by least squares of the whirl formula to the free peaks within ``MATCH`` of each branch."""
    rows = []
    for kind in WHIRLS:
        predicted = whirl_frequency(kind, f0, a, speeds)
        for p, u in zip(peaks, used):
            for j in range(speeds.size):
                f, _ = p[j]
                if f.size:
                    k = int(np.argmin(np.abs(f - predicted[j])))
                    if abs(f[k] - predicted[j]) < MATCH * predicted[j] and not u[j][k]:
                        rows.append((kind, speeds[j], f[k]))
    if len(rows) < 3:
        return f0, a

    def misfit(x):
        return np.array([np.log(whirl_frequency(kind, x[0], x[1], nu) / f) for kind, nu, f in rows])

    sol = optimize.least_squares(misfit, [f0, a], bounds=([0.5 * f0, 0.0], [2 * f0, 4.0]), loss="soft_l1",
                                 f_scale=0.005)
    return float(sol.x[0]), float(sol.x[1])
