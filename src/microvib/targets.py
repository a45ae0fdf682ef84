"""Target disturbances: the wrench that a reaction wheel would put into its mount.

A target is anything with ``wrench(t) -> (n, 6)``, the wrench ``[Fx, Fy, Fz,
Mx, My, Mz]`` [N, N m] on the mount about the mount point, as a continuous
function of time ``t`` [s] (t = 0 at the first sample of the drive).

* :class:`ToneTable`: a sum of sines ``A sin(2 pi f t + phase)`` per channel
  (the paper's Table 4 is the shipped default).
* :class:`SampledTarget`: a uniformly sampled time series, read between
  samples by the same quintic spline as drives (:mod:`microvib.simulation`).
* :class:`microvib.wheel.WheelModel`: the empirical reaction-wheel model.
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
    def max_frequency(self) -> float:
        """Nyquist frequency of the samples: the highest the series can hold. [Hz]"""
        return 0.5 / float(self.time[1] - self.time[0])
