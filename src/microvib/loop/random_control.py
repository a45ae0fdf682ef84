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
   block (:class:`~microvib.loop.random_monitor.Monitor`): a channel's peak beyond :attr:`RandomSettings.peak_abort` times its expected
   peak, or a block's in-band RMS beyond :attr:`RandomSettings.abort_db`, or (at levels from
   :attr:`RandomSettings.line_aborts_from_db` up: the lower ones equalise) a line of the running Welch
   estimate beyond the abort band by more than the averaging allows, aborts the play: the drive ramps down over
   :attr:`RandomSettings.shutdown` s from the next block asked for, and what was measured is kept. A player that
   plays whole records is watched the same way after the play.
4. **The correction** (full matrix, not only its diagonal). With ``S_m`` the play's Welch estimate at the target's
   lines (its steady part), the Hermitian positive matrix ``M`` with ``M S_m M = S_t`` (the Riccati solution,
   ``M = P^-1 (P S_t P)^(1/2) P^-1`` with ``P = S_m^(1/2)``; the identity where the play met the target) maps the
   measured wrench's spectrum onto the target's; through the model it is the drive's
   ``T = H^+ M_b H``, ``S_d <- T S_d T^H``. ``M_b`` corrects at two scales, in the matrix logarithm:

       log M_b = D_W log M_W D_W + D (log M - log M_W) D,    D_W = diag(b_W,a)^(1/2)

   ``M_W`` the same solution for both matrices' moving means over the ``W`` lines of the play's bias test
   (:mod:`~microvib.disturbance.spectral_bias`; each line weighted the same), ``b_W,a = gain max(0, 1 -
   sigma_W^2 / e_W,a^2)`` per axis from the moving means' dB error ``e_W,a`` and their floor ``sigma_W``, and
   ``D = diag(b_a)^(1/2)`` with ``b_a = gain max(0, 1 - (2 sigma)^2 / e_a^2)`` per line and axis from what
   the band leaves, ``e_a`` the line's dB error less its band's and ``sigma`` a line's floor
   (:func:`~microvib.disturbance.cross_spectra.noise_rms_db`, :data:`LINE_SHRINK`). Only the excess over the noise is corrected at
   either scale, so the drive does not take the estimates' noise in (a full step on noise would add it, play
   after play), and a bias smooth across frequency, which hides under a line's scatter, is corrected from the
   band means, where it does not.
5. **Stops** at full level when every line of every axis is within :attr:`RandomSettings.tolerance_db` and the
   coherences within :attr:`RandomSettings.coherence_tolerance` of the target; or at the statistical floor:
   the largest axis's RMS dB error within :data:`FLOOR_STOP` of a line's floor and no axis with a bias across
   frequency (:func:`~microvib.disturbance.spectral_bias.bias_test`); after the full-level plays; or on an
   abort.
"""

from __future__ import annotations

import dataclasses
import time as _time
from dataclasses import dataclass, field

import numpy as np

from ..disturbance.cross_spectra import (SpectralComparison, compare_spectra,
                                         dof_for_band, dof_for_coherence, noise_rms_db)
from ..disturbance.spectral_bias import bias_test, moving_floor_db, moving_mean
from ..disturbance.spectral_target import CHANNELS, SpectralTarget, coherence_of
from ..errors import LimitError, MicrovibError, RequestError
from ..mechanics.modes import normal_modes
from ..machine.limits import PlayLimitError
from ..planning.random_drive import check_random_limits, drive_cpsd, frame_lines, synthesize
from .random_monitor import Monitor
from .results import counted
from .streaming import play_watched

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
#: What a line leaves of its band's correction is corrected on each axis by its excess over this many of a
#: line's floor: on pure noise that adds 3 % of the noise's variance to the drive (1 sigma would add 33 %).
LINE_SHRINK = 2.0
#: An axis whose target's in-band power is not above this many times the measured noise's is not controlled.
UNDER_NOISE = 1.0
#: A controlled axis whose noise is more than this part of its target's in-band power is named before the test.
NOISE_NOTE = 0.1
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
    noise_at : callable, optional
        ``noise_at(f) -> (f, 6)``, the measurement's noise PSD [unit^2/Hz] (the loop's: read off the
        excitation's quiet lines, :meth:`~microvib.loop.closed_loop.ClosedLoop.noise_at`); none when omitted.
        A play is judged against the target plus this noise; an axis whose target lies under it in the band
        is not controlled (:meth:`noise_report`).
    """

    def __init__(self, loop, target: SpectralTarget, settings: RandomSettings, response_at, model, plan_rig=None,
                 noise_at=None):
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
        self.corrected_db = np.zeros(6)     # the band-scale noise the last correction left in the drive [dB RMS]
        noise = np.zeros((self.frame.size, 6)) if noise_at is None else np.asarray(noise_at(self.frame), float)
        if noise.shape != (self.frame.size, 6):
            raise RequestError("noise_at", f"must give (lines, 6) noise densities, got {noise.shape}")
        self.noise_frame = np.clip(np.nan_to_num(noise), 0.0, None)
        band_target = np.real(np.einsum("fii->i", self.target_frame)) * self.resolution        # in-band power
        self.band_noise = np.sum(self.noise_frame[self.inside], axis=0) * self.resolution
        self.controlled = (band_target > 0) & (band_target > UNDER_NOISE * self.band_noise)
        self.under_noise = (band_target > 0) & ~self.controlled
        self._band_target = band_target

    def noise_report(self) -> list[str]:
        """What the measured noise does to the test, an axis a line, before any play: each axis whose target
        lies under the noise in the band (not controlled) and the level it would need, and the noise's share of
        what each controlled axis will measure."""
        lines = []
        for i in range(6):
            unit = "N" if i < 3 else "N m"
            t, n = self._band_target[i], self.band_noise[i]
            if self.under_noise[i]:
                need = 10 * np.log10(UNDER_NOISE * n / t) if t > 0 else np.inf
                lines.append(f"{CHANNELS[i]}: its target, {np.sqrt(t):.3g} {unit} RMS in the band, lies under the "
                             f"measurement's noise there ({np.sqrt(n):.3g} {unit} RMS, read off the excitation's quiet "
                             f"lines); it would need {need:+.1f} dB or more to be controlled. The test goes "
                             f"on with {CHANNELS[i]} uncontrolled: played as planned, not corrected, not judged, "
                             "no aborts on it")
            elif t > 0 and n > NOISE_NOTE * t:
                lines.append(f"{CHANNELS[i]}: the measurement's noise is {100 * n / (t + n):.0f} % of what it will "
                             f"measure in the band ({np.sqrt(n):.3g} of {np.sqrt(t + n):.3g} {unit} RMS); each "
                             "play is judged against the target plus that noise")
        return lines

    def judged(self, level_db: float) -> SpectralTarget:
        """What a play at ``level_db`` is judged against: the target at that level plus the measured noise on
        the controlled axes; the uncontrolled axes' rows and columns zero (not judged)."""
        S = self.target.cpsd * 10 ** (level_db / 10)
        S = S.copy()
        index = np.arange(6)
        S[:, index, index] += self.noise_frame[self.inside] * self.controlled
        off = ~self.controlled
        S[:, off, :] = 0.0
        S[:, :, off] = 0.0
        return SpectralTarget(self.target.frequencies, S)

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
        for line in self.noise_report():
            self.loop.progress("  " + line)
        if not np.any(self.controlled):
            return "no axis's target lies above the measurement's noise in the band; nothing played"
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
                       f"{s.coherence_tolerance:g} after {counted(k, 'play')}"
            if e["biased_axes"]:
                self.loop.progress(f"  a bias smooth across frequency on {', '.join(e['biased_axes'])}: its band "
                                   f"means ({e['bias_lines']} lines) {e['band_rms_db']:.3g} dB RMS against the "
                                   f"averaging's {e['band_noise_db']:.3g} dB, about {e['bias_rms_db']:.3g} dB RMS "
                                   "of bias; corrected")
            if level == 0.0 and e["rms_db"] <= FLOOR_STOP * e["noise_rms_db"] and not e["biased_axes"]:
                lines, coherence = self.averaging_needed(play.comparison)
                return (f"at the statistical floor after {counted(k, 'play')}: {e['rms_db']:.3g} dB RMS, the averaging alone "
                        f"{e['noise_rms_db']:.3g} dB ({e['dof']:.0f} dof), no bias across frequency beyond it (band "
                        f"means {e['band_rms_db']:.3g} dB RMS, the averaging's {e['band_noise_db']:.3g} dB); at 95 % "
                        f"every line within "
                        f"{s.tolerance_db:g} dB would need about {lines:.0f} dof (plays {lines / e['dof']:.1f} times as "
                        f"long), every coherence within {s.coherence_tolerance:g} about {coherence:.0f} dof "
                        f"({coherence / e['dof']:.1f} times)")
            started = _time.perf_counter()
            Sd = self.corrected(Sd, play)
            play.seconds["correction"] = _time.perf_counter() - started
        return f"{counted(len(self.schedule()), 'play')} done"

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
        s, comparison = self.settings, play.comparison
        factor = 10 ** (play.level_db / 10)
        Sm = comparison.measured / factor
        St = comparison.target / factor
        off = ~self.controlled                      # the uncontrolled axes: as measured (no correction there)
        St[:, off, :] = Sm[:, off, :]
        St[:, :, off] = Sm[:, :, off]
        weight = np.maximum(np.real(np.einsum("fii->f", St)), np.finfo(float).tiny)[:, None, None]
        width = int(play.errors.get("bias_lines", 1))
        Sm_band, count = moving_mean(Sm / weight, width)            # each line's matrices over its neighbours',
        St_band, _ = moving_mean(St / weight, width)                # each line weighing the same
        log_line = _log_riccati(Sm, St)
        log_band = _log_riccati(Sm_band, St_band)
        e = np.nan_to_num(comparison.db_error)
        active = comparison.active
        ratio = np.where(St.diagonal(axis1=1, axis2=2).real > 0, 10 ** (e / 10), 1.0)
        e_band = 10 * np.log10(moving_mean(ratio, width)[0])                      # (m, 6) [dB]
        sigma_band = moving_floor_db(comparison.dof, comparison.correlation, count)
        sigma = noise_rms_db(comparison.dof)
        with np.errstate(divide="ignore", invalid="ignore"):
            b_band = s.gain * np.clip(1.0 - sigma_band[:, None] ** 2 / e_band ** 2, 0.0, 1.0)
            b_line = s.gain * np.clip(1.0 - (LINE_SHRINK * sigma) ** 2 / (e - e_band) ** 2, 0.0, 1.0)
        b_band = np.where(active, np.nan_to_num(b_band), 0.0)
        self.corrected_db = np.sqrt(np.mean((b_band * sigma_band[:, None]) ** 2, axis=0))
        root = np.sqrt(b_band)
        rest = np.sqrt(np.where(active, np.nan_to_num(b_line), 0.0))
        C = root[:, :, None] * log_band * root[:, None, :] + rest[:, :, None] * (log_line - log_band) * rest[:, None, :]
        Mb = _hermitian_exp(C)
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
        monitor = Monitor(self, level_db, (drive.time[0] + s.ramp, drive.time[-1] - s.ramp))
        seconds = {"synthesis": _time.perf_counter() - started}
        time, played, measured, aborted, self.interrupt = play_watched(
            self.loop.player, drive.time, drive.drive, monitor.block, block=self.frame.size - 1,
            shutdown=s.shutdown, sample_rate=self.fs, label=f"play {index} ({kind})")
        seconds["play_and_watch"] = _time.perf_counter() - started - seconds["synthesis"]
        seconds["watch"] = monitor.seconds
        rig_clipped = self.loop.clipped_note()
        started = _time.perf_counter()
        comparison, errors = None, {}
        if monitor.welch.segments:
            comparison = compare_spectra(self.judged(level_db), monitor.welch.estimate())
            errors = comparison.summary()
            errors.update(bias_test(comparison, corrected_db=self.corrected_db).summary())
            beyond = np.abs(np.nan_to_num(comparison.db_error)) > s.warning_db
            if np.any(beyond):
                monitor.warnings.append(f"{int(np.count_nonzero(beyond))} lines beyond +-{s.warning_db:g} dB")
        errors["rig_clipped_samples"] = rig_clipped
        errors["uncontrolled"] = [CHANNELS[i] for i in np.flatnonzero(self.under_noise)]
        seconds["comparison"] = _time.perf_counter() - started
        return RandomPlay(index, kind, level_db, time, played, measured, comparison, errors, drive.clipped,
                          monitor.warnings, aborted, seconds)


def _log_riccati(Sm, St) -> np.ndarray:
    """``log M`` (f, 6, 6) of the Hermitian positive ``M`` with ``M S_m M = S_t`` (the module docstring, 4), each
    line's matrices regularised by :data:`REGULARISATION` of its largest ASD."""
    scale = np.maximum(np.real(np.einsum("fii->f", St)), np.finfo(float).tiny)[:, None, None] * REGULARISATION
    eye = np.eye(St.shape[-1])
    P = hermitian_sqrt_sym(Sm + scale * eye)
    Pi = np.linalg.inv(P)
    M = Pi @ hermitian_sqrt_sym(P @ (St + scale * eye) @ P) @ Pi
    w, v = np.linalg.eigh(0.5 * (M + np.conj(np.swapaxes(M, 1, 2))))
    return (v * np.log(np.clip(w, 1e-12, None))[:, None, :]) @ np.conj(np.swapaxes(v, 1, 2))


def _hermitian_exp(C) -> np.ndarray:
    """``exp C`` of Hermitian ``C`` (f, n, n): Hermitian positive."""
    w, v = np.linalg.eigh(0.5 * (C + np.conj(np.swapaxes(C, 1, 2))))
    return (v * np.exp(w)[:, None, :]) @ np.conj(np.swapaxes(v, 1, 2))


def hermitian_sqrt_sym(S) -> np.ndarray:
    """The Hermitian square root ``V sqrt(Lambda) V^H`` of Hermitian positive semi-definite ``S`` (..., n, n)."""
    w, v = np.linalg.eigh(0.5 * (S + np.conj(np.swapaxes(S, -1, -2))))
    return (v * np.sqrt(np.clip(w, 0.0, None))[..., None, :]) @ np.conj(np.swapaxes(v, -1, -2))
