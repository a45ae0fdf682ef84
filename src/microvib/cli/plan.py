"""``plan``, ``simulate``, ``verify`` and ``compare``: the drive for a target, its wrench in our simulation and in the engine, and the comparison with the target."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer

from ..errors import MicrovibError
from .app import (ConfigOption, TargetOption, _check_outputs, _drive_inputs, _load_target, _progress_bar,
                  _stage_bar, _write_sidecar, app, user_errors)


@app.command(short_help="Plan the drive whose base wrench is the target.")
@user_errors
def plan(out: Path = typer.Option(..., "--out", dir_okay=False,
                                  help="Drive file to write: CSV (time,f1..f6) [s, N], or .npy (n, 7) for long runs."),
         target: Optional[Path] = TargetOption,
         config: Optional[Path] = ConfigOption,
         sample_rate: float = typer.Option(20_000.0, "--sample-rate", help="Drive sample rate [Hz]."),
         duration: float = typer.Option(1.0, "--duration", help="Drive length, ramps included [s]."),
         ramp: float = typer.Option(0.1, "--ramp", help="Raised-cosine ramp in and out [s]."),
         method: str = typer.Option("exact", "--method", metavar="[exact|paper|frf]",
                                    help="exact (full nonlinear, default), paper (eqs. 61-72) or frf (linear)."),
         zoh: bool = typer.Option(False, "--zoh", help="Pre-compensate a zero-order-hold DAC (for hardware; "
                                                       "holds the whole drive in memory). A model file whose "
                                                       "[drive] declares hold and delay has them compensated "
                                                       "without it."),
         washout: Optional[float] = typer.Option(None, "--washout", help="Time scale of the rest-to-rest "
                                                 "correction [s] (exact method): keeps long runs from drifting; "
                                                 "changes the wrench below about 1/washout Hz. Default: the whole "
                                                 "run."),
         through_chain: bool = typer.Option(False, "--through-chain",
                                            help="Plan for the wrench that the model file's [measurement] chain "
                                                 "shows as the target (its response inverted tone by tone, or "
                                                 "line by line for a series), as campaign does: for a "
                                                 "calibrated model file.")):
    """Plan six leg-force signals (or amplifier commands) whose base wrench is the target.

    Writes DRIVE.csv (or DRIVE.npy) and, beside it, DRIVE.json with the
    model hash, target (path and hash), method, sample rate and per-leg peak
    force, stroke and velocity. The exact method streams: it plans and
    writes in chunks, so memory does not grow with --duration. The limits
    max_force and max_stroke are checked on exactly the signal written.

    Example:

    \b
      microvib plan --target src/microvib/data/example_tones.csv --duration 2 --out drive.csv
    """
    from ..files.model_file import load_model
    from ..files import write_planned_drive

    _check_outputs({"--config": config, "--target": target}, out)
    from ..planning import PlanRequest as _Request
    _Request(sample_rate, duration, ramp)       # the grid's options refused before anything is said
    loaded = load_model(config)
    tgt = _load_target(target, loaded.simulator)
    if through_chain:
        from ..files.measurement_table import rig_from_table
        from ..loop.iteration import through_inverse
        from ..planning import PlanRequest
        table = loaded.values.get("measurement")
        if not table:
            raise MicrovibError(f"--through-chain: {loaded.source} declares no [measurement] chain")
        chain = rig_from_table(loaded.simulator, table)
        time = PlanRequest(sample_rate, duration, ramp).time_grid()
        tgt = through_inverse(tgt, time, lambda f: chain.measuring_response(f, sample_rate))
    elif loaded.values.get("measurement"):
        typer.echo(f"note: {loaded.source} declares a [measurement] chain; --through-chain plans for the wrench "
                   "that it shows as the target", err=True)
    from ..files.model_file import declared_path
    path = declared_path(loaded)
    if path is not None:
        if zoh:
            raise MicrovibError(f"--zoh: {loaded.source} declares its drive path ([drive] hold = {path.hold!r}, "
                                f"delay = {path.delay:g} s), which the plan compensates; leave --zoh out")
        typer.echo(f"note: compensating the drive path that {loaded.source} declares: {path.describe()}", err=True)
    typer.echo(f"planning ({method}) {duration:g} s at {sample_rate:g} Hz ...", err=True)
    with _stage_bar() as progress:
        meta = write_planned_drive(out, loaded, tgt, target_path=target, method=method, sample_rate=sample_rate,
                                   duration=duration, ramp=ramp, zoh=zoh, drive_path=path, washout=washout,
                                   progress=progress, notes={"through_chain": through_chain})
    from ..files import sidecar
    peak = max(leg["peak_force_n"] for leg in meta["legs"])
    typer.echo(f"wrote {out} and {sidecar(out)}: {meta['samples']} samples, peak leg force {peak:.4g} N")


@app.command(short_help="The wrench of a drive in microvib's own nonlinear simulation.")
@user_errors
def simulate(drive: Path = typer.Option(..., "--drive", dir_okay=False, help="Drive file: CSV (time,f1..f6) or .npy."),
             out: Path = typer.Option(..., "--out", dir_okay=False,
                                      help="Wrench file to write: CSV (time,Fx..Mz) or .npy."),
             config: Optional[Path] = ConfigOption,
             integrator: str = typer.Option("fixed", "--integrator", metavar="[fixed|reference]",
                                            help="fixed (compiled RK4 on the samples, default) or reference "
                                                 "(adaptive DOP853, rtol 1e-12, about 50 times slower).")):
    """Full nonlinear forward dynamics from rest under a drive; writes the wrench on the mount.

    The drive is read between samples by a quintic interpolating spline. It
    is read, simulated and written in blocks, so memory does not grow with
    the drive's length. The default integrator is compiled fixed-step RK4
    (within 2e-8 of the reference's wrench peak on Table 4 at 20 kHz);
    --integrator reference is the adaptive DOP853 it is checked against.

    Example:

    \b
      microvib simulate --drive drive.csv --out wrench.csv
    """
    from ..files.model_file import load_model
    from ..files import SeriesReader, SeriesWriter, drive_columns, wrench_provenance
    from ..mechanics.simulation import simulate_blocks
    from ..disturbance.targets import CHANNELS

    _check_outputs(_drive_inputs(drive, config), out)
    loaded = load_model(config)
    reader = SeriesReader(drive, drive_columns(loaded.simulator))
    meta = {**wrench_provenance(drive, loaded, "microvib"), "integrator": integrator,
            "columns": ["time"] + list(CHANNELS)}
    with _progress_bar(reader.end_time - reader.start_time, "simulate") as bar, \
            SeriesWriter(out, CHANNELS, rows=reader.rows) as writer:
        def progress(t, _last=[reader.start_time]):
            bar.update(t - _last[0])
            _last[0] = t
        for piece in simulate_blocks(loaded.simulator, reader.blocks(), integrator=integrator, progress=progress):
            writer.write(piece.time, piece.wrench)
    _write_sidecar(out, meta)
    typer.echo(f"wrote {out}: {reader.rows} samples")


@app.command(short_help="The wrench of a drive in the MuJoCo engine.")
@user_errors
def verify(drive: Path = typer.Option(..., "--drive", dir_okay=False, help="Drive file: CSV (time,f1..f6) or .npy."),
           out: Path = typer.Option(..., "--out", dir_okay=False,
                                    help="Wrench file to write: CSV (time,Fx..Mz) or .npy."),
           config: Optional[Path] = ConfigOption,
           samples_per_step: int = typer.Option(2, "--samples-per-step", min=1, max=64,
                                                help="Drive samples per engine step (RK4 stages on the samples).")):
    """Run the drive in the MuJoCo engine and write the wrench its own sensors measure on the mount.

    Reads, runs and writes in blocks, so memory does not grow with the
    drive's length. Fails, writing nothing, when the engine warns, turns
    unstable or its joints open by more than 1 micrometre. Needs the optional
    extra: pip install 'microvib[verify]'.

    Example:

    \b
      microvib verify --drive drive.csv --out wrench_mujoco.csv
    """
    import numpy as np

    from ..files.model_file import load_model
    from ..machine.engine import run_drive_blocks
    from ..files import SeriesReader, SeriesWriter, drive_columns, wrench_provenance
    from ..disturbance.targets import CHANNELS

    _check_outputs(_drive_inputs(drive, config), out)
    loaded = load_model(config)
    reader = SeriesReader(drive, drive_columns(loaded.simulator))
    coils = loaded.simulator.actuators
    if coils is not None and coils.amplifier == "current" and coils.current_bandwidth is not None:
        tau = 1 / (2 * np.pi * coils.current_bandwidth)
        if reader.sample_interval * samples_per_step > tau:
            typer.echo(f"note: the engine step {reader.sample_interval * samples_per_step:.3g} s is longer than the "
                       f"current loop's time constant {tau:.3g} s; --samples-per-step 1 integrates it better",
                       err=True)
    meta = {**wrench_provenance(drive, loaded, "mujoco"), "columns": ["time"] + list(CHANNELS)}
    wall, gap, timestep, rows = 0.0, 0.0, None, (reader.rows - 1) // samples_per_step + 1
    with _progress_bar(reader.rows, "engine", unit="samples") as bar, \
            SeriesWriter(out, CHANNELS, rows=rows) as writer:
        def progress(k):
            bar.update(k - bar.n)
        for piece in run_drive_blocks(loaded.simulator, reader.blocks(), samples_per_step=samples_per_step,
                                      progress=progress):
            writer.write(piece.time, piece.wrench)
            wall, gap, timestep = wall + piece.wall_s, max(gap, piece.max_constraint_violation), piece.timestep
            last_time = piece.time[-1]
    simulated = last_time - reader.start_time
    meta.update(engine_timestep_s=timestep, realtime_factor=simulated / wall, max_constraint_violation_m=gap)
    _write_sidecar(out, meta)
    typer.echo(f"wrote {out}: {rows} samples; engine step {timestep:g} s, real-time factor "
               f"{simulated / wall:.3g} ({simulated:.3g} s simulated in {wall:.3g} s), "
               f"largest spherical-joint gap {gap:.2g} m")


@app.command(short_help="A wrench against its target: tones, series, orders.")
@user_errors
def compare(wrench: Path = typer.Option(..., "--wrench", dir_okay=False,
                                        help="Wrench file: CSV (time,Fx..Mz) or .npy."),
            target: Optional[Path] = typer.Option(None, "--target", dir_okay=False,
                                                  help="Tone table CSV, time series CSV or wheel TOML (constant "
                                                       "speed or run-up); when omitted, the target recorded in "
                                                       "WRENCH.json or its drive's sidecar (the paper's Table 4 "
                                                       "if none is recorded)."),
            config: Optional[Path] = ConfigOption,
            ramp: Optional[float] = typer.Option(None, "--ramp", help="Ramp to exclude at each end [s]; read from "
                                                                      "the provenance when omitted."),
            band: Optional[tuple[float, float]] = typer.Option(
                None, "--band", metavar="LO HI", help="Time series: the band LO HI [Hz] compared; when omitted, the band that holds "
                                     "all but 1e-8 of the target's energy."),
            speed_step: float = typer.Option(50.0, "--speed-step", help="Wheel run-ups: the speed step [rpm] of "
                                                                        "the order tracking's blocks."),
            plot: Optional[Path] = typer.Option(None, "--plot", dir_okay=False,
                                                help="Time series: write a PNG of the error spectrum (and, for a "
                                                     "run-up, of each harmonic's amplitude error against speed)."),
            as_json: bool = typer.Option(False, "--json", help="Print a JSON object instead of a table.")):
    """Target against achieved: tone by tone, or channel by channel for time series and wheel run-ups.

    Tones (tone tables, constant-speed wheels): amplitude, difference %,
    phase error and cross-axis leakage (against the largest target of the
    same kind), as the paper's Table 5. Time series and wheel run-ups: each
    channel's RMS error and TRAC in the band, over the steady part, and the
    error spectrum |target - measured|; for a run-up also order tracking:
    each harmonic's amplitude and phase error against wheel speed, block by
    block of --speed-step.

    Without --target the target is the one the wrench was planned for, from
    its provenance (WRENCH.json, else the drive's sidecar); a --target that
    differs from it is refused.

    Example:

    \b
      microvib compare --wrench wrench.csv --json
    """
    import math

    from ..files.model_file import load_model
    from ..files import check_outputs, compared_target, read_wrench, wrench_provenance_chain, write_bytes
    from ..disturbance.order_tracking import compare_run_up
    from ..planning.request import ramped_over
    from ..disturbance.spectrum import compare_series, compare_tones, content_band
    from ..disturbance.targets import CHANNELS, ToneTable
    from ..disturbance.wheel import RPM, WheelModel, wheel_tone_table

    check_outputs({"--wrench": wrench, "--target": target, "--config": config}, {"--plot": plot})
    model = load_model(config).simulator
    meta = wrench_provenance_chain(wrench)
    target = compared_target(wrench, target, meta)
    tgt = _load_target(target, model)
    if isinstance(tgt, WheelModel) and not tgt.is_run_up:
        try:
            tgt = wheel_tone_table(tgt)
        except ValueError as exc:
            raise MicrovibError(f"{target}: {exc}") from None
    time, values = read_wrench(wrench)
    if ramp is None:
        ramp = meta.get("ramp_s")
        if ramp is None:
            raise MicrovibError(f"no ramp known for {wrench}: give --ramp")
    if not (isinstance(ramp, (int, float)) and math.isfinite(ramp) and ramp >= 0):
        raise MicrovibError(f"the ramp must be a number of seconds >= 0, got {ramp!r}")
    if time[-1] - time[0] <= 2 * ramp:
        raise MicrovibError(f"{wrench}: {time[-1] - time[0]:g} s is not longer than the two ramps of {ramp:g} s")
    nyquist = 0.5 / (time[1] - time[0])
    if isinstance(tgt, ToneTable):
        if plot is not None:
            raise MicrovibError("--plot draws time-series comparisons; a tone target has its table")
        if tgt.max_frequency >= nyquist:
            raise MicrovibError(f"{wrench}: the target's tone at {tgt.max_frequency:g} Hz is at or above the "
                                f"wrench's Nyquist frequency {nyquist:g} Hz")
        try:
            result = compare_tones(tgt, time, values, ramp=ramp)
        except ValueError as exc:
            raise MicrovibError(f"{wrench}: {exc}") from None
        typer.echo(json.dumps(result.summary(), indent=2) if as_json else result.table())
        return
    # a time series or a wheel run-up: the target as planned, under the drive's ramps
    reference = ramped_over(tgt, time, ramp)
    fs = 2 * nyquist
    try:
        lo, hi = band if band is not None else content_band(reference, fs)
    except ValueError as exc:
        raise MicrovibError(f"{target}: {exc}") from None
    if not (0 <= lo < hi <= nyquist):
        raise MicrovibError(f"--band must be 0 <= LO < HI <= the wrench's Nyquist frequency {nyquist:g} Hz, "
                            f"got {lo:g} {hi:g}")
    series = compare_series(time, reference, values, band=(lo, hi), ramp=ramp)
    orders = None
    if isinstance(tgt, WheelModel):
        if not (math.isfinite(speed_step) and speed_step > 0):
            raise MicrovibError(f"--speed-step must be a speed step in rpm > 0, got {speed_step!r}")
        try:
            orders = compare_run_up(tgt, time, reference, values, ramp=ramp, speed_step=speed_step * RPM)
        except ValueError as exc:
            raise MicrovibError(f"{target}: {exc}") from None
    if plot is not None:
        from ..report.plots import order_tracking_figure, png_bytes, series_error_figure
        write_bytes(plot, png_bytes(series_error_figure(series)))
        if orders is not None:
            orders_plot = plot.with_name(plot.stem + "_orders" + plot.suffix)
            write_bytes(orders_plot, png_bytes(order_tracking_figure(orders)))
    if as_json:
        summary = series.summary()
        if orders is not None:
            summary["order_tracking"] = orders.summary(CHANNELS)
        typer.echo(json.dumps(summary, indent=2))
    else:
        typer.echo(series.table())
        if orders is not None:
            typer.echo(orders.table(CHANNELS))
    if plot is not None:
        typer.echo(f"wrote {plot}" + (f" and {orders_plot}" if orders is not None else ""), err=True)
