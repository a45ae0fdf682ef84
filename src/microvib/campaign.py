"""``microvib campaign``: the whole loop on a machine, every drive and measurement kept as files.

Edge module. The steps, each the library call behind one file-based command:

1. **excite** (:func:`~microvib.identification.random_excitation`): six
   uncorrelated band-limited random drives, ramped, within the limits;
2. **play** it (a :class:`~microvib.rig.Player`: the virtual rig, or the
   user's acquisition command);
3. **identify** the 6x6 response (H1, :func:`~microvib.identification.estimate_frf`);
4. **calibrate** the design to it (:func:`~microvib.calibration.calibrate`);
5. **plan** exactly on the calibrated model, for the wrench that the
   calibrated measuring chain shows as the target
   (:func:`~microvib.iteration.through_inverse`), the DAC's hold compensated;
6. **play** and **iterate** (:func:`~microvib.iteration.tone_correction`,
   :func:`~microvib.iteration.series_correction`) with the calibrated
   model's response, until the tolerance is met or the plays run out, the
   tone drives made as long as the measured noise needs
   (:data:`NOISE_MARGIN`). A step that gains less than a tenth stops the loop
   (:func:`~microvib.iteration.stop_reason`: at the noise floor, diverging or
   stalling), and the best drive so far is the result.
"""

from __future__ import annotations

import base64
import dataclasses
import hashlib
import html
import time as _time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .calibration import calibrate
from .config import LoadedModel, model_file_text, rig_from_table
from .errors import LimitError, MicrovibError
from .files import atomic_output, drive_columns, write_columns, write_json, write_text
from .identification import estimate_frf, random_excitation
from .iteration import (ramped_tones, series_correction, series_noise_floor_pct, stop_reason, through_inverse,
                        tone_correction)
from .planning import PlanRequest, compensate_zero_order_hold, plan_exact
from .planning.commands import commands_for_plan, force_commands
from .planning.limits import check_drive_limits
from .planning.request import ramped_over
from .order_tracking import compare_run_up
from .spectrum import compare_series, compare_tones, content_band
from .targets import CHANNELS, ToneTable
from .wheel import RPM

#: Tone drives are made long enough for the noise on the weakest tone, one sigma, to be this many times
#: below the tolerance: the error of a corrected drive is its own play's noise and the noise the correction
#: took in from the play before (sqrt(2) sigma per entry), the largest of some tens of entries about 3 of those.
NOISE_MARGIN = 5.0
#: The speed step of a run-up's order tracking in the report [rpm].
ORDER_SPEED_STEP_RPM = 50.0


def _command_level(model, s) -> np.ndarray:
    """The excitation's RMS per leg in the drive's unit: ``excitation_level`` is leg force [N]; with
    ``[actuators]`` it becomes the command [V] that gives that force through the design's coils and
    amplifier, at the excitation band's geometric middle (legs held)."""
    if model.actuators is None:
        return np.full(6, s.excitation_level)
    middle = float(np.sqrt(max(s.excitation_band[0], 1.0) * s.excitation_band[1]))
    return s.excitation_level / np.abs(model.actuators.force_per_command([middle])[0])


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
class CampaignSettings:
    """What the loop asks of the hardware: rates, durations, levels, and when to stop."""

    sample_rate: float = 20_000.0            #: drive and acquisition rate [Hz]
    excitation_duration: float = 4.0         #: [s], ramps included
    excitation_band: tuple = (10.0, 1000.0)  #: [Hz]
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


class RigPlayer:
    """The virtual rig as a :class:`~microvib.rig.Player` whose noise differs from play to play, as hardware's:
    drawn from the rig's seed and the drive's bytes."""

    def __init__(self, rig):
        self.rig = rig

    def play(self, time, drive):
        digest = hashlib.sha256(np.ascontiguousarray(drive, dtype=float).tobytes()).hexdigest()
        seed = int(hashlib.sha256(f"{self.rig.seed}:{digest}".encode()).hexdigest()[:15], 16)
        return dataclasses.replace(self.rig, seed=seed).play(time, drive)


def _tone_errors(c) -> dict:
    """A play's entry from its :class:`~microvib.spectrum.ToneComparison`."""
    s = c.summary()
    return {"max_difference_pct": s["max_difference_pct"], "max_phase_error_deg": s["max_phase_error_deg"],
            "max_vector_error_pct": s["max_vector_error_pct"], "max_leakage_pct": s["max_leakage_pct"]}


def _series_errors(c) -> dict:
    """A play's entry from its :class:`~microvib.spectrum.SeriesComparison`."""
    return {"rms_error_pct": float(np.nanmax(c.rms_error_pct)), "rms_error_pct_per_channel": c.rms_error_pct.tolist(),
            "trac_min": float(np.nanmin(c.trac)), "trac_per_channel": c.trac.tolist()}


def run_campaign(out_dir, design: LoadedModel, player, target, *, chain_table: dict | None = None,
                 settings: CampaignSettings = CampaignSettings(), priors: dict | None = None, progress=print) -> dict:
    """Run the loop; write every drive and measurement, ``summary.json`` and ``report.html`` into ``out_dir``.

    Parameters
    ----------
    design : LoadedModel
        The design; its ``[measurement]`` table, or ``chain_table``, declares the measuring chain.
    player : Player
    target : ToneTable, SampledTarget or WheelModel
        The wrench the measurement should show.
    progress : callable
        ``progress(message)`` at each step.
    """
    model = design.simulator
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    s = settings
    started = _time.perf_counter()
    columns = drive_columns(model)
    table = design.values.get("measurement", chain_table or {})
    design_rig = rig_from_table(model, table)
    fs = s.sample_rate

    # 1-3: excite, play, identify
    progress(f"excite: {s.excitation_duration:g} s, {s.excitation_band[0]:g}-{s.excitation_band[1]:g} Hz, "
             f"{s.excitation_level:g} N rms of leg force per leg")
    t_exc, u_exc = random_excitation(sample_rate=fs, duration=s.excitation_duration, band=s.excitation_band,
                                     level=_command_level(model, s), ramp=s.excitation_ramp, seed=0)
    check_drive_limits(model, t_exc, u_exc)
    write_columns(out / "excitation.csv", columns, t_exc, u_exc)
    progress("play the excitation")
    y_exc = player.play(t_exc, u_exc)
    write_columns(out / "excitation_measured.csv", ("Fx", "Fy", "Fz", "Mx", "My", "Mz"), t_exc, y_exc)
    window = (t_exc[0] + s.excitation_ramp, t_exc[-1] - s.excitation_ramp)
    frf = estimate_frf(t_exc, u_exc, y_exc, resolution=s.resolution, window=window)
    with atomic_output(out / "frf.npz", "wb") as fh:
        np.savez(fh, **frf.as_arrays())

    # 4: calibrate
    progress("calibrate the design to the identified response")
    cal = calibrate(design_rig, frf, sample_rate=fs, excited=s.excitation_band, priors=priors)
    progress(f"  misfit {cal.misfit_design_pct:.3g} % (design) -> {cal.misfit_pct:.3g} % (calibrated)")
    chain = cal.measurement_table(table) if table else None
    write_text(out / "calibrated.toml", model_file_text(cal.model, f"{design.source} calibrated by microvib "
                                                                   "campaign", chain))
    calibration = cal.summary()
    write_json(out / "calibrated.json", calibration)

    # 5: plan on the calibrated model for what the calibrated chain shows as the target
    tones = isinstance(target, ToneTable)
    if tones:
        duration = s.duration
    elif hasattr(target, "speed"):      # a wheel: its run-up, or the drive's duration at constant speed
        duration = float(target.speed.duration) or s.duration
    else:
        duration = float(np.ptp(target.time))

    def planned(duration):
        """The exact plan on the calibrated model for what the calibrated chain shows as the target."""
        time = PlanRequest(fs, duration, s.ramp).time_grid()
        true_target = through_inverse(target, time, lambda f: cal.rig.measuring_response(f, fs))
        progress(f"plan exactly on the calibrated model: {duration:g} s at {fs:g} Hz")
        plan = plan_exact(cal.model, true_target, sample_rate=fs, duration=duration, ramp=s.ramp)
        if cal.model.actuators is not None:     # the commands that give the planned forces, the DAC's hold
            commands, _, _ = commands_for_plan(cal.model, plan.trajectory)      # compensated on them
            return plan.time, compensate_zero_order_hold(commands, fs)
        return plan.time, force_commands(cal.model, compensate_zero_order_hold(plan.leg_forces, fs))
    time, drive = planned(duration)
    correction = np.zeros((target.frequencies.size, 6), complex) if tones else None    # the tones' sum of steps
    # what the plan makes the measurement show: the target under the plan's ramps; errors over the steady part
    reference = None if tones else ramped_over(target, time, s.ramp)
    band = None
    if not tones:       # corrected and measured where the target has content and the response was identified
        try:
            band = content_band(reference, fs, within=(s.excitation_band[0], min(s.excitation_band[1], 0.45 * fs)))
        except ValueError as exc:
            raise MicrovibError(f"{exc}, the identified band") from None

    def response_at(f):
        return cal.rig.response(f, fs)
    tone_response = response_at(target.frequencies) if tones else None

    plays, stop, best = [], None, None
    for k in range(1, s.iterations + 1):
        try:
            check_drive_limits(model, time, drive)
        except LimitError as exc:
            stop = f"the next drive would exceed a limit ({exc}); stopped before playing it"
            break
        name = f"drive_{k}.csv"
        write_columns(out / name, columns, time, drive)
        progress(f"play {k}")
        measured = player.play(time, drive)
        write_columns(out / f"measured_{k}.csv", ("Fx", "Fy", "Fz", "Mx", "My", "Mz"), time, measured)
        entry = {"drive": name, "measured": f"measured_{k}.csv", "duration_s": float(time[-1] - time[0]),
                 "peak_drive": np.max(np.abs(drive), axis=0).tolist()}
        if tones:
            comparison = compare_tones(target, time, measured, ramp=s.ramp)
            entry.update(_tone_errors(comparison))
            step = tone_correction(target, time, drive, measured, tone_response, ramp=s.ramp, gain=s.gain)
            entry["noise_floor_pct"] = step.noise_floor_pct
            error, floor = entry["max_vector_error_pct"], step.noise_floor_pct
            done = entry["max_difference_pct"] <= s.tolerance_pct and entry["max_phase_error_deg"] <= s.tolerance_deg
            progress(f"  amplitude {entry['max_difference_pct']:.3g} %, phase {entry['max_phase_error_deg']:.3g} deg"
                     f" (largest over tones and channels; noise {floor:.2g} % on the weakest tone)")
        else:
            comparison = compare_series(time, reference, measured, band=band, ramp=s.ramp)
            entry.update(_series_errors(comparison))
            step = series_correction(time, drive, measured, reference, response_at, band=band, gain=s.gain)
            floor = series_noise_floor_pct(reference, measured, fs, band)
            error, entry["noise_floor_pct"] = entry["rms_error_pct"], floor
            done = error <= s.tolerance_pct
            progress(f"  RMS error {error:.3g} %, TRAC {entry['trac_min']:.6f} (worst channel; the noise alone "
                     f"{floor:.2g} %)")
        plays.append(entry)
        if best is None or error < best[0]:
            best = (error, k, comparison, time, reference, measured)
        if done:
            stop = f"the tolerance is met after {k} plays"
            break
        longer = _needed_duration(time, floor, s) if tones and k < s.iterations else None
        if not longer:
            previous = plays[-2]["max_vector_error_pct" if tones else "rms_error_pct"] if len(plays) > 1 else None
            reason = stop_reason(error, previous, floor)
            if reason is not None:
                stop = reason[1]
                break
        if k == s.iterations:
            stop = f"{k} plays done without meeting the tolerance"
            break
        if tones:
            correction = correction + step.step_phasors
        if longer:
            # the noise, not the drive, would hold the error up: play longer from now on, with the
            # corrections so far (tone phasors, independent of the length) on the new length's plan
            entry["next_duration_s"] = longer
            progress(f"  the noise ({floor:.2g} % one sigma) would hide {s.tolerance_pct:g} %: the next drives "
                     f"last {longer:g} s")
            time, drive = planned(longer)
            drive = drive + ramped_tones(target.frequencies, correction, time, s.ramp)
        else:
            drive = step.drive
    final = None
    if best is not None:                # the best play's errors, and a run-up's orders against speed
        orders = None
        if hasattr(target, "speed") and target.speed.duration > 0:
            t, reference_best, measured_best = best[3:]
            orders = compare_run_up(target, t, reference_best, measured_best, ramp=s.ramp,
                                    speed_step=ORDER_SPEED_STEP_RPM * RPM)
        final = (best[2], orders)
    summary = {
        "kind": "microvib campaign", "design": design.source, "design_sha256": design.sha256,
        "settings": dataclasses.asdict(s), "target_kind": "tones" if tones else "time series",
        "excitation": "excitation.csv", "excitation_measured": "excitation_measured.csv", "frf": "frf.npz",
        "calibrated_model": "calibrated.toml", "calibration": {k: v for k, v in calibration.items()
                                                              if k != "indistinguishable"},
        "indistinguishable_combinations": len(cal.indistinguishable),
        "plays": plays, "stopped": stop,
        "final_drive": plays[best[1] - 1]["drive"] if best else None,
        "final_measured": plays[best[1] - 1]["measured"] if best else None,
        "final_errors": final[0].summary() if final else None,
        "final_order_tracking": final[1].summary(CHANNELS) if final and final[1] is not None else None,
        "wall_s": _time.perf_counter() - started,
    }
    write_json(out / "summary.json", summary)
    write_text(out / "report.html", _report(summary, cal, design_rig, frf, fs, model, final))
    progress(f"{stop}; wrote {out / 'summary.json'} and {out / 'report.html'}")
    return summary


def _report(summary: dict, cal, design_rig, frf, fs: float, model, final=None) -> str:
    """The campaign's HTML page: convergence, the response measured against the design and the calibrated
    model, the parameters' changes, the final errors and the drives' peaks against the limits."""
    from . import plots
    from .report import _table

    def img(fig, alt):
        data = base64.b64encode(plots.png_bytes(fig)).decode()
        return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{data}">'

    plays = summary["plays"]
    tones = summary["target_kind"] == "tones"
    key = "max_difference_pct" if tones else "rms_error_pct"
    f = frf.frequency_hz
    lines = (f >= 1.0) & np.all(np.isfinite(frf.H), axis=(1, 2))
    figures = [img(plots.convergence_figure([p[key] for p in plays], summary["settings"]["tolerance_pct"],
                                            "largest amplitude error [%]" if tones else "largest RMS error [%]"),
                   "convergence"),
               img(plots.frf_comparison_figure(f[lines], frf.H[lines], {
                   "design": design_rig.response(f[lines], fs), "calibrated": cal.rig.response(f[lines], fs)}),
                   "measured response against the design and the calibrated model")]
    if tones:
        rows = [[i + 1, p["max_difference_pct"], p["max_phase_error_deg"], p["max_vector_error_pct"],
                 p["max_leakage_pct"]] for i, p in enumerate(plays)]
        convergence = _table(["play", "amplitude error [%]", "phase error [deg]", "vector error [%]",
                              "leakage [%]"], rows)
    else:
        rows = [[i + 1, p["rms_error_pct"], p["trac_min"]] + p["rms_error_pct_per_channel"] for i, p in enumerate(plays)]
        convergence = _table(["play", "largest RMS error [%]", "smallest TRAC", "Fx", "Fy", "Fz", "Mx", "My", "Mz"],
                             rows, fmt="{:.6g}")
    final_section = ""
    if final is not None:
        comparison, orders = final
        final_section = (f"<h2>Final errors ({summary['final_drive']})</h2>"
                         f"<pre>{html.escape(comparison.table())}</pre>")
        if not tones:
            final_section += img(plots.series_error_figure(comparison), "error spectrum")
        if orders is not None:
            final_section += (img(plots.order_tracking_figure(orders), "order tracking")
                              + f"<pre>{html.escape(orders.table(CHANNELS))}</pre>")
    params = _table(["parameter", "design", "fitted", "change", "uncertainty", "unit"],
                    [[p.name, p.design, v, v - p.design, sd, p.unit] for p, v, sd in
                     zip(cal.parameters, cal.fitted, cal.uncertainty)], fmt="{:.5g}")
    limit = model.max_force
    peaks = _table(["play"] + [f"leg {i + 1} peak" for i in range(6)] + ["limit"],
                   [[i + 1] + p["peak_drive"] + [limit if limit is not None else "none"] for i, p in enumerate(plays)])
    return f"""<!doctype html><html><head><meta charset="utf-8"><title>microvib campaign</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:auto}} table{{border-collapse:collapse;margin:1em 0}}
td,th{{border:1px solid #bbb;padding:2px 6px;text-align:right}} img{{max-width:100%}}</style></head><body>
<h1>microvib campaign</h1>
<p>Design: {html.escape(summary['design'])}. {html.escape(str(summary['stopped']))}. Best drive:
{html.escape(str(summary['final_drive']))} (measured: {html.escape(str(summary['final_measured']))}).
Wall time {summary['wall_s']:.1f} s.</p>
<h2>Convergence</h2>{figures[0]}{convergence}
{final_section}
<h2>Identified response, design and calibrated model</h2>
<p>Misfit over {cal.lines} lines ({cal.band_hz[0]:g}-{cal.band_hz[1]:g} Hz): design {cal.misfit_design_pct:.3g} %,
calibrated {cal.misfit_pct:.3g} % (reduced chi-square {cal.reduced_chi_square:.3g}).
{len(cal.indistinguishable)} combinations of parameters the data cannot tell apart stay near the design.</p>
{figures[1]}
<h2>Parameters</h2>{params}
<h2>Drive peaks against the limit</h2>{peaks}
</body></html>
"""
