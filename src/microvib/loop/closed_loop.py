"""The loop on a machine: excite, identify, calibrate, plan, play, iterate, as a library object.

:class:`ClosedLoop` drives a :class:`~microvib.machine.rig.Player` (the virtual rig,
the engine, your acquisition) towards a target and keeps what it measured.
Each step is a method with a typed result, so a notebook can run them one by
one; :meth:`ClosedLoop.run` runs them all:

1. :meth:`~ClosedLoop.excite`: six uncorrelated band-limited random drives,
   ramped, within the limits, from :attr:`LoopSettings.excitation_band`'s
   low edge (2 Hz: below the suspension modes) up;
2. :meth:`~ClosedLoop.identify`: the 6x6 response (H1) of that play;
3. :meth:`~ClosedLoop.calibrate`: the design fitted to the response above the
   modes and, in time, to the play's own low band (the modes; from rest, no
   leakage: :mod:`microvib.loop.records`), the drive path's hold and delay
   included (:mod:`microvib.loop.calibration`). A fit that is not credible is not
   planned on (unless :attr:`LoopSettings.accept_calibration`): the loop says
   why and goes on with the design and, for its steps, the identified
   response where it has one;
4. :meth:`~ClosedLoop.plan`: the exact plan on the model for the wrench its
   chain shows as the target, the path compensated;
5. :meth:`~ClosedLoop.play` and :meth:`~ClosedLoop.step`: each step corrects
   the best drive so far (``d + B b(f) H^+ (r - y)``, tone by tone or line by
   line), with less gain ``b(f)`` where the response is uncertain
   (:func:`~microvib.loop.iteration.safe_gains` of the posterior's spread and of
   the model's disagreement with the identified response) and half the gain
   from then on at lines whose error grew. A play that comes out worse than
   the best is stepped back (half the step, replayed) up to
   :attr:`LoopSettings.step_backs` times. A play whose error fell by less
   than :data:`REFIT_RATIO` adds itself to the calibration's data (a tone
   play's phasors, a series' low band), which is fitted again from where it
   was.

The design's own plan is played too when the first plan's play comes out
worse than the design's would have (predicted from that play and the
model's response to the difference of the two drives), or the calibration
is not trusted: the result is never worse than it. The loop stops at the
tolerance, after :attr:`LoopSettings.iterations` plays, at the noise floor,
or when stepping back no longer helps; the best play is the result.

What the loop assumes of the hardware: that a drive's samples reach the legs
through a hold or a smooth reconstruction, a delay and gains that it fits,
that the machine is linear about its nominal pose to the order of the
motion, and that the chain is the one declared (a resonance it lacks is
found and fitted as a mount resonance). What it finds by itself: the hold,
the delay, the mechanics within the tolerances, the chain's sensitivities
and resonances, and whether its own model can be trusted.
"""

from __future__ import annotations

import numpy as np

from ..disturbance.spectrum import compare_series, compare_tones, content_band
from ..disturbance.spectral_target import SpectralTarget
from ..disturbance.targets import ToneTable
from ..disturbance.wheel import WheelModel, wheel_tone_table
from ..errors import LimitError, MicrovibError
from ..mechanics.modes import normal_modes
from ..machine.limits import PlayLimitError, PlayLimits
from ..planning.request import ramped_over
from .calibration import MODE_MARGIN, Calibration, calibrate
from .identification import FrequencyResponse, estimate_frf, random_excitation
from .iteration import ramped_tones, series_noise_floor_pct, stop_reason
from .records import low_band_record, tone_phasors
from .results import (Excitation, LoopResult, LoopSettings, Observer, Play, PlayAborted, counted,
                      interactive_progress, score)
from .play_watch import measure, measurement_noise
from .step_response import step_response, step_uncertainty
from .play_checks import design_would_be_better, refuse_beyond_machine
from .play_learner import PlayLearner
from .random_control import RandomControl, RandomSettings
from .steps import (NOISE_MARGIN, GainMemory, Iteration, _needed_duration, _series_errors, _tone_errors, _tone_noise,
                    iterate_drive, plan_for, planned_correction)

__all__ = ["ClosedLoop", "Excitation", "Iteration", "LoopResult", "LoopSettings", "NOISE_MARGIN", "Observer", "Play",
           "iterate_drive", "planned_correction"]

#: A play whose error fell by less than this ratio (from the best before it) joins the calibration's data.
REFIT_RATIO = 0.3
#: A series whose RMS error is within this factor of its noise's RMS is at its noise floor: the loop stops.
SERIES_FLOOR_STOP = 1.25
#: The low band of a record for the calibration ends at this many times MODE_MARGIN times the highest mode.
LOW_BAND_FACTOR = 1.2


class ClosedLoop:
    """The loop of one target on one machine (the module docstring).

    Parameters
    ----------
    design_rig : VirtualRig
        The design as the loop models it: machine, drive path and declared chain
        (:func:`microvib.files.model_file.model_rig`).
    player : Player
        ``play(time, drive) -> measured``.
    target : ToneTable, SampledTarget, WheelModel or SpectralTarget
        The wrench the measurement should show; a spectral target is a random test (:mod:`.random_control`).
    settings : LoopSettings
    random : RandomSettings, optional
        How a random test is run (its plays, levels and limits).
    priors : dict, optional
        The calibration's prior spreads by tolerance key.
    progress : callable, optional
        ``progress(message)`` at each step; by default printed on standard error in an interactive session
        (a terminal or a notebook) and silent elsewhere.
    observer : object, optional
        Told of each result as it arrives (methods of :class:`~microvib.loop.results.Observer`).
    limits : PlayLimits, optional
        Limits declared beside the design's (a rig file's, say). Every play is checked against the tightest of
        these, the design's and the player's own (``player.declared_limits``, a :class:`RigPlayer`'s rig) before
        it is played (:meth:`check_play`); one that would pass a limit is not played.
    """

    def __init__(self, design_rig, player, target, settings: LoopSettings = LoopSettings(), *, priors=None,
                 progress=None, observer=None, random: RandomSettings | None = None, limits: PlayLimits | None = None):
        settings.check()
        self.random = random or RandomSettings()
        self.random.check()
        if isinstance(target, WheelModel) and not target.is_run_up:
            target = wheel_tone_table(target)        # a constant-speed wheel is its tones, as iterate and compare take it
        if isinstance(target, ToneTable):
            top = float(np.max(target.frequencies))
            if top >= 0.5 * settings.sample_rate:
                raise MicrovibError(f"a tone at {top:g} Hz is at or above the Nyquist frequency of "
                                    f"{settings.sample_rate:g} Hz")
        self.warnings = []                  # what the loop's console said that its results should keep
        aa = getattr(design_rig, "anti_alias_hz", None)
        if aa is not None and aa >= 0.5 * settings.sample_rate:
            self.warnings.append(
                f"the records alias: the measuring chain's anti-alias filter ({aa:g} Hz, as declared) lies at or "
                f"above the Nyquist frequency of the sample rate {settings.sample_rate:g} Hz "
                f"({0.5 * settings.sample_rate:g} Hz), so what the wrench holds between them folds into the band, "
                f"as on hardware, and the calibration fits the folding; play at more than {2 * aa:g} Hz to avoid it")
        self.design_rig = design_rig
        self.player = player
        self.target = target
        self.settings = settings
        self.priors = priors or {}
        self.progress = progress or interactive_progress()
        self.observer = observer or Observer()
        self.tones = isinstance(target, ToneTable)
        self.highest_mode = float(np.max(normal_modes(design_rig.machine).frequencies_hz))
        self.limits = ((limits or PlayLimits()) | PlayLimits.declared_by(design_rig.machine, "the design")
                       | (getattr(player, "declared_limits", None) or PlayLimits()))
        self.noise_density = None           # the measurement's noise [unit/sqrt(Hz)] (6,), once the excitation shows it

    def check_play(self, time, drive, what: str) -> dict:
        """Refuse (:class:`~microvib.planning.limits.PlayLimitError`) a drive that would pass a declared limit:
        force, stroke, current and voltage, peak and RMS, as the design predicts them."""
        return self.limits.check(self.model, time, drive, what=what)

    def clipped_note(self) -> int:
        """What the player says it clipped of the last play (a rig's drive samples at its coils' limit); told."""
        clipped = int(getattr(self.player, "last_clipped", 0) or 0)
        if clipped:
            self.progress(f"  the rig clipped {clipped} drive samples at its coils' limit in this play")
        return clipped

    def refuse_beyond_machine(self) -> None:
        """Before any play: a target the machine cannot make within its limits is refused, with its margin
        (:func:`.play_checks.refuse_beyond_machine`)."""
        refuse_beyond_machine(self)

    @property
    def model(self):
        return self.design_rig.machine

    # --- identification -------------------------------------------------------------------------

    def _excitation_level(self) -> np.ndarray:
        """RMS per leg in the drive's unit: leg force [N]; with ``[actuators]`` the command [V] that gives that
        force through the design's coils at the excitation band's geometric middle."""
        s = self.settings
        if self.model.actuators is None:
            return np.full(6, s.excitation_level)
        middle = float(np.sqrt(max(s.excitation_band[0], 1.0) * s.excitation_band[1]))
        return s.excitation_level / np.abs(self.model.actuators.force_per_command([middle])[0])

    def excite(self) -> Excitation:
        """Play the identification drive."""
        s = self.settings
        self.progress(f"excite: {s.excitation_duration:g} s, {s.excitation_band[0]:g}-{s.excitation_band[1]:g} Hz, "
                      f"{s.excitation_level:g} N rms of leg force per leg")
        t, u = random_excitation(sample_rate=s.sample_rate, duration=s.excitation_duration, band=s.excitation_band,
                                 level=self._excitation_level(), ramp=s.excitation_ramp, seed=0)
        self.check_play(t, u, "the excitation")
        self.observer.playing(0, "excitation", t, u)
        self.progress("play the excitation")
        y = self._measure(t, u, "the excitation")
        self.clipped_note()
        excitation = Excitation(t, u, y)
        self.noise_density = measurement_noise(excitation)
        self.observer.excitation(excitation)
        return excitation

    def _measure(self, time, drive, what: str) -> np.ndarray:
        """The player's measurement of a whole drive, checked (n, 6), finite; streamed where the player streams,
        an interrupt in it raised after its ramp down."""
        _, _, measured, aborted, interrupt = measure(self, time, drive, what)
        if interrupt is not None:
            raise interrupt
        if aborted is not None:
            raise MicrovibError(f"{what}: {aborted}")
        return measured

    def noise_at(self, excitation: Excitation):
        """The measurement's noise as the excitation shows it (:func:`.play_watch.measurement_noise`), taken
        white across the band, as ``f -> (f, 6)`` PSDs [unit^2/Hz]; None where it cannot say."""
        density = measurement_noise(excitation)
        if density is None:
            return None
        return lambda f: np.broadcast_to(density ** 2, (np.size(f), 6)).copy()

    def identify(self, excitation: Excitation) -> FrequencyResponse:
        """H1 of the excitation's play over its steady part."""
        s = self.settings
        t = excitation.time
        frf = estimate_frf(t, excitation.drive, excitation.measured, resolution=s.resolution,
                           window=(t[0] + s.excitation_ramp, t[-1] - s.excitation_ramp))
        self.observer.identified(frf)
        return frf

    def low_band(self, time, drive, measured):
        """A record's low band for the calibration (up to :data:`LOW_BAND_FACTOR` MODE_MARGIN times the highest
        mode), or None where the record is too short or too noisy to say anything there."""
        cutoff = LOW_BAND_FACTOR * MODE_MARGIN * self.highest_mode
        record = low_band_record(time, drive, measured, cutoff_hz=cutoff)
        if not np.all(np.isfinite(record.sigma)) or record.drive.shape[0] < 50:
            return None
        return record

    def calibrate(self, frf, excitation: Excitation | None = None, *, records=(), phasors=(), warm_start=None
                  ) -> Calibration:
        """Fit the design to the identified response and the records (the excitation's low band by default)."""
        records = list(records)
        if excitation is not None:
            record = self.low_band(excitation.time, excitation.drive, excitation.measured)
            if record is not None:
                records.insert(0, record)
        return calibrate(self.design_rig, frf, sample_rate=self.settings.sample_rate,
                         excited=tuple(self.settings.excitation_band), priors=self.priors, records=records,
                         phasors=phasors, warm_start=warm_start, max_iterations=60 if warm_start is None else 25)

    # --- planning and playing --------------------------------------------------------------------

    def target_duration(self) -> float:
        if self.tones:
            return self.settings.duration
        if hasattr(self.target, "speed"):      # a wheel: its run-up, or the drive's duration at constant speed
            return float(self.target.speed.duration) or self.settings.duration
        return float(np.ptp(self.target.time))

    def plan(self, rig, duration: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(time, drive)``: the exact plan on ``rig``'s machine for the wrench that its chain shows as the
        target, the drive path's hold and delay compensated (:func:`~microvib.loop.steps.plan_for`)."""
        s = self.settings
        return plan_for(rig, self.target, sample_rate=s.sample_rate,
                        duration=self.target_duration() if duration is None else duration, ramp=s.ramp)

    def play(self, time, drive, *, index: int, kind: str, note: str = "") -> Play:
        """Play a drive for the target and compare what it gave with the target."""
        s = self.settings
        self.check_play(time, drive, f"play {index} ({kind})")
        self.observer.playing(index, kind, time, drive)
        self.progress(f"play {index} ({kind})")
        reference = self.target.wrench(time) if self.tones else ramped_over(self.target, time, s.ramp)
        time, drive, measured, aborted, interrupt = measure(self, time, drive, f"play {index} ({kind})", reference)
        clipped = self.clipped_note()
        if aborted is not None:                     # kept as far as it played, then told, then raised
            play = Play(index, kind, time, drive, measured, None, {"aborted": aborted, "clipped_samples": clipped},
                        float("inf"), float("inf"), note=note, aborted=aborted)
            self.observer.played(play)
            self.progress(f"  aborted: {aborted}")
            if interrupt is not None:
                raise interrupt
            raise PlayAborted(play)
        if self.tones:
            comparison = compare_tones(self.target, time, measured, ramp=s.ramp)
            errors = _tone_errors(comparison)
            _, sigma = _tone_noise(self.target, time, measured, s.ramp)
            play = Play(index, kind, time, drive, measured, comparison, errors, errors["max_vector_error_pct"],
                        sigma, note=note)
            told = (f"  amplitude {errors['max_difference_pct']:.3g} %, phase {errors['max_phase_error_deg']:.3g}"
                    f" deg, vector {errors['max_vector_error_pct']:.3g} % (largest over tones and channels; "
                    f"noise {sigma:.2g} % on the weakest tone)")
        else:
            band = self.series_band(reference)
            comparison = compare_series(time, reference, measured, band=band, ramp=s.ramp)
            errors = _series_errors(comparison)
            floor = series_noise_floor_pct(reference, measured, s.sample_rate, band, drive=drive)
            play = Play(index, kind, time, drive, measured, comparison, errors, errors["rms_error_pct"], floor,
                        reference, note)
            told = (f"  RMS error {play.error:.3g} %, TRAC {errors['trac_min']:.6f} (worst channel; the noise "
                    f"alone {floor:.2g} %)")
        play.errors["noise_floor_pct"] = play.noise_floor_pct
        play.errors["clipped_samples"] = clipped
        self.observer.played(play)                  # kept before it is told: nothing printed is lost
        self.progress(told)
        return play

    def series_band(self, reference) -> tuple[float, float]:
        """Where a series is corrected and measured: the target's content, within the identified band."""
        s = self.settings
        try:
            return content_band(reference, s.sample_rate,
                                within=(min(s.excitation_band[0], 1.0), min(s.excitation_band[1], 0.45 * s.sample_rate)))
        except ValueError as exc:
            raise MicrovibError(f"{exc}, the identified band") from None

    def done(self, play: Play) -> bool:
        s = self.settings
        if self.tones:
            return play.errors["max_difference_pct"] <= s.tolerance_pct and \
                play.errors["max_phase_error_deg"] <= s.tolerance_deg
        return play.error <= s.tolerance_pct

    # --- the step ----------------------------------------------------------------------------------

    def uncertainty_at(self, frequencies, calibration: Calibration | None, frf: FrequencyResponse | None):
        """The relative uncertainty of the step's response at ``frequencies`` (f,)
        (:func:`.step_response.step_uncertainty`)."""
        return step_uncertainty(self, frequencies, calibration, frf)

    def step_response(self, calibration: Calibration | None, trusted: bool, frf):
        """``response_at(f) -> (f, 6, 6)`` for the step (:func:`.step_response.step_response`)."""
        return step_response(self, calibration, trusted, frf)

    # --- the whole loop ------------------------------------------------------------------------------

    def run(self) -> LoopResult:
        """Excite, identify, calibrate, plan, play and iterate until a stop (the module docstring)."""
        s = self.settings
        spectral = isinstance(self.target, SpectralTarget)
        for warning in self.warnings:
            self.progress(f"warning: {warning}")
        self.refuse_beyond_machine()                # before any play: a target the machine cannot make
        excitation = self.excite()
        frf = self.identify(excitation)
        self.progress("calibrate the design to the identified response and the excitation's low band")
        cal = self.calibrate(frf, excitation)
        trusted = cal.credible or s.accept_calibration
        self.progress(f"  misfit {cal.misfit_design_pct:.3g} % (design) -> {cal.misfit_pct:.3g} % (calibrated); "
                      + cal.verdict().replace("\n", "; "))
        if not cal.credible:
            self.progress("  " + ("planning on it all the same (accept_calibration)" if trusted else
                                  "not planning on it: the design's plan, and the identified response for the steps"))
        self.observer.calibrated(cal, trusted)
        result = LoopResult(excitation, frf, cal, trusted)
        if spectral:
            control = RandomControl(self, self.target, self.random, self.step_response(cal, trusted, frf),
                                    cal.model if trusted else self.model, cal.rig if trusted else self.design_rig,
                                    noise_at=self.noise_at(excitation))
            result.stopped = control.run(result.plays)
            result.refused = getattr(control, "refused", None)
        else:
            self._iterate(result, frf)
        best = result.best
        if best is not None and np.isfinite(best.error):
            self.progress(f"{result.stopped}; the best play is play {best.index} ({best.kind}), "
                          f"{best.error:.4g} {'dB RMS' if spectral else '%'}")
        elif result.plays:
            self.progress(f"{result.stopped}; no play lasted long enough for an estimate")
        else:
            self.progress(f"{result.stopped}; nothing was played")
        return result

    def _candidate(self, plan_rig, duration, corrections=None, drive=None, *, kind: str, note: str):
        """A drive to play: for tones the plan on ``plan_rig`` at ``duration`` plus the tone ``corrections``
        (phasors, which do not depend on the length); for series the given ``drive`` (the plan's when None)."""
        if self.tones and corrections is None:
            corrections = np.zeros((self.target.frequencies.size, 6), dtype=complex)
        key = (id(plan_rig), round(duration, 9))
        if key not in self._plans:
            self._plans[key] = self.plan(plan_rig, duration)
        time, planned = self._plans[key]
        if drive is None:
            drive = planned
            if corrections is not None and np.any(corrections != 0):
                drive = planned + ramped_tones(self.target.frequencies, corrections, time, self.settings.ramp)
        return {"time": time, "drive": drive, "kind": kind, "note": note, "rig": plan_rig, "duration": duration,
                "corrections": corrections}

    def _iterate(self, result: LoopResult, frf) -> None:
        s = self.settings
        cal, trusted = result.calibration, result.trusted
        plays = result.plays
        memory = GainMemory(self.tones)             # halves the gain where the error grew
        data = {"phasors": [], "records": []}
        self._plans = {}
        learner = PlayLearner(self, cal, frf, trusted)
        result.learnt = learner
        duration = self.target_duration()
        try:
            pending = self._candidate(cal.rig if trusted else self.design_rig, duration,
                                      kind="plan" if trusted else "design plan",
                                      note="the calibrated model's exact plan" if trusted else "the design's exact plan")
        except LimitError as exc:
            result.stopped = f"the plan would exceed a limit ({exc}); nothing played"
            return
        design_played = not trusted
        base, base_candidate = None, None           # the best play, which each step corrects, and its making
        last_step = None                            # (origin play, its candidate, the step's drive change)
        backs = 0
        for k in range(1, s.iterations + 1):
            try:
                play = self.play(pending["time"], pending["drive"], index=k, kind=pending["kind"], note=pending["note"])
            except PlayLimitError as exc:
                result.stopped, result.refused = f"stopped before playing it: {exc}", exc.summary()
                return
            except LimitError as exc:
                result.stopped = f"the next drive would exceed a limit ({exc}); stopped before playing it"
                return
            except PlayAborted as exc:
                plays.append(exc.play)
                result.stopped = f"play {k} ({exc.play.kind}) aborted: {exc.play.aborted}"
                return
            plays.append(play)
            learner.add(play)                       # every play teaches the response at the target's lines
            if self.done(play):
                result.stopped = f"the tolerance is met after {counted(k, 'play')}"
                return
            if not self.tones and play.error <= SERIES_FLOOR_STOP * play.noise_floor_pct:
                result.stopped = (f"the error is the measurement's noise after {counted(k, 'play')}: {play.error:.4g} %, the "
                                  f"noise alone {play.noise_floor_pct:.2g} % (RMS in the band); a correction "
                                  "would only add the noise to the drive")
                return
            if k == s.iterations:
                result.stopped = f"{counted(k, 'play')} done without meeting the tolerance"
                return
            if base is not None and score(play) >= score(base):
                memory.grew(base, play)
                reason = stop_reason(play.error, base.error, max(play.noise_floor_pct, base.noise_floor_pct))
                if reason is not None and reason[0] == "floor":
                    result.stopped = reason[1]
                    return
                if play.kind != "design plan":
                    if backs >= s.step_backs or last_step is None:
                        result.stopped = (f"the loop diverges: the error grew from {base.error:.4g} % to "
                                          f"{play.error:.4g} % and {backs} new steps from the best did not help; "
                                          f"the best is play {base.index}")
                        return
                    backs += 1
                    # a new step from the best, with the response the worse play taught (its lines' gain halved)
                    pending, change = self._next_step(base, base_candidate, learner, memory)
                    pending.update(kind="step back", note=f"a new step from play {base.index} with the response "
                                                          f"learnt from play {play.index}")
                    last_step = (base, base_candidate, change)
                    continue
                play, made = base, base_candidate   # the design's plan did worse: step from the best
            else:
                previous = base
                base, base_candidate, backs, made = play, pending, 0, pending
                if not design_played and k == 1:      # the design's own plan, when it would have done better
                    design_played = True
                    if self._design_would_be_better(play, learner.response_at):
                        pending = self._candidate(self.design_rig, pending["duration"], kind="design plan",
                                                  note="the design's exact plan, predicted to do better")
                        continue
                if (s.refit and trusted and previous is not None and play.error > REFIT_RATIO * previous.error
                        and play.error > 4 * play.noise_floor_pct):
                    learner.set_prior(self._refit(result, play, data), True)
            pending, change = self._next_step(play, made, learner, memory)
            last_step = (play, made, change)

    def _design_would_be_better(self, play: Play, response_at) -> bool:
        """Whether the design's own plan would have given a smaller error than ``play`` (:func:`.play_checks.design_would_be_better`)."""
        return design_would_be_better(self, play, response_at)

    def _next_step(self, play: Play, made: dict, learner, memory):
        """The next candidate from ``play`` (made as ``made``), and the step's phasors (tones) or drive change.

        Each line is stepped with the response learnt from the plays (:class:`~.play_learner.PlayLearner`), by its
        share of the gain from that response's uncertainty along the step; a series through the exact plan of its
        error on the model (the suspension modes' transients, which a line-by-line step cannot carry), asked for
        what the learnt response says the machine needs."""
        s = self.settings
        if self.tones:
            f = self.target.frequencies
            step = learner.tone_step(play, gain=s.gain, shares=memory.shares(f))
            total = made["corrections"] + step
            duration = made["duration"]
            longer = _needed_duration(play.time, play.noise_floor_pct, s)
            note = f"corrected from play {play.index}"
            if longer:
                # the noise, not the drive, would hold the error up: the plan at the new length, with the
                # corrections so far (tone phasors, independent of the length)
                self.progress(f"  the noise ({play.noise_floor_pct:.2g} % one sigma) would hide {s.tolerance_pct:g} "
                              f"%: the next drives last {longer:g} s")
                duration, note = longer, note + f", on a {longer:g} s drive"
            return self._candidate(made["rig"], duration, total, kind="step", note=note), step
        band = self.series_band(play.reference)
        drive = play.drive + learner.series_step(play, band, gain=s.gain, shares=memory.shares)
        candidate = self._candidate(made["rig"], made["duration"], drive=drive, kind="step",
                                    note=f"corrected from play {play.index}")
        return candidate, drive - play.drive

    def _refit(self, result: LoopResult, play: Play, data: dict) -> Calibration:
        """The calibration fitted again from where it was, with ``play`` among its data."""
        s = self.settings
        if self.tones:
            window = (play.time[0] + s.ramp, play.time[-1] - s.ramp)
            data["phasors"].append(tone_phasors(play.time, play.drive, play.measured, self.target.frequencies,
                                                window))
        else:
            record = self.low_band(play.time, play.drive, play.measured)
            if record is not None:
                data["records"].append(record)
        self.progress(f"  the step gained little: calibrate again with play {play.index} among the data")
        cal = self.calibrate(result.frf, result.excitation, records=data["records"], phasors=data["phasors"],
                             warm_start=result.calibration)
        result.calibrations += 1
        if cal.credible or s.accept_calibration:
            result.calibration = cal
            self.progress("  " + cal.verdict().replace("\n", "; "))
            self.observer.calibrated(cal, True)
        else:
            self.progress("  the refit is not credible; the loop keeps the calibration it had")
        return result.calibration
