"""The loop's steps from a play: the exact plan of a series' error, the noise taken out, the tone drives'
length, and one correction from files (``microvib iterate``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..disturbance.spectrum import compare_series, content_band, series_rfft
from ..disturbance.targets import SampledTarget, ToneTable
from ..errors import MicrovibError
from ..planning import plan_exact
from ..planning.commands import commands_for_plan, force_commands
from ..planning.request import ramped_over
from .iteration import SHRINK, ramped_tones, stop_reason, through_inverse

#: Tone drives are made long enough for the noise on the weakest tone, one sigma, to be this many times
#: below the tolerance: the error of a corrected drive is its own play's noise and the noise the correction
#: took in from the play before (sqrt(2) sigma per entry), the largest of some tens of entries about 3 of those.
NOISE_MARGIN = 5.0

def _tone_errors(c) -> dict:
    s = c.summary()
    return {"max_difference_pct": s["max_difference_pct"], "max_phase_error_deg": s["max_phase_error_deg"],
            "max_vector_error_pct": s["max_vector_error_pct"], "max_leakage_pct": s["max_leakage_pct"]}


def _series_errors(c) -> dict:
    return {"rms_error_pct": float(np.nanmax(c.rms_error_pct)), "rms_error_pct_per_channel": c.rms_error_pct.tolist(),
            "trac_min": float(np.nanmin(c.trac)), "trac_per_channel": c.trac.tolist()}


def plan_for(rig, target, *, sample_rate: float, duration: float, ramp: float, washout: float | None = None
             ) -> tuple[np.ndarray, np.ndarray]:
    """``(time, drive)``: the exact plan on ``rig``'s machine for the wrench that its chain shows as ``target``,
    the drive path's hold and delay compensated; amplifier commands for a machine with ``[actuators]``.
    ``washout`` [s]: the plan's rest-to-rest correction in pieces this long (:func:`~microvib.planning.plan_exact`),
    for a long record whose platform would otherwise drift."""
    from ..planning import PlanRequest
    time = PlanRequest(sample_rate, duration, ramp).time_grid()
    true_target = through_inverse(target, time, lambda f: rig.measuring_response(f, sample_rate))
    plan = plan_exact(rig.machine, true_target, sample_rate=sample_rate, duration=duration, ramp=ramp,
                      washout=washout)
    if rig.machine.actuators is not None:     # the commands that give the planned forces, the path
        commands, _, _ = commands_for_plan(rig.machine, plan.trajectory)         # compensated on them
        return plan.time, rig.path.compensate(commands, sample_rate)
    return plan.time, force_commands(rig.machine, rig.path.compensate(plan.leg_forces, sample_rate))


def planned_correction(rig, time, drive, measured, reference, *, band, ramp: float, line_gains=None,
                       transform=None) -> np.ndarray:
    """The drive change (n, 6) that makes ``rig`` give a played record's error ``reference - measured``: the
    error in ``band`` (each line by its share of the gain, ``line_gains(f)``, and less its noise) planned
    exactly on the model from rest, through its chain and drive path.

    A line-by-line step, ``H^+(f) E(f)``, takes the record as periodic; near a suspension mode whose ringing
    outlasts the record (1 % damping at 5 Hz rings for 3 s), it is not, and such a step grows the error there.
    Planned in time, the step carries the mode's transient as the model has it.

    ``transform(f, E) -> E'`` (lines in ``band``, (L,) and (L, 6)), optional, maps the error to what the model
    must be asked for: the machine's response as the plays showed it against the model's
    (:meth:`~microvib.loop.play_learner.PlayLearner.series_step`).
    """
    time = np.asarray(time, dtype=float)
    fs = 1.0 / (time[1] - time[0])
    n = time.size
    f = np.fft.rfftfreq(n, 1.0 / fs)
    E = series_rfft(np.asarray(reference, dtype=float) - np.asarray(measured, dtype=float))
    lines = (f >= band[0]) & (f <= band[1]) & (f > 0)
    shares = np.zeros(f.size)
    shares[lines] = 1.0 if line_gains is None else np.clip(line_gains(f[lines]), 0.0, 1.0)
    E = E * _wiener(E, time, drive, measured)
    if transform is not None:
        E[lines] = transform(f[lines], E[lines])
    error = np.fft.irfft(E * shares[:, None], n=n, axis=0)
    true_error = through_inverse(SampledTarget(time, error), time, lambda fr: rig.measuring_response(fr, fs))
    plan = plan_exact(rig.machine, true_error, sample_rate=fs, duration=float(time[-1] - time[0]), ramp=ramp)
    if rig.machine.actuators is not None:
        commands, _, _ = commands_for_plan(rig.machine, plan.trajectory)
        return rig.path.compensate(commands, fs)
    return force_commands(rig.machine, rig.path.compensate(plan.leg_forces, fs))


def _wiener(E: np.ndarray, time, drive, measured) -> np.ndarray:
    """Each line's and channel's share (f, 6) of an error spectrum ``E`` (a record's ``rfft``) that is clearly
    not the measurement's noise: ``max(0, 1 - k N / |E|^2)``, ``N`` the white noise's expected ``|E|^2`` from
    the quiet lines (:func:`~microvib.loop.records.quiet_noise_density`), ``k`` =
    :data:`~microvib.loop.iteration.SHRINK`. A step that corrected the noise would add it to the drive, and the next
    play would carry two plays' noise."""
    from .records import quiet_noise_density
    n = np.size(time)
    sample_rate = 1.0 / float(time[1] - time[0])
    density = quiet_noise_density(time, drive, measured)
    if not np.all(np.isfinite(density)):
        return np.ones(E.shape)
    expected = n * sample_rate * density**2 / 2            # E|Y|^2 of white noise of one-sided density S
    power = np.abs(E) ** 2
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.clip(np.where(power > 0, 1.0 - SHRINK * expected[None, :] / power, 0.0), 0.0, 1.0)


def _tone_noise(target: ToneTable, time, measured, ramp: float) -> tuple[np.ndarray, float]:
    """Each channel's tone noise (one sigma) and the largest over the weakest tone's target, in %."""
    from ..disturbance.spectrum import extract_tones
    window = (time[0] + ramp, time[-1] - ramp)
    _, sigma = extract_tones(time, measured, target.frequencies, window, return_noise=True)
    r = np.abs(target.amplitudes)
    with np.errstate(divide="ignore", invalid="ignore"):
        floor = np.where(r > 0, 100 * sigma[None, :] / r, np.nan)
    finite = floor[np.isfinite(floor)]
    return sigma, float(finite.max()) if finite.size else 0.0


def _needed_duration(time, noise_pct: float, s) -> float | None:
    """The tone drive's length [s] that brings the noise on the weakest tone to the tolerance over
    :data:`NOISE_MARGIN`, or None when the drive is long enough already (or can be no longer).

    A tone's fitted amplitude in white noise has a standard deviation of ``sigma sqrt(2 / n)``: it falls as the
    square root of the steady window's length. Lengths are rounded up to 0.1 s and capped at ``max_duration``.
    """
    goal = min(s.tolerance_pct, 100 * np.radians(s.tolerance_deg)) / NOISE_MARGIN
    if noise_pct <= goal:
        return None
    steady = float(time[-1] - time[0]) - 2 * s.ramp
    needed = min(np.ceil(10 * (steady * (noise_pct / goal) ** 2 + 2 * s.ramp)) / 10, s.max_duration)
    return float(needed) if needed > float(time[-1] - time[0]) + 1e-9 else None


@dataclass(frozen=True)
class Iteration:
    """One drive correction from files (``microvib iterate``): the new drive and what the step saw."""

    drive: np.ndarray               #: (n, 6) the corrected drive
    error_pct: float                #: the largest vector (tones) or RMS (series) error before the step [%]
    noise_floor_pct: float          #: the measurement's noise on that scale [%]
    record: dict                    #: what the step saw, for the new drive's sidecar
    report: str                     #: one line for the user
    note: str | None = None         #: a stall, said but not refused


def iterate_drive(target, time, drive, measured, *, ramp: float, rig=None, frf=None, band=None, gain: float = 1.0,
                  rcond: float = 1e-3, previous_error: float | None = None, history=(),
                  tolerance: tuple[float, float] = (0.1, 0.1)) -> Iteration:
    """The corrected drive of a played drive, stepped as :class:`~.closed_loop.ClosedLoop` steps.

    Every play given, ``history`` (earlier ``(time, drive, measured)`` of the same target and length, oldest
    first) and this one, teaches the response at the target's lines (:mod:`.learnt_response`), with ``rig``'s
    response or an identified ``frf`` (a dict with ``frequency_hz``, ``H`` and optionally ``standard_error``)
    as the prior. The step is taken from the best of those plays: tones tone by tone, ``d + B b H^+ (r - y)``;
    a time series or a run-up by the exact plan of its error on ``rig`` (:func:`planned_correction`: the
    suspension modes' transients as the model has them), asked for what the learnt response says the machine
    needs, with ``rig``'s response as the prior, uncertain where an ``frf`` disagrees with it. Where the latest play is
    worse than the best, half that step is taken from the best play's drive, and the note says so. The report
    says the latest play's amplitude, phase and vector errors (tones) or RMS errors (series), and whether they
    are within ``tolerance`` ([%], [deg]; the phase for tones only), as the campaign judges a play.

    Raises
    ------
    MicrovibError
        Without earlier plays, when the error grew since ``previous_error`` (a step from a worse drive) beyond
        the noise: no step can be made from a better drive that is not given.
    """
    from .iteration import frf_tone_response, series_noise_floor_pct
    from .learnt_response import LearntResponse, series_record, tone_record
    from ..disturbance.targets import CHANNELS
    time = np.asarray(time, dtype=float)
    fs = 1.0 / (time[1] - time[0])
    if frf is not None:
        lines = np.nonzero(np.all(np.isfinite(frf["H"]), axis=(1, 2)))[0]
        frf = {k: np.asarray(frf[k])[lines] for k in ("frequency_hz", "H", "standard_error") if k in frf}
        if frf["frequency_hz"].size < 2:
            raise MicrovibError("the identified response has fewer than two finite lines")

        def response_at(f):
            return frf_tone_response(frf, f)
        known = (float(frf["frequency_hz"][0]), float(frf["frequency_hz"][-1]))
    else:
        def response_at(f):
            return rig.response(f, fs)
        known = (0.0, 0.45 * fs)

    def prior_uncertainty(f):
        """The prior's relative uncertainty: three of the identified response's standard errors, or a model's
        :data:`MODEL_UNCERTAINTY`."""
        if frf is None or "standard_error" not in frf:
            return np.full(np.size(f), MODEL_UNCERTAINTY)
        fl = frf["frequency_hz"]
        ratio = 3 * np.linalg.norm(np.nan_to_num(frf["standard_error"]), ord=2, axis=(1, 2)) / \
            np.linalg.norm(frf["H"], ord=2, axis=(1, 2))
        return np.interp(f, fl, ratio)
    plays = [(np.asarray(t, dtype=float), np.asarray(d, dtype=float), np.asarray(y, dtype=float))
             for t, d, y in history if np.shape(t) == time.shape and np.allclose(t, time)]
    plays.append((time, np.asarray(drive, dtype=float), np.asarray(measured, dtype=float)))
    if isinstance(target, ToneTable):
        f = target.frequencies
        r = target.amplitudes * np.exp(1j * target.phases)
        learnt = LearntResponse(f, response_at(f), prior_uncertainty(f))
        seen = []
        for t, d, y in plays:
            u, phasors, var = tone_record(t, d, y, f, ramp)
            learnt.add(u, phasors, var)
            with np.errstate(divide="ignore", invalid="ignore"):
                pct = np.where(np.abs(r) > 0, 100 * np.abs(r - phasors) / np.abs(r), np.nan)
                floor_pct = np.where(np.abs(r) > 0, 100 * np.sqrt(var / 2)[None, :] / np.abs(r), np.nan)
            seen.append((float(np.nanmax(pct)), pct, float(np.nanmax(floor_pct)), phasors, var))
        best = int(np.argmin([v[0] for v in seen]))
        error, error_pct, floor = seen[-1][0], seen[-1][1], seen[-1][2]
        e = r - seen[best][3]
        with np.errstate(divide="ignore", invalid="ignore"):     # what of the error is clearly not noise
            e = e * np.nan_to_num(np.clip(1.0 - SHRINK * seen[best][4][None, :] / np.abs(e) ** 2, 0.0, 1.0))
        delta, share, _ = learnt.step(e, rcond=rcond)
        factor = gain * share * (0.5 if best < len(plays) - 1 else 1.0)
        t_b, d_b, _ = plays[best]
        new = d_b + ramped_tones(f, factor[:, None] * delta, t_b, ramp)
        sv = np.linalg.svd(learnt.mean, compute_uv=False)
        y_last = seen[-1][3]
        with np.errstate(divide="ignore", invalid="ignore"):
            amplitude = np.where(np.abs(r) > 0, 100 * np.abs(np.abs(y_last) - np.abs(r)) / np.abs(r), np.nan)
            phase = np.where(np.abs(r) > 0, np.abs(np.degrees(np.angle(y_last * np.conj(r)))), np.nan)
        amplitude_max, phase_max = float(np.nanmax(amplitude)), float(np.nanmax(phase))
        met = amplitude_max <= tolerance[0] and phase_max <= tolerance[1]
        record = {"max_error_pct_before": error, "noise_floor_pct": floor,
                  "max_amplitude_error_pct_before": amplitude_max, "max_phase_error_deg_before": phase_max,
                  "tolerance_met": bool(met),
                  "error_pct_before": np.where(np.isfinite(error_pct), error_pct, -1).tolist(),
                  "dropped_singular_values": int(np.count_nonzero(sv < rcond * sv[:, :1]))}
        report = (f"error before the step: amplitude {amplitude_max:.3g} %, phase {phase_max:.3g} deg, vector "
                  f"{error:.3g} % (largest over tones and channels; the noise is {floor:.2g} % on the weakest tone)"
                  + (f"; within the tolerance ({tolerance[0]:g} %, {tolerance[1]:g} deg) as campaign judges it: no "
                     "further play is needed" if met else ""))
        errors = [v[0] for v in seen]
    else:
        reference = ramped_over(target, time, ramp)
        if band is None:       # where the target has content and the response is known
            try:
                band = content_band(reference, fs, within=(max(known[0], 1.0 / (time[-1] - time[0])),
                                                           min(known[1], 0.45 * fs)))
            except ValueError as exc:
                raise MicrovibError(f"{exc}, where the response is known: give --band") from None
        comparisons = [compare_series(t, reference, y, band=band, ramp=ramp) for t, _, y in plays]
        errors = [float(np.nanmax(c.rms_error_pct)) for c in comparisons]
        best = int(np.argmin(errors))
        fl = series_record(*plays[-1], band)[0]
        model = rig.response(fl, fs)                  # a series is planned on the model, its modes' transients
        uncertainty = np.full(fl.size, MODEL_UNCERTAINTY)
        if frf is not None:                           # where the identified response disagrees with the model
            inside = (fl >= known[0]) & (fl <= known[1])
            if np.any(inside):
                H = response_at(fl[inside])
                gap = np.linalg.norm(H - model[inside], ord=2, axis=(1, 2)) / np.linalg.norm(model[inside], ord=2,
                                                                                            axis=(1, 2))
                uncertainty[inside] = np.maximum(uncertainty[inside], gap)
        learnt = LearntResponse(fl, model, uncertainty)
        for t, d, y in plays:
            _, U, Y, var, _ = series_record(t, d, y, band)
            learnt.add(U, Y, var)
        t_b, d_b, y_b = plays[best]
        E_all = series_rfft(reference - y_b)
        mask = series_record(t_b, d_b, y_b, band)[4]
        E = (E_all * _wiener(E_all, t_b, d_b, y_b))[mask]
        delta, share, _ = learnt.step(E, rcond=rcond)
        factor = gain * (0.5 if best < len(plays) - 1 else 1.0)
        change = planned_correction(rig, t_b, d_b, y_b, reference, band=band, ramp=ramp,
                                    line_gains=lambda lines: np.interp(lines, fl, share),
                                    transform=lambda lines, err: np.einsum("lij,lj->li", learnt.prior,
                                                                           learnt.step(err, rcond=rcond)[0]))
        new = d_b + factor * change
        comparison = comparisons[-1]
        sv = np.linalg.svd(learnt.mean, compute_uv=False)
        f, spectrum = comparison.frequencies, comparison.error_amplitude
        keep = np.arange(f.size)[:: max(1, f.size // 400)]
        error = errors[-1]
        floor = series_noise_floor_pct(reference, measured, fs, band, drive=drive)
        record = {"max_error_pct_before": error, "noise_floor_pct": floor,
                  "rms_error_pct_before": comparison.rms_error_pct.tolist(), "trac_before": comparison.trac.tolist(),
                  "band_hz": [float(band[0]), float(band[1])],
                  "dropped_singular_values": int(np.count_nonzero(sv < rcond * sv[:, :1])),
                  "error_spectrum": {"frequency_hz": f[keep].tolist(), "amplitude": spectrum[keep].tolist()}}
        met = error <= tolerance[0]
        record["tolerance_met"] = bool(met)
        report = ("error before the step: RMS " + ", ".join(f"{c} {e:.3g} %" for c, e in zip(CHANNELS,
                                                                                           comparison.rms_error_pct))
                  + "; TRAC " + ", ".join(f"{t:.6f}" for t in comparison.trac)
                  + (f"; within the tolerance ({tolerance[0]:g} % RMS) as campaign judges it: no further play is "
                     "needed" if met else ""))
    record["learnt_from_plays"] = len(plays)
    record["stepped_from_play"] = best + 1
    reason = stop_reason(error, previous_error, floor)
    note = None if reason is None else reason[1]
    if len(plays) == 1:
        if reason is not None and (reason[0] == "diverges" or (reason[0] == "floor" and error > previous_error)):
            raise MicrovibError(reason[1])              # a step from a worse drive, and no better one given
    elif best < len(plays) - 1:
        note = (f"the latest play ({errors[-1]:.4g} %) is worse than play {best + 1} of {len(plays)} "
                f"({errors[best]:.4g} %): half a step from that play's drive, with the response learnt from all "
                f"{len(plays)}")
    if not np.all(np.isfinite(new)):
        raise MicrovibError("the corrected drive is not finite (a degenerate response?); nothing written")
    return Iteration(new, error, floor, record, report, note)


#: A model's response as the prior of a hand step (``microvib iterate --config``): good to a few per cent.
MODEL_UNCERTAINTY = 0.05


class GainMemory:
    """What the loop remembers of its steps: the gain halved, from then on, at the tones (or the lines, to
    0.6 Hz) whose error grew from the best play to the next."""

    def __init__(self, tones: bool):
        self.tones, self.factors = tones, {}

    def grew(self, base, play) -> None:
        """Halve the share of the tones (or lines) whose error grew by more than a fifth from ``base`` to ``play``."""
        if base is None:
            return
        if self.tones:
            before = np.nan_to_num(base.comparison.vector_error_pct)
            after = np.nan_to_num(play.comparison.vector_error_pct)
            for k in range(before.shape[0]):
                if np.max(after[k]) > 1.2 * np.max(before[k]):
                    self.factors[("tone", k)] = 0.5 * self.factors.get(("tone", k), 1.0)
            return
        f = base.comparison.frequencies
        grew = np.max(play.comparison.error_amplitude, axis=1) > 1.2 * np.max(base.comparison.error_amplitude, axis=1)
        for k in np.nonzero(grew)[0]:
            key = ("hz", round(float(f[k]), 1))
            self.factors[key] = 0.5 * self.factors.get(key, 1.0)

    def shares(self, frequencies) -> np.ndarray:
        """Each tone's (by index) or line's (by frequency) share of the gain (f,)."""
        f = np.atleast_1d(np.asarray(frequencies, dtype=float))
        out = np.ones(f.size)
        if self.tones:
            for k in range(f.size):
                out[k] = self.factors.get(("tone", k), 1.0)
            return out
        if self.factors:
            keys = sorted((hz, g) for (_, hz), g in self.factors.items())
            grid = np.array([k[0] for k in keys])
            gains = np.array([k[1] for k in keys])
            nearest = np.abs(f[:, None] - grid[None, :]).argmin(axis=1)
            close = np.abs(f - grid[nearest]) <= 0.6
            out[close] = gains[nearest[close]]
        return out
