"""The drive path: how a drive's samples become the legs' forces (or the amplifiers' commands) in time.

A drive is a table of samples. Between the table and the machine stand a
DAC and whatever filters follow it, and from the machine to the measured
wrench a transducer and an acquisition (:mod:`microvib.machine.measurement`). The
loop does not know these in advance; it models the drive side by two
numbers, which a model file may declare in ``[drive]`` and which
:func:`microvib.loop.calibration.calibrate` fits:

* ``hold``: ``"zoh"``, a DAC that holds each sample until the next, or
  ``"none"``, a smooth reconstruction through the samples (a delta-sigma
  DAC's interpolation filter, a simulation that reads the drive by spline,
  MuJoCo's engine as ``microvib verify`` drives it);
* ``delay`` [s]: a pure delay, signed and fractional in samples (a DAC
  filter's group delay, a pipeline, the difference between the DAC's and
  the ADC's clocks). A negative delay says the measurement leads the model:
  on a rig whose ADC reads each sample just after the DAC updates, say.

Its response at ``f`` below the Nyquist frequency is

    P(f) = Z(f) exp(-i 2 pi f delay),   Z = sinc(f/fs) exp(-i pi f/fs) for "zoh", 1 for "none",

the zero-order hold's gain and half-sample lag and the delay's linear phase.
Planning divides a drive's spectrum by ``P`` (:meth:`DrivePath.compensate`):
the held, delayed signal then carries the planned content at the planned
times, within the drive's ramps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ModelError
from ..mechanics.simulation import DriveSignal

#: The holds a drive path may have.
HOLDS = ("zoh", "none")
#: The largest delay a path may have [s] (a path of a second is no longer a micro-vibration drive).
MAX_DELAY = 0.5


def zero_order_hold_response(frequencies, sample_rate: float) -> np.ndarray:
    """A zero-order hold's response ``H(f) = sinc(f/fs) exp(-i pi f/fs)`` at ``frequencies`` [Hz]: the gain
    ``sinc`` and a lag of half a sample."""
    f = np.asarray(frequencies, dtype=float)
    return np.sinc(f / sample_rate) * np.exp(-1j * np.pi * f / sample_rate)


@dataclass(frozen=True)
class DrivePath:
    """The DAC's hold and a delay between a drive's samples and the machine (the module docstring).

    Attributes
    ----------
    hold : {"zoh", "none"}
    delay : float
        [s], signed.
    """

    hold: str = "zoh"
    delay: float = 0.0

    def __post_init__(self):
        if self.hold not in HOLDS:
            raise ModelError("drive.hold", f"must be one of {', '.join(repr(h) for h in HOLDS)}, got {self.hold!r}")
        delay = float(self.delay) if isinstance(self.delay, (int, float, np.floating)) else np.nan
        if not (np.isfinite(delay) and abs(delay) <= MAX_DELAY):
            raise ModelError("drive.delay", f"must be a number of seconds within +-{MAX_DELAY:g}, got {self.delay!r}")
        object.__setattr__(self, "delay", delay)

    def response(self, frequencies, sample_rate: float) -> np.ndarray:
        """``P(f)`` at ``frequencies`` [Hz] for drives sampled at ``sample_rate`` [Hz], shape of ``frequencies``."""
        f = np.asarray(frequencies, dtype=float)
        hold = zero_order_hold_response(f, sample_rate) if self.hold == "zoh" else np.ones(f.shape)
        return hold * np.exp(-2j * np.pi * f * self.delay)

    def compensate(self, drive: np.ndarray, sample_rate: float) -> np.ndarray:
        """The drive (n, k) whose played signal carries ``drive``'s content: its spectrum divided by ``P``.

        The drive starts and ends at rest, so a transform over it padded with
        zeros (at least the delay's length on each side) has no jump to
        spread; what a delay would have to play before the first sample or
        after the last is cut off, inside the drive's ramps.
        """
        drive = np.asarray(drive, dtype=float)
        if self.hold == "none" and self.delay == 0.0:
            return drive.copy()
        n = drive.shape[0]
        pad = int(np.ceil(abs(self.delay) * sample_rate)) + 8
        padded = np.concatenate([np.zeros((pad,) + drive.shape[1:]), drive, np.zeros((pad,) + drive.shape[1:])])
        spectrum = np.fft.rfft(padded, axis=0)
        f = np.fft.rfftfreq(padded.shape[0], 1.0 / sample_rate)
        shape = (f.size,) + (1,) * (drive.ndim - 1)
        out = np.fft.irfft(spectrum / self.response(f, sample_rate).reshape(shape), n=padded.shape[0], axis=0)
        return out[pad:pad + n]

    def describe(self) -> str:
        what = "a zero-order hold" if self.hold == "zoh" else "no hold"
        return f"{what}, delay {format_duration(self.delay)}"


def format_duration(seconds: float) -> str:
    """A signed time in the unit that fits its size: ``+1.15 ms``, ``-65.2 ns``, ``+0 s``."""
    value = float(seconds)
    size = abs(value)
    if size == 0:
        return "+0 s"
    for unit, scale in (("s", 1.0), ("ms", 1e-3), ("us", 1e-6), ("ns", 1e-9)):
        if size >= scale:
            return f"{value / scale:+.4g} {unit}"
    return f"{value / 1e-12:+.4g} ps"


#: What microvib assumed before paths were declared or fitted: a DAC that holds, no delay.
DEFAULT_PATH = DrivePath()


class DelayedSpline(DriveSignal):
    """A drive read by its quintic spline ``delay`` seconds late (zero before its first sample)."""

    def __init__(self, time, forces, delay: float):
        super().__init__(time, forces)
        self.delay = float(delay)

    def __call__(self, t):
        return super().__call__(np.asarray(t, dtype=float) - self.delay)

    def scaled(self, gain) -> "DelayedSpline":
        return DelayedSpline(self.time, self.forces * gain, self.delay)
