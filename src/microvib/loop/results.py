"""What the loop asks for and what it gives back: settings, plays and results (:mod:`.closed_loop`).

The dataclasses of :class:`~microvib.loop.closed_loop.ClosedLoop`'s steps, and the observer protocol a caller
(the campaign, a notebook) implements to hear of each result as it arrives.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .calibration import Calibration
from .identification import FrequencyResponse, blocks_needed


def interactive_progress():
    """Where no ``progress`` is given: each step told on standard error in an interactive session (a terminal
    or a notebook), as the command line tells it; nothing in a script whose output goes elsewhere."""
    import sys
    interactive = hasattr(sys, "ps1") or "ipykernel" in sys.modules or sys.stderr.isatty()
    if not interactive:
        return lambda message: None
    return lambda message: print(message, file=sys.stderr, flush=True)


@dataclass(frozen=True)
class LoopSettings:
    """What the loop asks of the hardware: rates, durations, levels, and when to stop."""

    sample_rate: float = 20_000.0            #: drive and acquisition rate [Hz]
    excitation_duration: float = 4.0         #: [s], ramps included
    excitation_band: tuple = (2.0, 1000.0)   #: [Hz]
    excitation_level: float = 0.5            #: RMS leg force per leg [N] (with actuators: its command)
    excitation_ramp: float = 0.2             #: [s]
    resolution: float = 5.0                  #: of the identified response [Hz]
    duration: float = 0.6                    #: of the target's first drive [s], ramps included (tones)
    max_duration: float = 12.0               #: the longest tone drive the noise may ask for [s]
    ramp: float = 0.1                        #: [s]
    iterations: int = 5                      #: plays of the target's drive, at most
    tolerance_pct: float = 0.1               #: amplitude (tones) or RMS (time series) error to reach [%]
    tolerance_deg: float = 0.1               #: phase error to reach (tones) [deg]
    gain: float = 1.0                        #: B of the correction
    accept_calibration: bool = False         #: plan on a calibration that is not credible
    step_backs: int = 2                      #: halvings of a step that made the drive worse, before stopping
    refit: bool = True                       #: fit the calibration again with a play that gained little

    def check(self) -> None:
        """Refuse settings no loop can run with, naming the setting (before any play)."""
        from ..errors import RequestError

        def positive(name, value):
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0):
                raise RequestError(name, f"must be positive, got {value!r}")
        for name in ("sample_rate", "excitation_duration", "excitation_level", "resolution", "duration",
                     "max_duration", "tolerance_pct", "tolerance_deg"):
            positive(name, getattr(self, name))
        for name in ("excitation_ramp", "ramp"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise RequestError(name, f"must be zero or positive, got {value!r}")
        if not (isinstance(self.iterations, int) and self.iterations >= 1):
            raise RequestError("iterations", f"must be a whole number >= 1, got {self.iterations!r}")
        if not (isinstance(self.step_backs, int) and self.step_backs >= 0):
            raise RequestError("step_backs", f"must be a whole number >= 0, got {self.step_backs!r}")
        if not (np.isfinite(self.gain) and 0 < self.gain <= 1.5):
            raise RequestError("gain", f"must lie in (0, 1.5], got {self.gain!r}")
        if self.duration > self.max_duration:
            raise RequestError("duration", f"must be at most max_duration ({self.max_duration:g} s), got "
                                           f"{self.duration!r}")
        lo, hi = self.excitation_band
        if not (0 <= lo < hi < 0.5 * self.sample_rate):
            raise RequestError("excitation_band", f"must satisfy 0 <= lo < hi < {0.5 * self.sample_rate:g} Hz, got "
                                                  f"{self.excitation_band!r}")
        if not 2 * self.excitation_ramp < self.excitation_duration:
            raise RequestError("excitation_duration", f"must be longer than its two ramps "
                                                      f"({2 * self.excitation_ramp:g} s), got "
                                                      f"{self.excitation_duration!r}")
        steady = self.excitation_duration - 2 * self.excitation_ramp
        blocks = int(np.floor((steady * self.resolution - 1.0) * 2.0)) + 1   # half-overlapped blocks of 1/resolution
        needed = blocks_needed(6)             # the identification's six drives (estimate_frf)
        if blocks < needed:
            raise RequestError("excitation_duration", f"{self.excitation_duration:g} s gives about {max(blocks, 0)} "
                                                      f"blocks of 1/resolution = {1 / self.resolution:.3g} s between "
                                                      f"its ramps; identifying six drives needs at least {needed}: "
                                                      f"at least {2 * self.excitation_ramp + (needed + 1) / (2 * self.resolution):.3g} s, "
                                                      "or a coarser resolution")


@dataclass(frozen=True)
class Excitation:
    """The identification play: its drive and what it measured."""

    time: np.ndarray
    drive: np.ndarray
    measured: np.ndarray


@dataclass
class Play:
    """One play of a drive for the target, and what it gave."""

    index: int                      #: 1, 2, ... in the order played
    kind: str                       #: "plan" (the model's), "design plan", "step", "step back"
    time: np.ndarray
    drive: np.ndarray
    measured: np.ndarray
    comparison: object              #: ToneComparison or SeriesComparison
    errors: dict                    #: the figures (max_difference_pct ... or rms_error_pct ...)
    error: float                    #: the scalar the loop minimises: the largest vector or RMS error [%]
    noise_floor_pct: float
    reference: np.ndarray | None = None     #: a series' reference (n, 6)
    note: str = ""
    aborted: str | None = None      #: why a streamed play was stopped part way (then ``comparison`` is None)

    @property
    def noise_floor(self) -> float:
        """The error the noise alone would give, in the unit of :attr:`error` [%]."""
        return self.noise_floor_pct


def counted(n: int, noun: str) -> str:
    """``1 play``, ``2 plays``: a count with its noun."""
    return f"{n} {noun}" + ("" if n == 1 else "s")


class PlayAborted(Exception):
    """A streamed play stopped part way (:mod:`.play_watch`); ``play`` is what it played and measured."""

    def __init__(self, play: Play):
        super().__init__(play.aborted)
        self.play = play


@dataclass
class LoopResult:
    """What :meth:`ClosedLoop.run` did."""

    excitation: Excitation
    frf: FrequencyResponse
    calibration: Calibration
    trusted: bool                   #: whether the plans and steps used the calibration
    plays: list = field(default_factory=list)
    stopped: str = ""
    calibrations: int = 1           #: fits made (the first, and refits with plays)
    learnt: object = None           #: the responses learnt from the plays (:class:`~.play_learner.PlayLearner`)
    refused: dict | None = None     #: the play a limit refused (:meth:`~microvib.planning.limits.PlayLimitError.summary`)

    @property
    def best(self) -> Play | None:
        """The play with the smallest error less likely to be noise: the smallest ``error + 2 noise`` (of a
        random test, among its plays at full level)."""
        plays = [p for p in self.plays if getattr(p, "level_db", 0.0) == 0.0] or self.plays
        return min(plays, key=score) if plays else None


def score(play: Play) -> float:
    """A play's error with twice its noise added: a noisy play's small error may be luck."""
    return play.error + 2.0 * play.noise_floor


class Observer:
    """What :class:`ClosedLoop` tells as it goes (the campaign writes files from it); every method optional."""

    def excitation(self, excitation: Excitation) -> None: ...
    def identified(self, frf: FrequencyResponse) -> None: ...
    def calibrated(self, calibration: Calibration, trusted: bool) -> None: ...
    def played(self, play: Play) -> None: ...
    def playing(self, index: int, kind: str, time, drive) -> None: ...
