"""A wheel's floor as the fit reads it: per segment, the Welch PSD of each axis and of a rotating channel's two branches,
the harmonics' lines left out, in log bands; and the fitted floor tabulated for the ladder's statistics.

A rotating channel's branches are the two-sided PSD of ``x_1 + i x_2`` at ``+f`` (what rotates forward) and ``-f``
(backward), one axis' PSD each where the floor is isotropic (:mod:`.wheel_modes`). A harmonic's lines are left out of
the floor as gaps, not bridged: a bridge cuts off a sharp mode's peak where a tone sits on it. A run's segment is
searched in the wheel's angle, where a harmonic is narrow, and the lines its order sweeps are left out.
"""

from __future__ import annotations

import numpy as np
from scipy import signal

from .wheel_channels import CHANNEL_AXES, ROTATING_CHANNELS
from .wheel_mode_fit import series_channel
from .wheel_modes import amplification
from .wheel_spectra import floor_of, in_angle, log_bands, narrow_peaks

#: Log-spaced bands per decade in which the floor is fitted.
BANDS_PER_DECADE = 150
#: Log-spaced frequencies on which the fitted floor is tabulated per segment.
MODEL_GRID = 4000
#: Welch lines either side of the measured floor's local ratio to the model (:class:`FloorModel`).
LOCAL = 40
#: Lines of the coarse Welch spectrum left out either side of a harmonic (the same width in hertz at a finer one).
CUT_LINES = 4


def steady(seg) -> bool:
    """Whether a segment's speed is steady (within 0.2 % over it)."""
    return bool(np.ptp(np.gradient(seg.angle, seg.time)) <= 2e-3 * 2 * np.pi * seg.speed_hz)


class FloorModel:
    """The fitted floor and modes tabulated per segment: ``psd(channel, f, j)`` per axis and ``gain(channel, f, j)``,
    ``Omega_j^2 |T_c|``, for the ladder's statistics.

    With the measured floors (``frequency`` (m,), ``floors[c]`` (b, m)), the model's PSD is corrected by their
    local ratio to it, a running mean over ``2 LOCAL + 1`` Welch lines: where the model misses the floor (at a
    mode's sharp peak, say), the noise a harmonic is judged against is still the one measured there."""

    def __init__(self, mode_fit, speeds, band, frequency=None, floors=None):
        self.fit, self.speeds = mode_fit, speeds
        self.grid = np.geomspace(band[0], band[1], MODEL_GRID)
        self.frequency, self.floors = frequency, floors
        self._cache = {}

    def _table(self, channel, j):
        key = (channel, j)
        if key not in self._cache:
            nu = self.speeds[j]
            name = forward_series(channel)
            branch = series_channel(name)[1]
            psd = self.fit.floor.at(channel, self.grid, self.fit.modes, nu, branch) ** 2
            gain = (2 * np.pi * nu) ** 2 * np.abs(amplification(self.fit.modes, channel, self.grid, nu))
            ratio = None
            if self.floors is not None and name in self.floors:
                inside = (self.frequency >= self.grid[0]) & (self.frequency <= self.grid[-1])
                f = self.frequency[inside]
                model = self.fit.floor.at(channel, f, self.fit.modes, nu, branch) ** 2
                local = self.floors[name][j][inside] / np.maximum(model, 1e-300)
                valid = np.isfinite(local)                  # the harmonics' lines are gaps in the floor
                kernel = np.ones(2 * LOCAL + 1)
                total = np.convolve(np.pad(np.where(valid, local, 0.0), LOCAL, mode="edge"), kernel, mode="valid")
                count = np.convolve(np.pad(valid.astype(float), LOCAL, mode="edge"), kernel, mode="valid")
                smooth = np.where(count > 0, total / np.maximum(count, 1), 1.0)
                ratio = (np.log(f), np.log(np.maximum(smooth, 1e-300)))
            self._cache[key] = (np.log(np.maximum(psd, 1e-300)), np.log(np.maximum(gain, 1e-300)), ratio)
        return self._cache[key]

    def psd(self, channel, f, j):
        """The floor's PSD [per Hz] at ``f`` in segment ``j`` under what a harmonic of ``channel`` is judged
        against: for a rotating channel its forward branch (:func:`~.wheel_mode_fit.series_channel`)."""
        table = self._table(channel, j)
        out = np.interp(np.log(f), np.log(self.grid), table[0])
        if table[2] is not None:
            out = out + np.interp(np.log(f), *table[2])
        return np.exp(out)

    def gain(self, channel, f, j):
        return np.exp(np.interp(np.log(f), np.log(self.grid), self._table(channel, j)[1]))


def forward_series(channel):
    """The floor series a harmonic of ``channel`` is judged against: a rotating channel's forward branch."""
    return channel + "+" if channel in ROTATING_CHANNELS else channel


def branch_spectra(segments, nperseg, channels):
    """Per segment, each rotating channel's two-sided PSD of ``x_1 + i x_2`` at ``+f`` and ``-f`` on the Welch
    lines: ``{"<c>+": (m,), "<c>-": (m,)}`` (one axis' PSD each where the floor is isotropic)."""
    out = []
    for seg in segments:
        fs = 1.0 / (seg.time[1] - seg.time[0])
        entry = {}
        for c in channels:
            if c not in ROTATING_CHANNELS:
                continue
            a, b = CHANNEL_AXES[c]
            z = np.nan_to_num(seg.local[:, a]) + 1j * np.nan_to_num(seg.local[:, b])
            _, p = signal.welch(z, fs=fs, window="hann", nperseg=nperseg, noverlap=nperseg // 2,
                                return_onesided=False)
            k = np.arange(nperseg // 2 + 1)
            entry[c + "+"], entry[c + "-"] = p[k], p[(nperseg - k) % nperseg]
        out.append(entry)
    return out


def floors_of(spectra, branches, channels, cut_lines, cut=None):
    """Each channel's PSD per axis (b, m), and the floor series (:func:`~.wheel_mode_fit.series_channel`: an axial
    channel's PSD, a rotating one's two branches) with the lines ``cut_lines[j]`` (per segment) bridged."""
    freq = spectra[0].frequency
    psd, floors = {}, {}
    for c in channels:
        axes = CHANNEL_AXES[c]
        psd[c] = np.stack([np.mean(sp.psd[:, axes], axis=1) for sp in spectra])
        names = [c + "+", c + "-"] if c in ROTATING_CHANNELS else [c]
        for name in names:
            values = psd[c] if name == c else np.stack([b[name] for b in branches])
            floors[name] = np.stack([floor_of(freq, values[j], cut_lines[j], gaps=True,
                                              **({} if cut is None else {"cut": cut})) for j in range(len(spectra))])
    return psd, floors


def band_floors(freq, floors, band, dof, n_speeds):
    """Log-band means of the floor series and the weights ``1 / sigma`` [1/dB] of their ``10 log10``."""
    edges = np.geomspace(band[0], band[1], int(BANDS_PER_DECADE * np.log10(band[1] / band[0])) + 1)
    lines = np.histogram(freq, edges)[0]
    full = lines > 0
    centres = np.sqrt(edges[:-1] * edges[1:])[full]
    # each band's width as its mean of Welch lines sees it: its own and the Hann kernel's (a rectangle's of two
    # lines in spread), in quadrature
    widths = np.sqrt((edges[1:] - edges[:-1]) ** 2 + (2 * (freq[1] - freq[0])) ** 2)[full]
    band_floor, weights = {}, {}
    for name in floors:
        means, held = zip(*(log_bands(freq, floors[name][j], edges, counts=True) for j in range(n_speeds)))
        band_floor[name] = np.stack(means)[:, full]
        # sigma of 10 log10 of a mean of the band's uncut Welch lines with `dof` each (one complex or real axis)
        weights[name] = np.sqrt(dof * np.stack(held)[:, full] / 2) / 4.343
    return centres, widths, band_floor, weights


def strong_lines(segments, spectra, band):
    """Per segment, the Welch lines of its narrow, significant peaks (any axis): cut from the first floor. A run's
    segment is searched in the wheel's angle, where a harmonic is narrow, and the lines its order sweeps across the
    segment's speeds are cut."""
    out = []
    for seg, sp in zip(segments, spectra):
        lines = set()
        is_steady = steady(seg)
        if is_steady:
            frequency, psd, dof, lo, hi = sp.frequency, sp.psd, sp.dof, band[0], band[1]
        else:
            per_rev, data = in_angle(seg)
            nperseg = sp.frequency.size * 2 - 2
            frequency, psd = signal.welch(data, fs=per_rev, window="hann", nperseg=nperseg, noverlap=nperseg // 2,
                                          axis=0)
            dof, lo, hi = sp.dof, band[0] / seg.speed_hz, band[1] / seg.speed_hz
            speed = np.gradient(seg.angle, seg.time) / (2 * np.pi)
        for axis in range(6):
            if np.all(np.isnan(sp.psd[:, axis])):
                continue
            idx, _ = narrow_peaks(frequency, psd[:, axis], dof, (lo, hi))
            if is_steady:
                lines.update(int(i) for i in idx)
            else:
                lines.update(swept_lines(frequency[idx], speed, sp.frequency))
        out.append(np.array(sorted(lines), dtype=int))
    return out


def swept_lines(orders, speed, frequency):
    """The lines of ``frequency`` (m,) that harmonics of ``orders`` sweep across a run's ``speed`` (n,) [rev/s]."""
    df = frequency[1] - frequency[0]
    out = set()
    for h in np.atleast_1d(orders):
        lo, hi = h * np.min(speed), h * np.max(speed)
        out.update(range(int(np.floor(lo / df)), int(np.ceil(hi / df)) + 1))
    return out


def harmonic_lines(segments, orders, frequency):
    """Per segment, the lines of ``frequency`` that the harmonics ``orders`` hold: a steady segment's one line each,
    a run's the range each sweeps."""
    df = frequency[1] - frequency[0]
    out = []
    for seg in segments:
        if steady(seg):
            out.append(np.unique(np.round(np.asarray(orders) * seg.speed_hz / df).astype(int)))
        else:
            speed = np.gradient(seg.angle, seg.time) / (2 * np.pi)
            out.append(np.array(sorted(swept_lines(orders, speed, frequency)), dtype=int))
    return out
