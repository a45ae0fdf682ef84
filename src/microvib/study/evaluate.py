"""How one machine of a study is evaluated: exactly as the command line does it by hand.

* ``open-loop``: the design's drive (``plan --config DESIGN``, the file the study wrote) played on the
  machine (``rig run``: the same blocks of the same file, the noise drawn from the rig's seed and the file's
  hash), compared with the target (``compare --json``'s figures);
* ``campaign``: the loop on the machine (:class:`~microvib.loop.ClosedLoop`, as ``campaign --rig``): the
  plays it took, whether it converged, the best play's figures;
* ``modes``: the machine's six natural frequencies;
* ``envelope``: each axis's smallest envelope in the band and, with a target, its margin.

The figures keep the names ``compare --json`` and ``campaign``'s ``summary.json`` use.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..disturbance.spectrum import compare_series, compare_tones, content_band
from ..disturbance.targets import CHANNELS, ToneTable
from ..errors import MicrovibError
from ..files.rig_file import load_rig_text
from ..planning.request import ramped_over

#: Each evaluation's figures, in the order of the table's columns (tones; series).
EVALUATIONS = {
    "open-loop": {"tones": ["max_difference_pct", "max_phase_error_deg", "max_leakage_pct", "max_vector_error_pct",
                            "saturated_samples"],
                  "series": ["max_rms_error_pct", "min_trac", "max_leakage_pct", "saturated_samples"]},
    "campaign": {"tones": ["plays", "converged", "calibration_trusted", "max_difference_pct", "max_phase_error_deg",
                           "max_leakage_pct", "stopped"],
                 "series": ["plays", "converged", "calibration_trusted", "max_rms_error_pct", "min_trac",
                            "max_leakage_pct", "stopped"]},
    "modes": {"any": [f"f{k}_hz" for k in range(1, 7)]},
    "envelope": {"any": [f"envelope_min_{c}" for c in CHANNELS]
                 + ["margin", "margin_limit", "margin_leg", "margin_frequency_hz"]},
}


def figure_names(evaluation: str, target_kind: str) -> list[str]:
    """The columns of ``evaluation``'s figures for a target of ``target_kind`` ("tones" or "series")."""
    kinds = EVALUATIONS[evaluation]
    return kinds.get("any") or kinds[target_kind]


@dataclass(frozen=True)
class Context:
    """What every machine of a study shares (sent to each worker once)."""

    evaluation: str
    target: object = None                  #: ToneTable, SampledTarget or WheelModel
    ramp: float = 0.1                      #: the drive's [s]
    drive_blocks: list = field(default_factory=list)   #: the drive file's blocks as ``rig run`` reads them
    drive_sha256: str = ""                 #: the drive file's hash (the rig's noise is drawn from it)
    design_text: str = ""                  #: campaign: the design's model file
    design_source: str = ""
    chain_table: dict | None = None        #: campaign: the chain the loop is told of
    settings: object = None                #: campaign: LoopSettings
    band: tuple = (1.0, 2000.0)            #: envelope [Hz]
    points: int = 200                      #: envelope
    plan: dict = field(default_factory=dict)   #: envelope: the target's plan (sample_rate, duration, ramp)


def evaluate(machine, context: Context) -> dict:
    """One machine's figures (:data:`EVALUATIONS`), or ``{"error": message}`` when it cannot be evaluated."""
    try:
        rig = load_rig_text(machine.rig_text, f"machine {machine.index}")
        return _EVALUATE[context.evaluation](rig, context)
    except MicrovibError as exc:
        return {"error": str(exc)}


def _comparison_figures(target, time, measured, ramp) -> dict:
    """``compare --json``'s headline figures of a measurement against the target."""
    if isinstance(target, ToneTable):
        summary = compare_tones(target, time, measured, ramp=ramp).summary()
        return {k: summary[k] for k in EVALUATIONS["open-loop"]["tones"][:4]}
    reference = ramped_over(target, time, ramp)
    band = content_band(reference, 1.0 / (time[1] - time[0]))
    summary = compare_series(time, reference, measured, band=band, ramp=ramp).summary()
    return {k: summary[k] for k in EVALUATIONS["open-loop"]["series"][:3]}


def _open_loop(rig, context: Context) -> dict:
    played = rig.rig.for_drive(context.drive_sha256)
    pieces = played.blocks_or_nonlinear(lambda: iter(context.drive_blocks))
    time = np.concatenate([p.time for p in pieces])
    measured = np.concatenate([p.measured for p in pieces])
    figures = _comparison_figures(context.target, time, measured, context.ramp)
    figures["saturated_samples"] = int(sum(p.saturated_samples for p in pieces))
    return figures


def _campaign(rig, context: Context) -> dict:
    from ..files.model_file import load_model_text
    from ..files.rig_file import model_rig
    from ..loop.closed_loop import ClosedLoop
    from ..machine.rig_player import RigPlayer
    design = load_model_text(context.design_text, context.design_source)
    loop = ClosedLoop(model_rig(design, context.chain_table), RigPlayer(rig.rig), context.target, context.settings,
                      progress=lambda message: None)
    result = loop.run()
    best = result.best
    figures = {"plays": len(result.plays), "calibration_trusted": bool(result.trusted), "stopped": result.stopped,
               "converged": result.stopped.startswith(("the tolerance is met", "the error is the measurement's "
                                                                               "noise"))}
    if best is not None:
        summary = best.comparison.summary()
        names = EVALUATIONS["campaign"]["tones" if loop.tones else "series"][3:6]
        figures.update({k: summary.get(k) for k in names})
    return figures


def _modes(rig, context: Context) -> dict:
    from ..mechanics.modes import normal_modes
    freqs = normal_modes(rig.rig.machine).frequencies_hz
    return {f"f{k + 1}_hz": float(f) for k, f in enumerate(freqs)}


def _envelope(rig, context: Context) -> dict:
    from ..planning.envelope import envelope, limit_values, target_margin
    machine = rig.rig.machine
    if not limit_values(machine):
        raise MicrovibError("the machine sets no limit (legs.max_force, legs.max_stroke, actuators.max_current, "
                            "actuators.max_voltage): there is no envelope")
    env = envelope(machine, np.geomspace(context.band[0], context.band[1], context.points))
    figures = {f"envelope_min_{c}": float(np.min(env.amplitude[:, k])) for k, c in enumerate(CHANNELS)}
    if context.target is not None:
        margin = target_margin(machine, context.target, **context.plan)
        figures.update(margin=margin.factor, margin_limit=margin.limit, margin_leg=margin.leg,
                       margin_frequency_hz=margin.frequency_hz)
    return figures


_EVALUATE = {"open-loop": _open_loop, "campaign": _campaign, "modes": _modes, "envelope": _envelope}
