"""A wheel's records as spectra against speed: segments of one speed, their PSDs, narrow peaks and floor.

Each record is carried into the wheel's frame (forces, and moments about the wheel's centre, on the axes
``e1, e2, e3`` with ``e3`` the spin axis). A constant-speed record is one segment; a run-up or run-down is
cut into segments of one speed step each. Per segment and axis:

* the PSD by Welch's method (Hann window, 50 % overlap, ``nperseg`` the largest power of two that leaves
  at least three averages);
* narrow peaks: a local maximum that stands above the local median of the PSD (the floor) by a factor
  whose chance in noise alone is below ``FALSE_ALARM`` over the whole band (the averaged periodogram over
  the floor is Gamma-distributed with shape ``dof / 2``), and above its neighbours four lines away by the
  same factor: a tone's Hann main lobe is two lines wide, a mode's hump in the floor is tens;
* each peak's frequency refined by maximising the record's Hann-weighted Fourier sum near it (a tone's
  frequency is then known to far better than a line);
* the floor: the PSD with every narrow peak cut out and bridged, averaged in log-spaced bands.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal, stats
from scipy.ndimage import median_filter

#: Per-band chance of a false peak in noise alone (over all lines of a segment's band).
FALSE_ALARM = 1e-3
_FLOOR_HALF_WIDTH = 24      # lines either side for the local median
_NEIGHBOUR = 4              # lines away for the narrowness test
_CUT = 4                    # lines either side of a peak cut from the floor


@dataclass(frozen=True)
class Segment:
    """A stretch of record at one speed: ``speed_hz`` [rev/s], ``time`` (n,), ``local`` (n, 6) wheel-frame wrench,
    ``angle`` (n,) [rad]; ``source`` names the record it came from."""

    speed_hz: float
    time: np.ndarray
    local: np.ndarray
    angle: np.ndarray
    source: str

    @property
    def duration(self) -> float:
        return float(self.time[-1] - self.time[0])


def wheel_frame(axis):
    """Unit vectors (3, 3) of the wheel's frame, rows ``e1, e2, e3``, ``e3`` along ``axis`` (as
    :meth:`~microvib.disturbance.wheel.WheelModel.frame`)."""
    e3 = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    trial = np.array([1.0, 0.0, 0.0]) if abs(e3[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = trial - e3 * (trial @ e3)
    e1 /= np.linalg.norm(e1)
    return np.stack([e1, np.cross(e3, e1), e3])


def to_wheel_frame(wrench, axis, centre):
    """A table's wrench (n, 6) about its origin as forces and moments about the wheel's ``centre`` on the wheel's
    axes: ``M_centre = M_origin - centre x F`` (a missing ``Mz`` stays missing only on ``e3`` when the axis is z)."""
    frame = wheel_frame(axis)
    force = wrench[:, :3]
    moment = wrench[:, 3:] - np.cross(np.asarray(centre, dtype=float), force)
    if np.any(np.isnan(moment)):
        if not np.allclose(np.abs(frame[2]), [0, 0, 1]):
            raise ValueError("a record without Mz needs the spin axis along the table's z")
        moment = np.where(np.isnan(moment), 0.0, moment)
        local = np.concatenate([force @ frame.T, moment @ frame.T], axis=1)
        local[:, 5] = np.nan
        return local
    return np.concatenate([force @ frame.T, moment @ frame.T], axis=1)


def segments_of(records, axis, centre, *, speed_step_hz=None):
    """Segments of one speed from records (:class:`~microvib.files.wheel_records.WheelRecord`): a steady record
    whole, a run in steps of ``speed_step_hz`` (its span over 20 by default)."""
    out = []
    for rec in records:
        local = to_wheel_frame(rec.wrench, axis, centre)
        nu = rec.speed / (2 * np.pi)
        if rec.steady:
            out.append(Segment(float(np.mean(nu)), rec.time, local, rec.angle, rec.path))
            continue
        step = speed_step_hz or np.ptp(nu) / 20
        edges = np.arange(nu.min(), nu.max() + step, step)
        which = np.clip(np.searchsorted(edges, nu, side="right") - 1, 0, max(edges.size - 2, 0))
        for b in range(max(edges.size - 1, 1)):
            rows = np.nonzero(which == b)[0]
            if rows.size >= 1024:
                out.append(Segment(float(np.mean(nu[rows])), rec.time[rows], local[rows], rec.angle[rows],
                                   rec.path))
    if not out:
        raise ValueError("no segment long enough to analyse")
    return sorted(out, key=lambda s: s.speed_hz)


def welch_length(n: int) -> int:
    """Largest power of two that leaves at least three half-overlapped Hann averages in ``n`` samples."""
    return int(2 ** np.floor(np.log2(max(n / 2, 16))))


@dataclass(frozen=True)
class SegmentSpectrum:
    """PSDs (m, 6) of a segment's wheel-frame axes at ``frequency`` (m,) [Hz]; ``dof`` of each line's estimate."""

    frequency: np.ndarray
    psd: np.ndarray
    dof: float


def spectrum(segment: Segment, nperseg: int) -> SegmentSpectrum:
    fs = 1.0 / (segment.time[1] - segment.time[0])
    data = np.nan_to_num(segment.local)
    f, p = signal.welch(data, fs=fs, window="hann", nperseg=nperseg, noverlap=nperseg // 2, axis=0)
    averages = (data.shape[0] - nperseg) // (nperseg // 2) + 1
    dof = 2 * averages * 0.9 if averages > 1 else 2.0        # Hann at 50 %: about 90 % of independent averages
    if np.any(np.isnan(segment.local[:, 5])):
        p[:, 5] = np.nan
    return SegmentSpectrum(f, p, dof)


def in_angle(segment: Segment):
    """``(samples per revolution, local (n, 6))``: the segment resampled onto a uniform grid of the wheel's angle
    (computed order tracking). In it a harmonic is a line at its order whether the speed is steady or sweeps."""
    theta = np.linspace(segment.angle[0], segment.angle[-1], segment.angle.size)
    local = np.nan_to_num(segment.local)
    resampled = np.stack([np.interp(theta, segment.angle, local[:, k]) for k in range(6)], axis=1)
    return 2 * np.pi / (theta[1] - theta[0]), resampled


def resample_in_angle(segment: Segment, data):
    """:func:`in_angle` of other samples ``data`` (n, 6) on the segment's own angle."""
    return in_angle(Segment(segment.speed_hz, segment.time, data, segment.angle, segment.source))


def local_floor(psd, dof: float):
    """The floor under a PSD's peaks (m,): its local median over ``2 * _FLOOR_HALF_WIDTH + 1`` lines, scaled
    to a mean (the median of a Gamma variable of shape ``k = dof / 2`` is about ``(1 - 1 / 9k)^3`` of its mean)."""
    k = dof / 2
    return median_filter(psd, size=2 * _FLOOR_HALF_WIDTH + 1, mode="nearest") / (1 - 1 / (9 * k)) ** 3


def peak_threshold(dof: float, lines: int) -> float:
    """Ratio to the floor that noise alone passes at a line with chance ``FALSE_ALARM / lines``."""
    return float(stats.gamma.isf(FALSE_ALARM / max(lines, 1), a=dof / 2, scale=2 / dof))


def narrow_peaks(frequency, psd, dof, band):
    """Indices of the narrow, significant peaks of ``psd`` inside ``band`` (see the module's tests)."""
    inside = (frequency >= band[0]) & (frequency <= band[1])
    floor = local_floor(psd, dof)
    tau = peak_threshold(dof, int(np.sum(inside)))
    k = np.arange(_NEIGHBOUR, psd.size - _NEIGHBOUR)
    local_max = (psd[k] >= psd[k - 1]) & (psd[k] >= psd[k + 1])
    neighbours = np.maximum(psd[k - _NEIGHBOUR], psd[k + _NEIGHBOUR])
    keep = local_max & inside[k] & (psd[k] > tau * floor[k]) & (psd[k] > tau * neighbours)
    return k[keep], psd[k[keep]] / floor[k[keep]]


def zoomed_spectrum(values, fs: float, pad: int = 8):
    """``(frequency, |X|)`` of the Hann-weighted record zero-padded ``pad`` times: a fine grid on which a tone's
    peak is found to a small part of a line (:func:`refine_peak`)."""
    n = values.size
    x = np.hanning(n) * (values - values.mean())
    return np.fft.rfftfreq(pad * n, 1.0 / fs), np.abs(np.fft.rfft(x, pad * n))


def refine_peak(zoom, f0: float, half_width: float) -> float:
    """The frequency of the largest value of ``zoom = (frequency, |X|)`` within ``f0 +- half_width`` [Hz], refined by
    a parabola through the log magnitudes of its three grid points."""
    f, mag = zoom
    lo, hi = np.searchsorted(f, [f0 - half_width, f0 + half_width])
    if hi - lo < 3:
        return float(f0)
    k = lo + int(np.argmax(mag[lo:hi]))
    if not 0 < k < f.size - 1:
        return float(f[k])
    a, b, c = np.log(mag[k - 1:k + 2] + 1e-300)
    curvature = a - 2 * b + c
    return float(f[k] + 0.5 * (f[1] - f[0]) * (a - c) / curvature) if curvature < 0 else float(f[k])


def floor_of(frequency, psd, peaks, cut: int = _CUT, side: int = 6, gaps: bool = False):
    """The PSD (m,) with the lines within ``cut`` of each peak in ``peaks`` bridged: the floor. Each stretch of cut
    lines is bridged log-linearly between the means of the ``side`` uncut lines either side of it (not between two
    single lines, whose scatter at a few averages would tilt the whole bridge). With ``gaps`` the cut lines are NaN
    instead: a fit that leaves them out is not biased where a tone sits on a sharp mode's peak, which a bridge
    would cut off."""
    mask = np.zeros(psd.size, dtype=bool)
    for p in peaks:
        mask[max(p - cut, 0):p + cut + 1] = True
    if not np.any(~mask):
        return psd.copy()
    out = psd.copy()
    if gaps:
        out[mask] = np.nan
        return out
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(int), [0]])))
    for lo, hi in zip(edges[::2], edges[1::2]):                       # cut stretches [lo, hi)
        left = np.arange(max(lo - side, 0), lo)
        right = np.arange(hi, min(hi + side, psd.size))
        left, right = left[~mask[left]], right[~mask[right]]
        anchors = [(np.mean(frequency[k]), np.log(max(np.mean(psd[k]), 1e-300))) for k in (left, right) if k.size]
        if not anchors:
            continue
        if len(anchors) == 1:
            out[lo:hi] = np.exp(anchors[0][1])
        else:
            (f1, v1), (f2, v2) = anchors
            out[lo:hi] = np.exp(np.interp(frequency[lo:hi], [f1, f2], [v1, v2]))
    return out


def log_bands(frequency, values, edges, counts: bool = False):
    """Mean of ``values`` (m, ...) over the lines in each band between ``edges``, NaN lines left out; NaN for a band
    with none. With ``counts``, also how many lines each mean holds."""
    which = np.searchsorted(edges, frequency, side="right") - 1
    out = np.full((edges.size - 1,) + values.shape[1:], np.nan)
    held = np.zeros((edges.size - 1,) + values.shape[1:], dtype=int)
    for b in range(edges.size - 1):
        rows = which == b
        if np.any(rows):
            valid = np.isfinite(values[rows])
            held[b] = np.sum(valid, axis=0)
            with np.errstate(invalid="ignore"):
                out[b] = np.where(held[b] > 0, np.nansum(values[rows], axis=0) / np.maximum(held[b], 1), np.nan)
    return (out, held) if counts else out
