"""A drive file: a plan written with its provenance, limits checked on exactly what is written.

This is the one place that turns a planning request into files, for the
command line (``microvib plan``) and the benchmarks alike. It owns the
method table, checks the request once (through the planners), monitors
the actuator limits on the very samples that go into the file (after
zero-order-hold compensation, where asked), and writes the drive and its
sidecar ``DRIVE.json`` atomically.

The sidecar's fields and the provenance chain: :mod:`.provenance`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os

import numpy as np

from .model_file import LoadedModel
from ..errors import RequestError
from ..planning import (DriveMonitor, ExactPlanStream, plan_exact,
                        plan_frequency_domain, plan_paper)
from ..planning.commands import commands_for_plan, force_commands
from ..planning.limits import check_drive_limits
from ..planning.request import StageProgress
from .output import write_json
from .provenance import sidecar, target_provenance
from .series import COMMAND_COLUMNS, LEG_COLUMNS, drive_columns, write_columns, write_drive_stream

#: method name -> planner; each takes ``(model, target, *, sample_rate, duration, ramp, progress)``.
PLANNERS = {"exact": plan_exact, "paper": plan_paper, "frf": plan_frequency_domain}


def write_planned_drive(path, loaded: LoadedModel, target, *, target_path=None, method: str = "exact",
                        sample_rate: float = 20_000.0, duration: float = 1.0, ramp: float = 0.1,
                        zoh: bool = False, drive_path=None, washout: float | None = None,
                        progress: StageProgress | None = None, notes: dict | None = None) -> dict:
    """Plan ``target`` on ``loaded``'s model and write the drive to ``path`` with its sidecar.

    Parameters
    ----------
    path : path-like
        Drive file, CSV (``time,f1..f6``) or ``.npy``; the sidecar is
        ``path`` with the suffix ``.json``.
    loaded : LoadedModel
        The model and where it came from.
    target : ToneTable, SampledTarget or WheelModel
    target_path : path-like, optional
        The target's file, for the provenance (None: the built-in Table 4).
    method : {"exact", "paper", "frf"}
    sample_rate, duration, ramp : float
        [Hz], [s], [s]
    zoh : bool
        Divide the drive's spectrum by a zero-order hold's response
        (:func:`microvib.planning.compensate_zero_order_hold`); the limits
        are checked on the compensated signal that is written.
    drive_path : DrivePath, optional
        A drive path (hold and delay) to compensate instead, as a model file's ``[drive]`` declares it or
        ``calibrate`` fits it (:meth:`microvib.machine.drive_path.DrivePath.compensate`).
    washout : float, optional
        Exact method only: time scale of the rest-to-rest correction. [s]
    progress : callable, optional
        ``progress(stage, done, total)``.
    notes : dict, optional
        More fields for the sidecar (how the target was prepared, e.g. ``through_chain``).

    Returns
    -------
    dict
        The sidecar's content.

    Raises
    ------
    MicrovibError
        Before any file is written for a bad request; :class:`~microvib.errors.LimitError`
        when the written drive would exceed ``max_force`` or ``max_stroke`` (no file is left).
    """
    model = loaded.simulator
    if method not in PLANNERS:
        raise RequestError("method", f"must be one of {', '.join(PLANNERS)}, got {method!r}")
    if washout is not None and method != "exact":
        raise RequestError("washout", "applies to the exact method only")
    provenance = target_provenance(target_path)
    monitor = DriveMonitor(model, getattr(target, "frequencies", None))
    coil_peaks = {}
    if zoh and drive_path is None:
        from ..machine.drive_path import DrivePath
        drive_path = DrivePath("zoh")
    compensated = drive_path is not None and (drive_path.hold != "none" or drive_path.delay != 0.0)
    if method == "exact" and not compensated and model.actuators is None:
        stream = ExactPlanStream(model, target, sample_rate=sample_rate, duration=duration, ramp=ramp,
                                 washout=washout, progress=progress)
        write_drive_stream(path, stream, monitor)
        samples, diagnostics, planned_duration = stream.n, stream.diagnostics.as_dict(), stream.duration
    else:                                # planned whole: other methods, --zoh, or amplifier commands
        extra = {"washout": washout} if method == "exact" else {}
        result = PLANNERS[method](model, target, sample_rate=sample_rate, duration=duration, ramp=ramp,
                                  progress=progress, **extra)
        if model.actuators is not None:  # the commands that give the planned forces (force rate from its spline)
            monitor.update(result.trajectory)
            commands, currents, voltages = commands_for_plan(model, result.trajectory)
            if compensated:              # the path acts on the commands: compensated on them, limits on them
                commands = drive_path.compensate(commands, sample_rate)
                check_drive_limits(model, result.time, commands)
            write_columns(path, COMMAND_COLUMNS, result.time, commands)
            coil_peaks = {"peak_command_v": np.max(np.abs(commands), axis=0), "peak_current_a":
                          np.max(np.abs(currents), axis=0), "peak_voltage_v": np.max(np.abs(voltages), axis=0)}
        else:
            forces = drive_path.compensate(result.leg_forces, sample_rate) if compensated else result.leg_forces
            monitor.update(dataclasses.replace(result.trajectory, leg_forces=forces))   # what the legs give
            write_columns(path, LEG_COLUMNS, result.time, force_commands(model, forces))
        samples, diagnostics, planned_duration = result.time.size, result.diagnostics, result.duration
    meta = {
        "kind": "microvib drive", "model": loaded.source, "model_sha256": loaded.sha256, **provenance,
        "method": method, "sample_rate_hz": sample_rate, "duration_s": planned_duration, "ramp_s": ramp,
        "washout_s": washout, "samples": samples, "columns": ["time"] + list(drive_columns(model)),
        "zero_order_hold_compensated": bool(compensated and drive_path.hold == "zoh"),
        "drive_path": None if drive_path is None else {"hold": drive_path.hold, "delay_s": drive_path.delay,
                                                       "compensated": compensated},
        "reconstruction": ("quintic interpolating spline between samples"
                           if drive_path is None or drive_path.hold == "none" else "zero-order hold"),
        "legs": [leg | {k: float(v[i]) for k, v in coil_peaks.items()} for i, leg in enumerate(monitor.summary())],
        "drive_kind": "amplifier commands [V]" if model.actuators is not None else "leg forces [N]",
        "diagnostics": diagnostics, **(notes or {}),
    }
    try:
        write_json(sidecar(path), meta)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(path)             # a drive without its provenance is not a result
        raise
    return meta
