"""Random control of the base wrench: a 6x6 spectral density target, closed loop, with abort limits.

:class:`~microvib.loop.closed_loop.ClosedLoop` runs this for a
:class:`~microvib.disturbance.spectral_target.SpectralTarget` after its excitation, identification and
calibration, as a MIMO random controller runs a test:

1. **The drive's matrix** from the calibrated model's response ``H`` (or, where the calibration is not trusted,
   the identified response in its band): ``S_d = H^+ S_t H^{+H}``
   (:func:`~microvib.planning.random_drive.drive_cpsd`). The target is checked against the machine's limits
   first (:func:`~microvib.planning.random_drive.check_random_limits`), before any play.
2. **Levels**: plays at :attr:`RandomSettings.levels_db` (-12, -6 and -3 dB) before full level, each kept, each
   correcting the drive for the next; then up to :attr:`RandomSettings.full_level_plays` at full level.
3. **Each play** is a fresh Gaussian record (:func:`~microvib.planning.random_drive.synthesize`), ramped in and
   out, played in blocks of half a frame where the player streams (the virtual rig does), watched block by
   block (:class:`_Monitor`): a channel's peak beyond :attr:`RandomSettings.peak_abort` times its expected
   peak, or a block's in-band RMS beyond :attr:`RandomSettings.abort_db`, or (at levels from
   :attr:`RandomSettings.line_aborts_from_db` up: the lower ones equalise) a line of the running Welch
   estimate beyond the abort band by more than the averaging allows, aborts the play: the drive ramps down over
   :attr:`RandomSettings.shutdown` s from the next block asked for, and what was measured is kept. A player that
   plays whole records is watched the same way after the play.
4. **The correction** (full matrix, not only its diagonal). With ``S_m`` the play's Welch estimate at the target's
   lines (its steady part), the Hermitian positive matrix ``M`` with ``M S_m M = S_t`` (the Riccati solution,
   ``M = P^-1 (P S_t P)^(1/2) P^-1`` with ``P = S_m^(1/2)``; the identity where the play met the target) maps the
   measured wrench's spectrum onto the target's; through the model it is the drive's
   ``T = H^+ M^b H``, ``S_d <- T S_d T^H``. The power ``b`` per line is
   ``gain max(0, 1 - sigma^2 / e^2)``, ``e`` the line's RMS dB error over the axes and ``sigma`` the averaging's
   own (:func:`~microvib.disturbance.cross_spectra.noise_rms_db`): only the error's excess over the noise is
   corrected, so the drive does not take the estimates' noise in (a full step on noise would add it, play after
   play).
5. **Stops** at full level when every line of every axis is within :attr:`RandomSettings.tolerance_db` and the
   coherences within :attr:`RandomSettings.coherence_tolerance` of the target, after the full-level plays, or
   on an abort.
"""

from __future__ import annotations

import dataclasses
import time as _time
from dataclasses import dataclass, field

import numpy as np

from ..disturbance.cross_spectra import (RunningWelch, SpectralComparison, chi2_band_db, compare_spectra,
                                         dof_for_band, dof_for_coherence, noise_rms_db)
from ..disturbance.spectral_target import CHANNELS, SpectralTarget, coherence_of
from ..errors import LimitError, MicrovibError, RequestError
from ..mechanics.modes import normal_modes
from ..machine.limits import PlayLimitError
from ..planning.random_drive import check_random_limits, drive_cpsd, frame_lines, synthesize

#: A line of the running estimate aborts only beyond the abort band by more than the averaging allows at this
#: probability over all its lines and axes (pure noise aborts a play this rarely).
LINE_ABORT_FALSE_RATE = 1e-3
#: The running estimate's degrees of freedom before its lines are watched.
LINE_ABORT_DOF = 16.0
#: A full-level play whose largest channel's RMS dB error is within this factor of the averaging's own is at
#: the statistical floor: the loop stops (more plays would only add the estimates' noise to the drive).
FLOOR_STOP = 1.25
#: How a random drive is made: from the wrench's realisation planned exactly on the model, from the drive's
#: spectral matrix (``H^+ S H^+H``), or the first where the target reaches down to the suspension modes.
DRIVE_METHODS = ("auto", "planned", "spectral")
#: ``auto`` plans the drive where the target's first line is below this many times the highest suspension mode.
PLANNED_BELOW = 3.0
#: A planned drive's rest-to-rest correction works in pieces of this many periods of the target's first line
#: (its wrench lies below a quarter of that line): the platform does not drift over a long play.
WASHOUT_LINES = 4.0
#: Regularisation of the correction's matrices, relative to each line's largest ASD (axes with no target).
REGULARISATION = 1e-9


@dataclass(frozen=True)
class RandomSettings:
    """How a random test is run: its plays, its levels, its limits."""

    play_duration: float = 30.0                  #: each play [s], ramps included
    levels_db: tuple = (-12.0, -6.0, -3.0)       #: the levels before full level [dB of ASD]
    full_level_plays: int = 4                    #: plays at full level, at most
    crest: float = 3.0                           #: drive peaks clipped at this many sigma
    warning_db: float = 3.0                      #: a line or block beyond this is reported [dB]
    abort_db: float = 6.0                        #: a line or block beyond this aborts the play [dB]
    peak_abort: float = 2.0                      #: a channel's peak beyond this times crest x its RMS aborts
    line_aborts_from_db: float = -3.0            #: lines abort at this level and above (the lower equalise)
    ramp: float = 0.5                            #: the start and end ramps [s]
    shutdown: float = 0.25                       #: the ramp down on an abort [s]
    window: str = "hann"                         #: of the Welch estimate
    overlap: float = 0.5                         #: of the Welch estimate's segments
    tolerance_db: float = 1.5                    #: every line within this at full level [dB]
    coherence_tolerance: float = 0.05            #: every coherence within this of the target's
    gain: float = 1.0                            #: of the correction's power
    seed: int = 0                                #: the first play's phases (each play its own after)
    drive: str = "auto"                          #: "planned", "spectral", or "auto" (planned near the modes)

    def check(self) -> None:
        for name in ("play_duration", "crest", "warning_db", "abort_db", "peak_abort", "tolerance_db",
                     "coherence_tolerance"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise RequestError(name, f"must be positive, got {v!r}")
        for name in ("ramp", "shutdown"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise RequestError(name, f"must be zero or positive, got {v!r}")
        if self.crest < 1:
            raise RequestError("crest", f"must be at least 1 (sigma), got {self.crest!r}")
        if self.warning_db > self.abort_db:
            raise RequestError("warning_db", f"must not exceed abort_db ({self.abort_db:g}), got {self.warning_db!r}")
        if any(not (np.isfinite(v) and v < 0) for v in self.levels_db):
            raise RequestError("levels_db", f"must be negative levels below full, got {self.levels_db!r}")
        if not (isinstance(self.full_level_plays, int) and self.full_level_plays >= 1):
            raise RequestError("full_level_plays", f"must be a whole number >= 1, got {self.full_level_plays!r}")
        if self.drive not in DRIVE_METHODS:
            raise RequestError("drive", f"must be one of {', '.join(DRIVE_METHODS)}, got {self.drive!r}")
        if not 0 < self.gain <= 1:
            raise RequestError("gain", f"must lie in (0, 1], got {self.gain!r}")
        if 2 * self.ramp >= self.play_duration:
            raise RequestError("play_duration", f"must be longer than its two ramps ({2 * self.ramp:g} s)")


@dataclass
class RandomPlay:
    """One play of a random test and what it gave."""

    index: int
    kind: str                        #: "level -12 dB", ..., "full level"
    level_db: float
    time: np.ndarray
    drive: np.ndarray
    measured: np.ndarray
    comparison: SpectralComparison | None    #: against the target at the play's level (None if aborted early)
    errors: dict                     #: the comparison's summary
    clipped: np.ndarray              #: drive samples clipped per channel (6,)
    warnings: list = field(default_factory=list)
    aborted: str | None = None       #: why the play was aborted, or None
    seconds: dict = field(default_factory=dict)     #: the loop's own time [s]: synthesis, play, watch, correction

    @property
    def noise_floor(self) -> float:
        """The RMS dB error the averaging alone gives (the unit of :attr:`error`). [dB]"""
        return float(self.errors.get("noise_rms_db", 0.0)) if self.errors else 0.0

    @property
    def error(self) -> float:
        """The largest channel's RMS dB error (inf when the play was aborted before an estimate)."""
        return float(self.errors.get("rms_db", np.inf)) if self.errors else float("inf")


class _Monitor:
    """Watches a play block by block: peaks, each block's in-band RMS, the running estimate's lines."""

    def __init__(self, control: "RandomControl", level_db: float, steady: tuple):
        self.c, s = control, control.settings
        factor = 10 ** (level_db / 10)
        self.target = control.target_frame * factor                       # (lines, 6, 6) on the frame's lines
        self.rms = np.sqrt(np.real(np.einsum("fii->i", self.target)) * control.resolution)
        self.active = self.rms > 0
        self.peak_limit = s.peak_abort * s.crest * self.rms
        self.steady = steady
        self.watch_lines = level_db >= s.line_aborts_from_db
        self.welch = RunningWelch(6, control.fs, resolution=control.resolution, window=s.window, overlap=s.overlap)
        self.warnings = []
        self.seconds = 0.0
        # a block's in-band power scatters as chi-square with 2 B T degrees of freedom, B the target's effective
        # bandwidth (sum S)^2 / sum S^2 df: a sparse target's blocks scatter far more than a broad one's
        asd = np.real(np.einsum("fii->fi", self.target))
        with np.errstate(divide="ignore", invalid="ignore"):
            bandwidth = np.nan_to_num(asd.sum(axis=0) ** 2 / (asd ** 2).sum(axis=0)) * control.resolution
        blocks = max(1, int(s.play_duration * control.resolution * 2))
        self.block_dof = np.maximum(2 * bandwidth * 0.5 / control.resolution, 2.0)
        self.block_band = np.array([chi2_band_db(v, 1 - LINE_ABORT_FALSE_RATE / blocks) for v in self.block_dof])
        lines = int(np.count_nonzero(control.inside)) * int(np.count_nonzero(self.active))
        self.per_line = 1 - LINE_ABORT_FALSE_RATE / max(lines, 1)

    def block(self, t, y) -> str | None:
        started = _time.perf_counter()
        try:
            return self._block(t, y)
        finally:
            self.seconds += _time.perf_counter() - started

    def _block(self, t, y) -> str | None:
        s, c = self.c.settings, self.c
        over = np.abs(y[:, self.active]).max(axis=0) > self.peak_limit[self.active]
        if np.any(over):
            i = np.flatnonzero(self.active)[int(np.argmax(over))]
            k = int(np.argmax(np.abs(y[:, i])))
            return (f"peak abort: {CHANNELS[i]} reached {abs(y[k, i]):.3g} at {t[k]:.3f} s, beyond {s.peak_abort:g} "
                    f"x {s.crest:g} x its RMS ({self.peak_limit[i]:.3g})")
        inside = (t >= self.steady[0]) & (t <= self.steady[1])
        if np.count_nonzero(inside) < 8:
            return None
        part = y[inside]
        self.welch.add(part)
        spectrum = np.fft.rfft(part - part.mean(axis=0), axis=0)
        f = np.fft.rfftfreq(part.shape[0], 1 / c.fs)
        band = (f >= c.band[0]) & (f <= c.band[1])
        power = 2 * np.sum(np.abs(spectrum[band]) ** 2, axis=0) / part.shape[0] ** 2
        with np.errstate(divide="ignore"):
            level = 10 * np.log10(np.maximum(power, 1e-300) / np.where(self.active, self.rms ** 2, 1.0))
        beyond = np.maximum(level - self.block_band[:, 1], self.block_band[:, 0] - level)    # past the scatter
        worst = int(np.argmax(np.where(self.active, beyond, -np.inf)))
        if beyond[worst] > s.abort_db:
            return (f"RMS abort: {CHANNELS[worst]}'s in-band RMS over the block at {t[0]:.2f}-{t[-1]:.2f} s is "
                    f"{level[worst]:+.1f} dB from its target (abort at +-{s.abort_db:g} dB beyond a block's own "
                    f"scatter, {self.block_band[worst, 0]:+.1f}/{self.block_band[worst, 1]:+.1f} dB)")
        if beyond[worst] > s.warning_db:
            self.warnings.append(f"{CHANNELS[worst]}'s in-band RMS {level[worst]:+.1f} dB at {t[0]:.2f} s")
        if self.watch_lines and self.welch.segments and self.welch.estimate().dof >= LINE_ABORT_DOF:
            return self._lines()
        return None

    def _lines(self) -> str | None:
        estimate = self.welch.estimate()
        low, high = chi2_band_db(estimate.dof, 2 * self.per_line - 1)
        m = np.real(np.einsum("fii->fi", estimate.cpsd[self.c.inside]))
        t = np.real(np.einsum("fii->fi", self.target[self.c.inside]))
        with np.errstate(divide="ignore", invalid="ignore"):
            e = np.where(t > 0, 10 * np.log10(np.maximum(m, 1e-300) / np.where(t > 0, t, 1)), 0.0)
        s = self.c.settings
        beyond = (e > s.abort_db + high) | (e < -s.abort_db + low)
        if np.any(beyond):
            k, i = np.argwhere(beyond)[0]
            f = self.c.frame[self.c.inside][k]
            return (f"line abort: {CHANNELS[i]} at {f:g} Hz is {e[k, i]:+.1f} dB from its target in the running "
                    f"estimate ({estimate.dof:.0f} dof; abort at +-{s.abort_db:g} dB beyond the averaging's "
                    f"{low:+.1f}/{high:+.1f} dB)")
        return None


class RandomControl:
    """The random test of one target (the module docstring), on the loop's player, after its calibration.

    Parameters
    ----------
    loop : ClosedLoop
        Its player, progress, observer, sample rate and design.
    target : SpectralTarget
    settings : RandomSettings
    response_at : callable
        ``response_at(f) -> (f, 6, 6)``, drive to measured wrench (the loop's step response).
    model : Simulator
        The machine whose limits the target is checked against (the calibrated one where trusted).
    plan_rig : VirtualRig, optional
        The rig a planned drive is planned on (the calibrated one where trusted); without it the drive is
        made from its spectral matrix.
    """

    def __init__(self, loop, target: SpectralTarget, settings: RandomSettings, response_at, model, plan_rig=None):
        settings.check()
        self.loop, self.target, self.settings, self.model, self.plan_rig = loop, target, settings, model, plan_rig
        if settings.drive == "planned" and plan_rig is None:
            raise RequestError("drive", "a planned drive needs a rig to plan on")
        highest = float(np.max(normal_modes(model).frequencies_hz))
        self.planned = plan_rig is not None and (settings.drive == "planned" or (
            settings.drive == "auto" and target.band[0] < PLANNED_BELOW * highest))
        self.fs = float(loop.settings.sample_rate)
        self.resolution = target.resolution
        self.frame = frame_lines(self.fs, self.resolution)
        if target.max_frequency >= 0.5 * self.fs:
            raise MicrovibError(f"the target reaches {target.max_frequency:g} Hz, at or above the Nyquist frequency "
                                f"of {self.fs:g} Hz")
        self.inside = np.zeros(self.frame.size, bool)
        index = np.rint(target.frequencies / self.resolution).astype(int)
        self.inside[index] = True
        self.band = target.band
        self.target_frame = np.zeros((self.frame.size, 6, 6), complex)
        self.target_frame[index] = target.cpsd
        self.H = np.asarray(response_at(self.frame[self.inside]))
        self.Hp = np.linalg.pinv(self.H, rcond=1e-6)
        self.interrupt = None               # a Ctrl-C or signal caught in a play, raised once the play is kept

    def drive_matrix(self) -> np.ndarray:
        """The first drive's matrix at full level on the target's lines: the drive's (spectral) or the
        reference wrench's that the drive is planned for (planned)."""
        check_random_limits(self.loop.limits.applied_to(self.model), self.target.frequencies, self.target.cpsd,
                            crest=self.settings.crest)
        return self.target.cpsd.copy() if self.planned else drive_cpsd(self.H, self.target.cpsd)

    def schedule(self) -> list[tuple[str, float]]:
        s = self.settings
        return [(f"level {v:g} dB", float(v)) for v in s.levels_db] + [("full level", 0.0)] * s.full_level_plays

    def run(self, plays: list) -> str:
        """Play the schedule into ``plays``; the reason the test stopped."""
        s = self.settings
        Sd = self.drive_matrix()
        for k, (kind, level) in enumerate(self.schedule(), start=1):
            try:
                play = self.play(Sd, level, index=k, kind=kind)
            except PlayLimitError as exc:
                self.refused = exc.summary()
                return f"stopped before playing it: {exc}"
            except LimitError as exc:
                return f"play {k}'s drive would exceed a limit ({exc}); stopped before playing it"
            plays.append(play)
            if play.time.size:
                self.loop.observer.played(play)     # kept before anything else, an interrupt included
            if self.interrupt is not None:
                raise self.interrupt
            if play.aborted:
                return f"play {k} ({kind}) aborted: {play.aborted}"
            e = play.errors
            self.loop.progress(f"  RMS {e['rms_db']:.3g} dB, largest {e['max_abs_db']:.3g} dB, "
                               f"{100 * e['within_1_5_db']:.1f} % of lines within 1.5 dB, coherence error "
                               f"{e['max_coherence_error']:.3f} (the averaging alone {e['noise_rms_db']:.3g} dB RMS)")
            if level == 0.0 and e["max_abs_db"] <= s.tolerance_db and e["max_coherence_error"] <= s.coherence_tolerance:
                return f"every line within {s.tolerance_db:g} dB and every coherence within " \
                       f"{s.coherence_tolerance:g} after {k} plays"
            if level == 0.0 and e["rms_db"] <= FLOOR_STOP * e["noise_rms_db"]:
                lines, coherence = self.averaging_needed(play.comparison)
                return (f"at the statistical floor after {k} plays: {e['rms_db']:.3g} dB RMS, the averaging alone "
                        f"{e['noise_rms_db']:.3g} dB ({e['dof']:.0f} dof); at 95 % every line within "
                        f"{s.tolerance_db:g} dB would need about {lines:.0f} dof (plays {lines / e['dof']:.1f} times as "
                        f"long), every coherence within {s.coherence_tolerance:g} about {coherence:.0f} dof "
                        f"({coherence / e['dof']:.1f} times)")
            started = _time.perf_counter()
            Sd = self.corrected(Sd, play)
            play.seconds["correction"] = _time.perf_counter() - started
        return f"{len(self.schedule())} plays done"

    def averaging_needed(self, comparison: SpectralComparison) -> tuple[float, float]:
        """The degrees of freedom at which, from averaging alone, every line would be within the tolerance and
        every coherence within its tolerance, at 95 % (:func:`~microvib.disturbance.cross_spectra.dof_for_band`)."""
        s = self.settings
        active = comparison.active
        lines = dof_for_band(s.tolerance_db, int(np.sum(active)) * comparison.frequencies.size)
        pairs = np.triu(np.ones((6, 6), bool), 1) & active[:, None] & active[None, :]
        g2 = coherence_of(comparison.target)[:, pairs]
        coherence = dof_for_coherence(s.coherence_tolerance, g2, g2.size) if g2.size else 0.0
        return lines, coherence

    def corrected(self, Sd, play: RandomPlay) -> np.ndarray:
        """The drive's matrix corrected from ``play`` (the module docstring, 4)."""
        s = self.settings
        factor = 10 ** (play.level_db / 10)
        Sm = play.comparison.measured / factor
        St = self.target.cpsd
        scale = np.maximum(np.real(np.einsum("fii->f", St)), np.finfo(float).tiny)[:, None, None] * REGULARISATION
        eye = np.eye(6)
        P = hermitian_sqrt_sym(Sm + scale * eye)
        Pi = np.linalg.inv(P)
        M = Pi @ hermitian_sqrt_sym(P @ (St + scale * eye) @ P) @ Pi
        e = np.nan_to_num(play.comparison.db_error)
        err = np.sqrt(np.mean(e[:, play.comparison.active] ** 2, axis=1))
        sigma = noise_rms_db(play.comparison.dof)
        with np.errstate(divide="ignore", invalid="ignore"):
            b = s.gain * np.clip(1.0 - sigma ** 2 / err ** 2, 0.0, 1.0)           # the excess over the noise
        w, v = np.linalg.eigh(0.5 * (M + np.conj(np.swapaxes(M, 1, 2))))
        Mb = (v * (np.clip(w, 1e-12, None) ** b[:, None])[:, None, :]) @ np.conj(np.swapaxes(v, 1, 2))
        if self.planned:                    # the reference wrench's matrix, corrected where the wrench is
            return Mb @ Sd @ np.conj(np.swapaxes(Mb, 1, 2))
        T = self.Hp @ Mb @ self.H
        return T @ Sd @ np.conj(np.swapaxes(T, 1, 2))

    def play(self, Sd, level_db: float, *, index: int, kind: str) -> RandomPlay:
        s = self.settings
        started = _time.perf_counter()
        full = np.zeros((self.frame.size, 6, 6), complex)
        full[self.inside] = Sd * 10 ** (level_db / 10)
        drive = synthesize(full, sample_rate=self.fs, resolution=self.resolution, duration=s.play_duration,
                           seed=s.seed + index, crest=s.crest, ramp=s.ramp)
        if self.planned:                    # the drive whose wrench, on the model, is this realisation
            from ..disturbance.targets import SampledTarget
            from .steps import plan_for
            time, planned = plan_for(self.plan_rig, SampledTarget(drive.time, drive.drive), sample_rate=self.fs,
                                     duration=float(drive.time[-1]), ramp=s.ramp,
                                     washout=WASHOUT_LINES / self.target.band[0])
            drive = dataclasses.replace(drive, time=time, drive=planned)
        self.loop.check_play(drive.time, drive.drive, f"play {index} ({level_db:+g} dB)")
        self.loop.observer.playing(index, kind, drive.time, drive.drive)
        self.loop.progress(f"play {index} ({kind}): {s.play_duration:g} s, {int(np.sum(drive.clipped))} samples "
                           f"clipped at {s.crest:g} sigma")
        monitor = _Monitor(self, level_db, (drive.time[0] + s.ramp, drive.time[-1] - s.ramp))
        seconds = {"synthesis": _time.perf_counter() - started}
        time, played, measured, aborted, self.interrupt = _play_watched(
            self.loop.player, drive.time, drive.drive, monitor, block=self.frame.size - 1, shutdown=s.shutdown)
        seconds["play_and_watch"] = _time.perf_counter() - started - seconds["synthesis"]
        seconds["watch"] = monitor.seconds
        rig_clipped = self.loop.clipped_note()
        started = _time.perf_counter()
        comparison, errors = None, {}
        if monitor.welch.segments:
            comparison = compare_spectra(self.target.scaled_db(level_db), monitor.welch.estimate())
            errors = comparison.summary()
            beyond = np.abs(np.nan_to_num(comparison.db_error)) > s.warning_db
            if np.any(beyond):
                monitor.warnings.append(f"{int(np.count_nonzero(beyond))} lines beyond +-{s.warning_db:g} dB")
        errors["rig_clipped_samples"] = rig_clipped
        seconds["comparison"] = _time.perf_counter() - started
        return RandomPlay(index, kind, level_db, time, played, measured, comparison, errors, drive.clipped,
                          monitor.warnings, aborted, seconds)


def hermitian_sqrt_sym(S) -> np.ndarray:
    """The Hermitian square root ``V sqrt(Lambda) V^H`` of Hermitian positive semi-definite ``S`` (..., n, n)."""
    w, v = np.linalg.eigh(0.5 * (S + np.conj(np.swapaxes(S, -1, -2))))
    return (v * np.sqrt(np.clip(w, 0.0, None))[..., None, :]) @ np.conj(np.swapaxes(v, -1, -2))


class _Feed:
    """The drive's blocks as the player asks for them; after an abort the next block ramps down, then none."""

    def __init__(self, time, drive, block: int, shutdown: float, sample_rate: float):
        self.time, self.drive, self.block, self.ramp = time, drive, block, int(round(shutdown * sample_rate))
        self.stop, self.given = False, 0

    def __iter__(self):
        n = self.time.size
        while self.given < n:
            a = self.given
            if self.stop:
                b = min(n, a + max(self.ramp, 1))
                fall = np.cos(0.5 * np.pi * np.arange(1, b - a + 1) / (b - a)) ** 2
                self.given = b
                self.drive = self.drive[:b].copy()
                self.drive[a:b] *= fall[:, None]
                yield self.time[a:b], self.drive[a:b]
                return
            b = min(n, a + self.block)
            self.given = b
            yield self.time[a:b], self.drive[a:b]


def _play_watched(player, time, drive, monitor: _Monitor, *, block: int, shutdown: float):
    """Play ``drive`` watched by ``monitor``: streamed in blocks where the player streams (``stream(blocks)``
    yielding each block's measurement), else whole and watched after. Returns what was played and measured,
    and why it was aborted (None when it was not)."""
    feed = _Feed(time, drive, block, shutdown, monitor.c.fs)
    pieces, aborted, at, interrupt = [], None, 0, None
    if hasattr(player, "stream"):
        stream = player.stream(iter(feed))

        def measure():
            nonlocal at, aborted
            for y in stream:
                y = np.asarray(y, dtype=float)
                if y.ndim != 2 or y.shape[1] != 6 or y.shape[0] > time.size - at or not np.all(np.isfinite(y)):
                    raise MicrovibError(f"the player's measurement of a block is {y.shape} or not finite, not "
                                        "(samples, 6)")
                pieces.append(y)
                t = time[at:at + y.shape[0]]
                at += y.shape[0]
                if aborted is None:
                    aborted = monitor.block(t, y)
                    feed.stop = aborted is not None
        try:
            measure()
        except (MicrovibError, LimitError, RuntimeError, ValueError) as exc:
            aborted = f"the player failed: {exc}"
        except BaseException as exc:            # Ctrl-C, a signal: ramp down where the stream still runs
            if not isinstance(exc, KeyboardInterrupt) and not hasattr(exc, "signum"):
                raise
            interrupt, feed.stop = exc, True
            aborted = "interrupted; the drive ramped down"
            try:
                measure()
            except Exception:                   # the stream was stopped by the interrupt itself
                aborted = "interrupted while the player computed; its stream ended there"
        measured = np.concatenate(pieces) if pieces else np.zeros((0, 6))
        n = measured.shape[0]
        return time[:n], feed.drive[:n], measured, aborted, interrupt
    measured = np.asarray(player.play(time, drive), dtype=float)
    if measured.shape != (time.size, 6) or not np.all(np.isfinite(measured)):
        raise MicrovibError(f"the player returned {measured.shape} (or values not finite), not ({time.size}, 6)")
    for a in range(0, time.size, block):
        aborted = monitor.block(time[a:a + block], measured[a:a + block])
        if aborted:
            n = min(time.size, a + 2 * block)
            return time[:n], drive[:n], measured[:n], aborted + " (found after the play: this player plays whole " \
                                                                "records)", None
    return time, drive, measured, None, None
