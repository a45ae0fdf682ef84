"""What to plan and what a plan is: the request (rate, length, ramps), its checks, and :class:`Plan`."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..errors import RequestError
from ..mechanics.model import Simulator
from ..mechanics.simulation import Trajectory
from ..disturbance.targets import ToneTable, content_above

#: ``progress(stage, done, total)``: a planner's progress, in samples, after each chunk of each stage.
StageProgress = Callable[[str, int, int], None]


def raised_cosine_envelope(t, duration: float, ramp: float) -> np.ndarray:
    """0 -> 1 over ``[0, ramp]``, 1, then 1 -> 0 over ``[duration - ramp, duration]``, shape (n,)."""
    t = np.asarray(t, dtype=float)
    if ramp <= 0:
        return ((t >= 0) & (t <= duration)).astype(float)
    rise = np.clip(t / ramp, 0.0, 1.0)
    fall = np.clip((duration - t) / ramp, 0.0, 1.0)
    return np.sin(0.5 * np.pi * rise) ** 2 * np.sin(0.5 * np.pi * fall) ** 2


@dataclass(frozen=True)
class Plan:
    """A planned drive with the motion it produces under the model.

    Attributes
    ----------
    trajectory : Trajectory
        Planned motion, the leg forces (the drive) and the model's base wrench.
    target : ndarray, shape (n, 6)
        The ramped target wrench at the sample times. [N, N m]
    correction : ndarray, shape (n, 6)
        Low-frequency correction added so that the motion is rest to rest (exact method). [N, N m]
    method : str
    sample_rate, duration, ramp : float
        [Hz], [s], [s]
    diagnostics : dict
        Iterations, residuals and the correction's size.
    """

    trajectory: Trajectory
    target: np.ndarray
    correction: np.ndarray
    method: str
    sample_rate: float
    duration: float
    ramp: float
    diagnostics: dict = field(default_factory=dict)

    @property
    def time(self):
        return self.trajectory.time

    @property
    def leg_forces(self):
        return self.trajectory.leg_forces

    def leg_summary(self, model: Simulator) -> list[dict]:
        """Per leg: peak force [N], peak stroke (length change) [m], peak velocity [m/s]."""
        from .limits import DriveMonitor
        monitor = DriveMonitor(model, check=False)
        monitor.update(self.trajectory)
        return monitor.summary()




@dataclass(frozen=True)
class PlanRequest:
    """What to plan: a uniform grid at ``sample_rate`` [Hz] over ``duration`` [s], raised-cosine ``ramp`` [s].

    Validated on creation (:class:`~microvib.errors.RequestError` naming the
    parameter): positive rate and duration, a ramp in ``[0, duration/2]``,
    at least three samples. :meth:`check_target` then refuses a target with
    content at or above the Nyquist frequency.
    """

    sample_rate: float = 20_000.0
    duration: float = 1.0
    ramp: float = 0.1

    def __post_init__(self):
        rate, duration, ramp = self.sample_rate, self.duration, self.ramp
        if not np.isfinite(rate) or rate <= 0:
            raise RequestError("sample_rate", f"must be a positive number of Hz, got {rate!r}")
        if not np.isfinite(duration) or duration <= 0:
            raise RequestError("duration", f"must be a positive number of seconds, got {duration!r}")
        if not np.isfinite(ramp) or ramp < 0 or 2 * ramp > duration:
            raise RequestError("ramp", f"must lie in [0, duration/2] = [0, {duration / 2:g}] s, got {ramp!r}")
        if duration * rate < 2:
            raise RequestError("duration", f"{duration:g} s at {rate:g} Hz gives fewer than three samples")

    @property
    def samples(self) -> int:
        """Samples of the grid, both ends included."""
        return int(round(self.duration * self.sample_rate)) + 1

    def time_grid(self) -> np.ndarray:
        """Sample times ``k / sample_rate``, shape (samples,). [s]"""
        return np.arange(self.samples) / self.sample_rate

    def check_target(self, target) -> None:
        """Refuse a target with content at or above the Nyquist frequency of the rate."""
        nyquist = 0.5 * self.sample_rate
        top = content_above(target, nyquist)
        if top is not None:
            kind = "a tone" if isinstance(target, ToneTable) else "target content"
            raise RequestError("sample_rate", f"{kind} at {top:g} Hz is at or above the Nyquist frequency "
                                              f"{nyquist:g} Hz of {self.sample_rate:g} Hz")


def ramped(target, duration: float, ramp: float):
    """``t -> envelope(t) * target.wrench(t)``, shape (n, 6): the target as planned."""
    return lambda t: raised_cosine_envelope(t, duration, ramp)[:, None] * target.wrench(t)


def ramped_over(target, time, ramp: float) -> np.ndarray:
    """The target as planned over a record's ``time`` (n,): its wrench at ``time`` under ramps from the
    record's first sample to its last, shape (n, 6). What a played drive's measurement should show."""
    time = np.asarray(time, dtype=float)
    return raised_cosine_envelope(time - time[0], time[-1] - time[0], ramp)[:, None] * target.wrench(time)
