"""Target disturbances: the wrench that a reaction wheel would put into its mount.

A target is anything with ``wrench(t) -> (n, 6)``, the wrench ``[Fx, Fy, Fz,
Mx, My, Mz]`` [N, N m] on the mount about the mount point, as a continuous
function of time ``t`` [s] (t = 0 at the first sample of the drive).

* :class:`ToneTable`: a sum of sines ``A sin(2 pi f t + phase)`` per channel
  (the paper's Table 4 is the shipped default).
* :class:`SampledTarget`: a uniformly sampled time series, read between
  samples by the same quintic spline as drives (:mod:`microvib.mechanics.simulation`).
* :class:`microvib.disturbance.wheel.WheelModel`: the empirical reaction-wheel model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import make_interp_spline

CHANNELS = ("Fx", "Fy", "Fz", "Mx", "My", "Mz")
UNITS = ("N", "N", "N", "N m", "N m", "N m")

#: Phases used when a tone table has no phase columns [deg]: a rotating
#: imbalance, Fy lagging Fx by 90 deg and My lagging Mx by 90 deg.
DEFAULT_PHASES_DEG = (0.0, -90.0, 0.0, 0.0, -90.0, 0.0)

#: Spectral content below this fraction of a sampled target's spectral peak counts as none (-100 dB).
CONTENT_THRESHOLD = 1e-5


def content_above(target, frequency: float) -> float | None:
    """A frequency [Hz] at or above ``frequency`` at which ``target`` has content, or None.

    For tones and wheels the highest tone; for a sampled series the
    strongest content there.

    Tone tables and wheels know their frequencies (``max_frequency``); a
    sampled series is judged by its spectrum (:meth:`SampledTarget.content_above`).
    A target with content at or above the plan's Nyquist frequency cannot be
    planned at that rate.
    """
    if isinstance(target, SampledTarget):
        return target.content_above(frequency)
    top = float(getattr(target, "max_frequency", 0.0))
    return top if top >= frequency else None


@dataclass(frozen=True)
class ToneTable:
    """Tonal target: ``w_c(t) = sum_k A[k, c] sin(2 pi f[k] t + phase[k, c])``.

    Attributes
    ----------
    frequencies : ndarray, shape (k,)
        Tone frequencies. [Hz]
    amplitudes : ndarray, shape (k, 6)
        Amplitude per tone and channel. [N, N m]
    phases : ndarray, shape (k, 6)
        Phase per tone and channel. [rad]
    """

    frequencies: np.ndarray
    amplitudes: np.ndarray
    phases: np.ndarray

    def wrench(self, t) -> np.ndarray:
        """Target wrench at times ``t``, shape (n, 6)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        # sin(wt + phi) = sin(wt) cos(phi) + cos(wt) sin(phi): two sines per tone, not one per channel
        wt = np.multiply.outer(t, 2 * np.pi * self.frequencies)
        return (np.sin(wt) @ (self.amplitudes * np.cos(self.phases))
                + np.cos(wt) @ (self.amplitudes * np.sin(self.phases)))

    @property
    def max_frequency(self) -> float:
        return float(np.max(self.frequencies)) if self.frequencies.size else 0.0

    def scaled(self, factor: float) -> "ToneTable":
        return ToneTable(self.frequencies, self.amplitudes * factor, self.phases)


@dataclass(frozen=True)
class SampledTarget:
    """A uniformly sampled target wrench, read between samples by a quintic spline.

    Attributes
    ----------
    time : ndarray, shape (n,)
        [s]
    samples : ndarray, shape (n, 6)
        [N, N m]
    """

    time: np.ndarray
    samples: np.ndarray

    def __post_init__(self):
        k = min(5, len(self.time) - 1)
        object.__setattr__(self, "_spline", make_interp_spline(self.time, self.samples, k=k, axis=0))

    def wrench(self, t) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        inside = (t >= self.time[0]) & (t <= self.time[-1])
        return np.where(inside[:, None], self._spline(np.clip(t, self.time[0], self.time[-1])), 0.0)

    @property
    def sample_rate(self) -> float:
        """[Hz]"""
        return 1.0 / float(self.time[1] - self.time[0])

    def content_above(self, frequency: float, threshold: float = CONTENT_THRESHOLD) -> float | None:
        """The frequency of the strongest content above ``frequency`` [Hz], or None if there is none.

        Content is a bin of the Hann-windowed amplitude spectrum above
        ``threshold`` times the spectrum's peak. A series holds nothing above
        its own Nyquist frequency, so for ``frequency`` at or above it the
        answer is None: a series sampled at ``fs`` can always be planned at ``fs``.
        """
        if frequency >= 0.5 * self.sample_rate * (1 - 1e-12):
            return None
        window = np.hanning(self.time.size)
        spectrum = np.abs(np.fft.rfft(self.samples * window[:, None], axis=0)).max(axis=1)
        freqs = np.fft.rfftfreq(self.time.size, 1.0 / self.sample_rate)
        peak = spectrum.max()
        above = freqs > frequency
        if peak == 0 or not np.any(spectrum[above] > threshold * peak):
            return None
        return float(freqs[above][np.argmax(spectrum[above])])
