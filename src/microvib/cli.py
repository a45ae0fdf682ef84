"""Command line: a thin layer over the library (``microvib --help``).

Every user error (:class:`~microvib.errors.MicrovibError`) is printed as one
line ``error: ...`` with exit status 2, never as a traceback.
"""

from __future__ import annotations

import functools
import json
import signal
from pathlib import Path
from typing import Optional

import typer

from .errors import MicrovibError, RequestError

# rich_markup_mode=None: help text is plain, so units such as [s] and [N m] are printed, not taken as markup.
app = typer.Typer(add_completion=False, no_args_is_help=True, rich_markup_mode=None,
                  help="Model and plan the drive of a Gough-Stewart micro-vibration simulator.")


def _version(value: bool):
    if value:
        from importlib.metadata import version
        typer.echo(f"microvib {version('microvib')}")
        raise typer.Exit()


@app.callback()
def _main_options(show_version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                                    help="Print the version and exit.")):
    """Model and plan the drive of a Gough-Stewart micro-vibration simulator."""
config_app = typer.Typer(no_args_is_help=True, rich_markup_mode=None, help="Inspect model files.")
app.add_typer(config_app, name="config")
rig_app = typer.Typer(no_args_is_help=True, rich_markup_mode=None, help="The virtual test rig: play drives on a "
                                                                         "machine as built, measured like hardware.")
app.add_typer(rig_app, name="rig")


class Interrupted(BaseException):
    """SIGINT or SIGTERM arrived: unwinds like KeyboardInterrupt, so every partial output is removed."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


def _interrupt(signum, _frame):
    raise Interrupted(signum)



ConfigOption = typer.Option(None, "--config", help="Model file (TOML); the paper's simulator when omitted.",
                            dir_okay=False)


def user_errors(func):
    """Turn :class:`MicrovibError` into a one-line message and exit status 2; an interrupt into 128 + signal.

    Outputs are written atomically, so unwinding from either leaves no
    partial file behind.
    """
    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        try:
            return func(*args, **kwargs)
        except RequestError as exc:          # the library names the parameter; the user typed the option
            typer.echo(f"error: --{exc.parameter.replace('_', '-')}: {exc.message}", err=True)
            raise typer.Exit(2) from None
        except MicrovibError as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(2) from None
        except Interrupted as exc:
            typer.echo(f"interrupted ({signal.Signals(exc.signum).name}); no output written", err=True)
            raise typer.Exit(128 + exc.signum) from None
    return wrapper


@config_app.command("show")
@user_errors
def config_show(config: Optional[Path] = ConfigOption):
    """Print the effective model with units."""
    from .config import describe, load_model
    typer.echo(describe(load_model(config)))


def _modes_table(freqs, names, reference_rows, label="microvib") -> str:
    head = "mode        " + "".join(f"{f'f{i + 1}':>9}" for i in range(6))
    lines = [head, "name        " + "".join(f"{n:>9}" for n in names)]
    lines.append(f"{label:<12}" + "".join(f"{f:9.3f}" for f in freqs))
    for label, ref in reference_rows:
        lines.append(f"{label:<12}" + "".join(f"{f:9.2f}" for f in ref))
        lines.append(f"{'  diff %':<12}" + "".join(f"{100 * (a - b) / b:9.2f}" for a, b in zip(freqs, ref)))
    return "\n".join(lines)


@app.command()
@user_errors
def modes(config: Optional[Path] = ConfigOption,
          engine: str = typer.Option("microvib", "--engine", help="'microvib' (our model) or 'mujoco'."),
          as_json: bool = typer.Option(False, "--json", help="Print a JSON object instead of a table.")):
    """Natural frequencies and mode shapes (paper Table 3, eq. 74)."""
    import numpy as np

    from .config import load_model
    from .modes import PAPER_NASTRAN_HZ, PAPER_THEORETICAL_HZ, normal_modes

    loaded = load_model(config)
    if engine == "microvib":
        result = normal_modes(loaded.simulator)
    elif engine == "mujoco":
        from .engine import engine_modes
        result = engine_modes(loaded.simulator)
    else:
        raise MicrovibError(f"--engine must be 'microvib' or 'mujoco', got {engine!r}")
    if as_json:
        out = result.as_dict()
        out.update(engine=engine, model=loaded.source, model_sha256=loaded.sha256)
        if config is None:
            out["paper_theoretical_hz"] = list(PAPER_THEORETICAL_HZ)
            out["paper_nastran_hz"] = list(PAPER_NASTRAN_HZ)
        typer.echo(json.dumps(out, indent=2))
        return
    typer.echo(f"Normal modes ({engine}) of {loaded.source}")
    refs = [("paper theory", PAPER_THEORETICAL_HZ), ("paper NASTRAN", PAPER_NASTRAN_HZ)] if config is None else []
    typer.echo(_modes_table(result.frequencies_hz, result.mode_names, refs, label=engine))
    if result.damping_ratios is not None and np.any(result.damping_ratios > 0):
        typer.echo("damping ratio" + "".join(f"{z:9.4f}" for z in result.damping_ratios)[1:]
                   + "   (legs' dampers and back-EMF)")
    typer.echo("\nMode shapes (columns; rows x [m], y [m], z [m], gamma, beta, alpha [rad]; largest entry 1):")
    with np.printoptions(precision=3, suppress=True, floatmode="fixed"):
        typer.echo(str(result.mode_shapes))


# --- planning, simulation, comparison -----------------------------------------

TargetOption = typer.Option(None, "--target", dir_okay=False,
                            help="Target: tone table CSV (frequency_hz,Fx..Mz[,phase_Fx..phase_Mz]), time series "
                                 "CSV (time,Fx..Mz) or wheel TOML; the paper's Table 4 when omitted.")


def _load_target(path, model):
    from .files import read_target
    return read_target(path, model.mount_point)


def _check_outputs(inputs: dict, out: Path) -> None:
    """Refuse ``--out`` (or its sidecar) when it is an input, an input's sidecar, or each other."""
    from .files import check_outputs, sidecar
    check_outputs(inputs, {"--out": out, "the sidecar of --out": sidecar(out)})


class _stage_bar:
    """A progress bar for ``progress(stage, done, total)`` callbacks: one bar per stage."""

    def __enter__(self):
        self.bar, self.stage = None, None
        return self

    def __call__(self, stage, done=None, total=None):
        if done is None:             # a plain message (the paper and frf planners)
            return
        if stage != self.stage:
            self.close()
            self.bar, self.stage = _progress_bar(total, stage, unit="samples"), stage
        self.bar.update(done - self.bar.n)

    def close(self):
        if self.bar is not None:
            self.bar.close()

    def __exit__(self, *exc):
        self.close()


def _progress_bar(total, desc, unit="s"):
    """A tqdm bar on stderr, shown only on a terminal: simulated seconds, or samples (counted as 1.2M)."""
    from tqdm import tqdm
    counts = "{n_fmt}/{total_fmt}" if unit == "samples" else "{n:.3g}/{total:.3g}"
    return tqdm(total=total, desc=desc, unit=unit, unit_scale=unit == "samples", leave=False, disable=None,
                bar_format="{l_bar}{bar}| " + counts + " {unit} [{elapsed}<{remaining}]")


@app.command()
@user_errors
def plan(out: Path = typer.Option(..., "--out", dir_okay=False,
                                  help="Drive file to write: CSV (time,f1..f6) [s, N], or .npy (n, 7) for long runs."),
         target: Optional[Path] = TargetOption,
         config: Optional[Path] = ConfigOption,
         sample_rate: float = typer.Option(20_000.0, "--sample-rate", help="Drive sample rate [Hz]."),
         duration: float = typer.Option(1.0, "--duration", help="Drive length, ramps included [s]."),
         ramp: float = typer.Option(0.1, "--ramp", help="Raised-cosine ramp in and out [s]."),
         method: str = typer.Option("exact", "--method",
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
    """
    from .config import load_model
    from .files import write_planned_drive

    _check_outputs({"--config": config, "--target": target}, out)
    loaded = load_model(config)
    tgt = _load_target(target, loaded.simulator)
    if through_chain:
        from .config import rig_from_table
        from .iteration import through_inverse
        from .planning import PlanRequest
        table = loaded.values.get("measurement")
        if not table:
            raise MicrovibError(f"--through-chain: {loaded.source} declares no [measurement] chain")
        chain = rig_from_table(loaded.simulator, table)
        time = PlanRequest(sample_rate, duration, ramp).time_grid()
        tgt = through_inverse(tgt, time, lambda f: chain.measuring_response(f, sample_rate))
    elif loaded.values.get("measurement"):
        typer.echo(f"note: {loaded.source} declares a [measurement] chain; --through-chain plans for the wrench "
                   "that it shows as the target", err=True)
    from .config import declared_path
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
    from .files import sidecar
    peak = max(leg["peak_force_n"] for leg in meta["legs"])
    typer.echo(f"wrote {out} and {sidecar(out)}: {meta['samples']} samples, peak leg force {peak:.4g} N")


def _drive_inputs(drive: Path, config) -> dict:
    from .files import sidecar
    return {"--drive": drive, "the sidecar of --drive": sidecar(drive), "--config": config}


@app.command()
@user_errors
def simulate(drive: Path = typer.Option(..., "--drive", dir_okay=False, help="Drive file: CSV (time,f1..f6) or .npy."),
             out: Path = typer.Option(..., "--out", dir_okay=False,
                                      help="Wrench file to write: CSV (time,Fx..Mz) or .npy."),
             config: Optional[Path] = ConfigOption,
             integrator: str = typer.Option("fixed", "--integrator",
                                            help="fixed (compiled RK4 on the samples, default) or reference "
                                                 "(adaptive DOP853, rtol 1e-12, about 50 times slower).")):
    """Full nonlinear forward dynamics from rest under a drive; writes the wrench on the mount.

    The drive is read between samples by a quintic interpolating spline. It
    is read, simulated and written in blocks, so memory does not grow with
    the drive's length. The default integrator is compiled fixed-step RK4
    (within 2e-8 of the reference's wrench peak on Table 4 at 20 kHz);
    --integrator reference is the adaptive DOP853 it is checked against.
    """
    from .config import load_model
    from .files import SeriesReader, SeriesWriter, drive_columns, wrench_provenance
    from .simulation import simulate_blocks
    from .targets import CHANNELS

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


def _write_sidecar(out: Path, meta: dict) -> None:
    """Write ``out``'s sidecar; if that fails, remove ``out`` too (a result without provenance is none)."""
    import contextlib
    import os

    from .files import sidecar, write_json
    try:
        write_json(sidecar(out), meta)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(out)
        raise


@app.command()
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
    """
    import numpy as np

    from .config import load_model
    from .engine import run_drive_blocks
    from .files import SeriesReader, SeriesWriter, drive_columns, wrench_provenance
    from .targets import CHANNELS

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


@app.command()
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
                None, "--band", help="Time series: the band LO HI [Hz] compared; when omitted, the band that holds "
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
    """
    import math

    from .config import load_model
    from .files import check_outputs, compared_target, read_wrench, wrench_provenance_chain, write_bytes
    from .order_tracking import compare_run_up
    from .planning.request import ramped_over
    from .spectrum import compare_series, compare_tones, content_band
    from .targets import CHANNELS, ToneTable
    from .wheel import RPM, WheelModel, wheel_tone_table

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
        from .plots import order_tracking_figure, png_bytes, series_error_figure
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


@app.command()
@user_errors
def plate(plate_file: Path = typer.Option(..., "--plate", dir_okay=False,
                                          help="Plate file (TOML with a [plate] table): sensor offsets, depth, "
                                               "where the mount point sits."),
          channels: Path = typer.Option(..., "--channels", dir_okay=False,
                                        help="The plate's eight channels: CSV (time,fx12,fx34,fy14,fy23,fz1..fz4) "
                                             "[s, N] or .npy."),
          out: Path = typer.Option(..., "--out", dir_okay=False,
                                   help="Wrench file to write: CSV (time,Fx..Mz) or .npy.")):
    """Eight measured force-plate channels to the wrench on the mount about O, in microvib's convention.

    Applies the plate makers' formulae (sums of the sensor channels and their
    moments about the sensor-plane centre), moves the moment to the mount
    point O on the top surface and turns the plate frame (z down) into the
    simulator's base frame (z up). Streams block by block.
    """
    import hashlib

    from .config import load_plate
    from .files import SeriesReader, SeriesWriter, check_outputs, sidecar
    from .plate import PLATE_CHANNELS
    from .targets import CHANNELS

    check_outputs({"--plate": plate_file, "--channels": channels, "the sidecar of --channels": sidecar(channels)},
                  {"--out": out, "the sidecar of --out": sidecar(out)})
    force_plate = load_plate(plate_file)
    reader = SeriesReader(channels, PLATE_CHANNELS)
    with SeriesWriter(out, CHANNELS, rows=reader.rows) as writer:
        for time, values in reader.blocks():
            writer.write(time, force_plate.wrench_from_channels(values))
    meta = {"kind": "microvib wrench", "engine": "force plate", "channels": str(channels.resolve()),
            "plate": str(plate_file.resolve()),
            "plate_sha256": hashlib.sha256(plate_file.read_bytes()).hexdigest(),
            "target": None, "target_sha256": None, "ramp_s": None, "columns": ["time"] + list(CHANNELS)}
    _write_sidecar(out, meta)
    typer.echo(f"wrote {out}: {reader.rows} samples")


@rig_app.command("run")
@user_errors
def rig_run(rig_file: Path = typer.Option(..., "--rig", dir_okay=False,
                                          help="Rig file: a model file (the machine as built) with an optional "
                                               "[measurement] table."),
            drive: Path = typer.Option(..., "--drive", dir_okay=False, help="Drive file: CSV (time,f1..f6) or .npy."),
            out: Path = typer.Option(..., "--out", dir_okay=False,
                                     help="Measured wrench to write: CSV (time,Fx..Mz) or .npy."),
            raw: Optional[Path] = typer.Option(None, "--raw", dir_okay=False,
                                               help="Also write the plate's eight measured channels (plate rigs).")):
    """Play a drive on the virtual rig: held by the DAC, saturated at max_force, measured with noise and delay.

    Writes the measured wrench on the mount about O (for a plate rig, the
    measured channels converted by the makers' formulae) and a sidecar with
    the rig's and the drive's SHA-256, the seed, the samples clipped at
    max_force and the latency applied. The noise of a play is drawn from the
    rig's seed and the drive's hash: same rig and drive, same bytes; another
    drive, other noise, as on hardware.
    """
    import contextlib
    import dataclasses
    import hashlib

    from .config import load_rig
    from .files import SeriesReader, SeriesWriter, check_outputs, drive_columns, sidecar
    from .plate import PLATE_CHANNELS
    from .targets import CHANNELS

    outputs = {"--out": out, "the sidecar of --out": sidecar(out), "--raw": raw}
    check_outputs(_drive_inputs(drive, None) | {"--rig": rig_file}, outputs)
    loaded = load_rig(rig_file)
    drive_sha = hashlib.sha256(drive.read_bytes()).hexdigest()
    # hardware's noise differs from play to play: the noise is drawn from the rig's seed and the drive's hash,
    # so the same drive on the same rig gives the same bytes and another drive other noise
    rig = dataclasses.replace(loaded.rig, seed=int(hashlib.sha256(f"{loaded.rig.seed}:{drive_sha}".encode())
                                                   .hexdigest()[:15], 16))
    if raw is not None and rig.plate is None:
        raise RequestError("raw", "this rig measures the wrench itself (no [measurement.plate]): no raw channels")
    reader = SeriesReader(drive, drive_columns(rig.machine))
    saturated, latency = 0, 0
    with _progress_bar(reader.rows, "rig", unit="samples") as bar, \
            SeriesWriter(out, CHANNELS, rows=reader.rows) as writer, contextlib.ExitStack() as stack:
        raw_writer = stack.enter_context(SeriesWriter(raw, PLATE_CHANNELS, rows=reader.rows)) if raw else None
        for piece in rig.run_blocks(reader.blocks()):
            writer.write(piece.time, piece.measured)
            if raw_writer is not None:
                raw_writer.write(piece.time, piece.raw)
            saturated, latency = saturated + piece.saturated_samples, piece.latency_samples
            bar.update(piece.time.size)
    from .files import read_sidecar
    drive_meta = read_sidecar(drive)
    meta = {"kind": "microvib wrench", "engine": "virtual rig", "rig": str(rig_file.resolve()),
            "rig_sha256": loaded.model.sha256, "seed": loaded.rig.seed, "noise_seed": rig.seed,
            "drive": str(drive.resolve()), "drive_sha256": drive_sha,
            "target": drive_meta.get("target"), "target_sha256": drive_meta.get("target_sha256"),
            "ramp_s": drive_meta.get("ramp_s"), "saturated_samples": saturated, "latency_samples": latency,
            "oversampling": rig.oversampling, "columns": ["time"] + list(CHANNELS)}
    _write_sidecar(out, meta)
    note = f"; {saturated} drive samples clipped at max_force" if saturated else ""
    typer.echo(f"wrote {out}: {reader.rows} samples{note}")


@rig_app.command("draw")
@user_errors
def rig_draw(tolerances: Path = typer.Option(..., "--tolerances", dir_okay=False,
                                             help="Tolerance file: [tolerances] (joint offsets [m], relative mass, "
                                                  "inertia, stiffness, force-gain and sensitivity spreads, damping "
                                                  "[N s/m]) and an optional [measurement] to copy."),
             seed: int = typer.Option(..., "--seed", help="Seed of the draw: the same seed, the same machine."),
             out: Path = typer.Option(..., "--out", dir_okay=False, help="Rig file to write (TOML)."),
             config: Optional[Path] = ConfigOption):
    """Draw a machine as built at random from a design model and tolerances; write it as a rig file."""
    from .config import draw_rig_text, load_model, load_rig
    from .files import check_outputs, write_text

    if seed < 0:
        raise MicrovibError(f"--seed must be a whole number >= 0, got {seed}")
    check_outputs({"--config": config, "--tolerances": tolerances}, {"--out": out})
    text = draw_rig_text(load_model(config), tolerances, seed)
    write_text(out, text)
    try:
        load_rig(out)
    except MicrovibError:
        out.unlink()
        raise
    typer.echo(f"wrote {out}: a machine drawn with seed {seed}")


@app.command()
@user_errors
def excite(out: Path = typer.Option(..., "--out", dir_okay=False,
                                    help="Excitation drive to write: CSV or .npy, in the model's drive units."),
           config: Optional[Path] = ConfigOption,
           sample_rate: float = typer.Option(20_000.0, "--sample-rate", help="Drive sample rate [Hz]."),
           duration: float = typer.Option(10.0, "--duration", help="Length, ramps included [s]."),
           band: tuple[float, float] = typer.Option((5.0, 500.0), "--band", help="Excited band LO HI [Hz]."),
           level: float = typer.Option(0.05, "--level", help="RMS per leg [N, or V with [actuators]]."),
           ramp: float = typer.Option(0.5, "--ramp", help="Raised-cosine ramp in and out [s]."),
           seed: int = typer.Option(0, "--seed", help="Seed of the random signals.")):
    """An identification drive: six uncorrelated band-limited random signals, ramped, within the limits.

    In the model's drive units (leg forces, or amplifier commands with
    [actuators]); max_force is checked on a force drive, max_voltage and
    max_current (through the amplifier gain) on commands. Writes a sidecar.
    """
    import numpy as np

    from .config import load_model
    from .files import check_outputs, drive_columns, sidecar, write_columns
    from .identification import random_excitation
    from .planning.limits import check_drive_limits

    check_outputs({"--config": config}, {"--out": out, "the sidecar of --out": sidecar(out)})
    loaded = load_model(config)
    model = loaded.simulator
    time, drive = random_excitation(sample_rate=sample_rate, duration=duration, band=band, level=level, ramp=ramp,
                                    seed=seed)
    check_drive_limits(model, time, drive)
    write_columns(out, drive_columns(model), time, drive)
    meta = {"kind": "microvib drive", "method": "random excitation", "model": loaded.source,
            "model_sha256": loaded.sha256, "sample_rate_hz": sample_rate, "duration_s": float(time[-1]),
            "ramp_s": ramp, "band_hz": list(band), "level_rms": level, "seed": seed, "target": None,
            "target_sha256": None, "columns": ["time"] + list(drive_columns(model)),
            "peak": np.max(np.abs(drive), axis=0).tolist()}
    _write_sidecar(out, meta)
    typer.echo(f"wrote {out}: {time.size} samples, band {band[0]:g}-{band[1]:g} Hz, {level:g} rms per leg")


def _identified(drive: Path, measured: Path, model, resolution: float):
    """``(time, FrequencyResponse)``: H1 of a played drive and its measurement, the sidecar's ramps left out."""
    from .files import read_played, read_sidecar
    from .identification import estimate_frf

    time, u, y = read_played(drive, measured, model)
    ramp = read_sidecar(drive).get("ramp_s") or 0.0
    return time, estimate_frf(time, u, y, resolution=resolution, window=(time[0] + ramp, time[-1] - ramp))


@app.command()
@user_errors
def identify(drive: Path = typer.Option(..., "--drive", dir_okay=False, help="The excitation drive played."),
             measured: Path = typer.Option(..., "--measured", dir_okay=False, help="The wrench measured (time,Fx..Mz)."),
             out: Path = typer.Option(..., "--out", dir_okay=False, help="FRF file to write (.npz)."),
             resolution: float = typer.Option(1.0, "--resolution", help="Frequency resolution [Hz]."),
             config: Optional[Path] = ConfigOption):
    """The 6x6 frequency response from drive to measured wrench (H1), with coherence and condition per line.

    FRF.npz holds frequency_hz (f,), H (f, 6, 6) complex (rows Fx..Mz,
    columns legs), coherence (f, 6), condition (f,), relative_error (f, 6),
    blocks and resolution_hz. The ramps named in the drive's sidecar are left
    out of the estimate.
    """
    import numpy as np

    from .config import load_model
    from .files import atomic_output, check_outputs

    check_outputs({"--drive": drive, "--measured": measured}, {"--out": out})
    _, result = _identified(drive, measured, load_model(config).simulator, resolution)
    with atomic_output(out, "wb") as fh:
        np.savez(fh, **result.as_arrays())
    band = result.coherence.min(axis=1) > 0.9
    typer.echo(f"wrote {out}: {result.frequency_hz.size} lines at {result.resolution_hz:g} Hz from {result.blocks} "
               f"blocks; coherence above 0.9 on {int(band.sum())} lines")


@app.command()
@user_errors
def calibrate(drive: Path = typer.Option(..., "--drive", dir_okay=False, help="The excitation drive played."),
              measured: Path = typer.Option(..., "--measured", dir_okay=False,
                                            help="The wrench it gave (time,Fx..Mz)."),
              out: Path = typer.Option(..., "--out", dir_okay=False, help="Calibrated model file to write (TOML)."),
              config: Optional[Path] = ConfigOption,
              measurement: Optional[Path] = typer.Option(
                  None, "--measurement", dir_okay=False,
                  help="A file whose [measurement] table declares the chain (transducer, filters, latency), where "
                       "--config has none; its sensitivities and cross talk are left for the fit to find."),
              tolerances: Optional[Path] = typer.Option(
                  None, "--tolerances", dir_okay=False,
                  help="The machine's tolerances ([tolerances], as for rig draw): each parameter's prior spread; "
                       "the example's when omitted."),
              resolution: float = typer.Option(5.0, "--resolution", help="Frequency resolution of the FRF [Hz]."),
              band: Optional[tuple[float, float]] = typer.Option(None, "--band", help="Lines fitted LO HI [Hz]; "
                                                                 "when omitted, every line above three times the "
                                                                 "design's highest suspension mode and inside the "
                                                                 "excitation's recorded band (coherent lines only)."),
              accept: bool = typer.Option(False, "--accept", help="Write the calibrated model even when the fit is "
                                          "not credible (chi-square far above 1, a parameter on its bound).")):
    """Fit the design's parameters and drive path to what the machine measured; write the calibrated model.

    Identifies the response from the excitation (H1) and fits, to it and to
    the excitation record's own low band (the suspension modes, in time from
    rest), the joints, each leg's force gain (force constant with
    [actuators]), masses, centroid, inertias, stiffness, damping, the drive
    path's delay and hold ([drive] hold, delay) and, with a declared chain,
    its channels' sensitivities and resonances, within 4 prior spreads of the
    design. A resonance the residual shows is fitted as a mount resonance.
    Prints each parameter's change, uncertainty and distance from the design,
    the reduced chi-square, the parameters beyond 3 prior spreads and what the
    residual shows; refuses (exit 2, no file) a fit that is not credible
    unless --accept. The calibrated file keeps the design's drive kind and is
    a valid model and rig file.

    Example: microvib calibrate --drive exc.csv --measured meas.csv --measurement rig.toml --out cal.toml
    """
    import numpy as np

    from .calibration import calibrate as fit
    from .config import declared_chain, load_model, model_file_text, model_rig, read_tolerances
    from .files import check_outputs, read_sidecar, sidecar, write_text
    from .loop import LOW_BAND_FACTOR
    from .modes import normal_modes
    from .records import low_band_record

    check_outputs({"--drive": drive, "--measured": measured, "--config": config, "--measurement": measurement,
                   "--tolerances": tolerances}, {"--out": out, "the sidecar of --out": sidecar(out)})
    loaded = load_model(config)
    table = loaded.values.get("measurement")
    if table is None and measurement is not None:
        table = declared_chain(load_model(measurement).values.get("measurement", {}))
    design_rig = model_rig(loaded, table or {})
    priors = {} if tolerances is None else read_tolerances(tolerances)[0]     # the rest: calibration's defaults
    time, frf = _identified(drive, measured, loaded.simulator, resolution)
    fs = 1.0 / (time[1] - time[0])
    from .calibration import MODE_MARGIN
    from .files import read_played
    _, u, y = read_played(drive, measured, loaded.simulator)
    cutoff = LOW_BAND_FACTOR * MODE_MARGIN * float(np.max(normal_modes(loaded.simulator).frequencies_hz))
    record = low_band_record(time, u, y, cutoff_hz=cutoff) if cutoff < 0.2 * fs else None
    records = [record] if record is not None and np.all(np.isfinite(record.sigma)) else []
    from tqdm import tqdm
    with tqdm(desc="fitting", unit=" model evaluations", disable=None, leave=False) as bar:
        excited = read_sidecar(drive).get("band_hz")          # an excite drive records its band
        result = fit(design_rig, frf, sample_rate=fs, band=band, priors=priors, records=records,
                     excited=tuple(excited) if isinstance(excited, list) and len(excited) == 2 else None,
                     progress=lambda n: bar.update(n - bar.n))
    typer.echo(result.table())
    typer.echo(f"\nmisfit of the response over {result.lines} lines ({result.band_hz[0]:g}-{result.band_hz[1]:g} "
               f"Hz): design {result.misfit_design_pct:.3g} %, calibrated {result.misfit_pct:.3g} %; "
               f"{result.record_samples} samples of the record's low band (below {cutoff:.3g} Hz) fitted too")
    typer.echo(result.verdict())
    if result.indistinguishable:
        typer.echo(f"{len(result.indistinguishable)} combinations the data cannot tell apart (kept near the design); "
                   "the largest components of the five weakest:")
        for info, combo in result.indistinguishable[:5]:
            typer.echo(f"  information {info:.2g}: " + " ".join(f"{c:+.2f} {n}" for n, c in combo))
    if not result.credible and not accept:
        raise MicrovibError("the calibration is not credible (" + "; ".join(result.reasons) + "); nothing written. "
                            "Declare what the model lacks, widen --tolerances where the machine may be further "
                            "off, or write it all the same with --accept")
    chain = result.measurement_table(table) if table else (
        result.measurement_table({}) if result.rig.mount_frequency is not None else None)
    text = model_file_text(result.model, f"{loaded.source} calibrated by microvib calibrate\nfrom {drive} and "
                                         f"{measured}: misfit {result.misfit_design_pct:.3g} % -> "
                                         f"{result.misfit_pct:.3g} %, reduced chi-square "
                                         f"{result.reduced_chi_square:.3g}", chain, result.path)
    write_text(out, text)
    _write_sidecar(out, {"kind": "microvib calibration", "design": loaded.source, "design_sha256": loaded.sha256,
                         "drive": str(drive.resolve()), "measured": str(measured.resolve()),
                         "resolution_hz": resolution, "accepted_anyway": not result.credible, **result.summary()})
    typer.echo(f"wrote {out}")


@app.command()
@user_errors
def campaign(out: Path = typer.Option(..., "--out", file_okay=False, help="Folder for every drive, measurement, "
                                      "the FRF, the calibrated model, summary.json and report.html (new or empty)."),
             rig: Optional[Path] = typer.Option(None, "--rig", dir_okay=False,
                                                help="Rig file to play on; the example rig when neither --rig nor "
                                                     "--player is given."),
             player: Optional[str] = typer.Option(None, "--player", help="Your acquisition instead: a command with "
                                                  "{drive} and {measured} in it (run without a shell)."),
             config: Optional[Path] = ConfigOption,
             target: Optional[Path] = TargetOption,
             measurement: Optional[Path] = typer.Option(
                 None, "--measurement", dir_okay=False,
                 help="A file whose [measurement] table declares the chain, where --config has none (with --rig: "
                      "the rig file's own declaration, less its sensitivities and cross talk)."),
             iterations: int = typer.Option(5, "--iterations", help="Plays of the target's drive, at most."),
             tolerance: float = typer.Option(0.1, "--tolerance", help="Error to reach [%]: each tone's "
                                             "amplitude, or each channel's RMS for a time series."),
             phase_tolerance: float = typer.Option(0.1, "--phase-tolerance",
                                                   help="Each tone's phase error to reach [deg]."),
             sample_rate: float = typer.Option(20_000.0, "--sample-rate", help="Drive and acquisition rate [Hz]."),
             duration: float = typer.Option(0.6, "--duration", help="First drive's length for tones and "
                                            "constant-speed wheels [s] (a run-up or a series takes its own)."),
             max_duration: float = typer.Option(12.0, "--max-duration", help="Longest tone drive [s]: later "
                                                "drives are made as long as the measured noise needs, up to this."),
             excitation_duration: float = typer.Option(4.0, "--excitation-duration",
                                                       help="Length of the identification drive [s], ramps "
                                                            "included: six uncorrelated random signals from 2 Hz up "
                                                            "(the suspension modes) to 1 kHz."),
             level: float = typer.Option(0.5, "--level", help="Excitation RMS of leg force per leg [N]; with "
                                         "[actuators] the commands that give it through the design's coils."),
             gain: float = typer.Option(1.0, "--gain", help="B, the correction's gain (0 < B <= 1.5)."),
             accept_calibration: bool = typer.Option(False, "--accept-calibration",
                                                     help="Plan on the calibration even when it is not credible "
                                                          "(chi-square far above 1, a parameter on its bound)."),
             player_timeout: float = typer.Option(600.0, "--player-timeout",
                                                  help="Seconds one play of --player may take before it is "
                                                       "stopped [s]."),
             engine: bool = typer.Option(False, "--engine", help="Play the rig's machine in the MuJoCo engine "
                                         "instead of the virtual rig: no hold (the engine reads the drive by "
                                         "spline), its own integrator, the rig's noise on the wrench and its delay "
                                         "and latency; needs the optional extra.")):
    """The whole loop: excite, play, identify, calibrate, plan exactly on the calibrated model, play, iterate.

    The calibration fits the drive path (hold, delay) and the mechanics to the
    identified response and to the excitation's own low band (the suspension
    modes); a fit that is not credible is not planned on. Each step corrects
    the best drive so far, with less gain where the response is uncertain;
    a play that came out worse is stepped back (half the step, replayed), and
    the design's own plan is played when it would have done better. Tone
    drives start at --duration and are made as long as the measured noise
    needs (up to --max-duration). Stops at the tolerance, after --iterations
    plays, at the noise floor, or when stepping back does not help; keeps the
    best drive. Writes every drive and measurement as it is played, frf.npz,
    calibrated.toml, summary.json and report.html into --out. A campaign that
    fails partway keeps what it measured; the same command again goes on from
    there without playing again what was played.

    Example: microvib campaign --target src/microvib/data/example_tones.csv --rig
    src/microvib/data/example_rig.toml --out campaign-out
    """
    import math
    from importlib import resources

    import numpy as np

    from .campaign import CampaignFolder, CampaignSettings, run_campaign
    from .config import declared_chain, load_model, load_rig
    from .players import CommandPlayer
    from .rig import RigPlayer

    if rig is not None and player is not None:
        raise MicrovibError("give --rig or --player, not both")
    if engine and player is not None:
        raise MicrovibError("--engine plays a rig's machine in the engine: give --rig, not --player")
    if not (iterations >= 1):
        raise MicrovibError(f"--iterations must be at least 1, got {iterations}")
    for name, value in (("--tolerance", tolerance), ("--phase-tolerance", phase_tolerance),
                        ("--player-timeout", player_timeout)):
        if not (value > 0 and math.isfinite(value)):
            raise MicrovibError(f"{name} must be positive, got {value!r}")
    if not (math.isfinite(duration) and 0 < duration <= max_duration):
        raise MicrovibError(f"--duration must be positive and at most --max-duration ({max_duration:g} s), "
                            f"got {duration!r}")
    band_top = min(1000.0, 0.2 * sample_rate) if math.isfinite(sample_rate) and sample_rate > 0 else 1000.0
    settings = CampaignSettings(sample_rate=sample_rate, excitation_duration=excitation_duration,
                                excitation_level=level, duration=duration, max_duration=max_duration,
                                iterations=iterations, tolerance_pct=tolerance, tolerance_deg=phase_tolerance,
                                gain=gain, accept_calibration=accept_calibration, excitation_band=(2.0, band_top))
    try:                                    # every option before any work or any folder
        settings.check()
    except RequestError as exc:             # the settings' names, as the options spell them
        names = {"excitation_level": "level", "tolerance_pct": "tolerance", "tolerance_deg": "phase_tolerance"}
        raise RequestError(names.get(exc.parameter, exc.parameter), exc.message) from None
    folder = CampaignFolder(out)            # refuses a folder that holds anything but this campaign's leftovers
    design = load_model(config)
    chain = None
    if measurement is not None:
        chain = declared_chain(load_model(measurement).values.get("measurement", {}))
    if player is not None:
        play = CommandPlayer(player, timeout=player_timeout)
    else:
        rig_path = rig if rig is not None else resources.files("microvib.data").joinpath("example_rig.toml")
        loaded_rig = load_rig(rig_path)
        design_kind, rig_kind = (m.actuators is not None for m in (design.simulator, loaded_rig.rig.machine))
        if design_kind != rig_kind:
            what = {True: "amplifier commands [V]", False: "leg forces [N]"}
            raise MicrovibError(f"the design's drive is {what[design_kind]} but the rig {rig_path} takes "
                                f"{what[rig_kind]}: both must have [actuators], or neither")
        if engine:
            from .engine import EnginePlayer
            r = loaded_rig.rig
            density = np.broadcast_to(np.asarray(r.noise_density, dtype=float), (r.channels,))
            if r.plate is not None:        # the plate's channel noise as the wrench's (the makers' formulae)
                W = r.plate.wrench_from_channels(np.eye(8)).T
                density = np.sqrt((W**2) @ density**2)
            play = EnginePlayer(r.machine, noise_density=density, delay=r.path.delay + r.latency, seed=r.seed)
            chain = {}                     # the engine measures the wrench itself
            typer.echo(f"playing {rig_path}'s machine in the MuJoCo engine", err=True)
        else:
            play = RigPlayer(loaded_rig.rig)
            if chain is None:
                chain = declared_chain(loaded_rig.model.values.get("measurement", {}))
            typer.echo(f"playing on the rig {rig_path}", err=True)
    tgt = _load_target(target, design.simulator)
    try:
        summary = run_campaign(folder, design, play, tgt, chain_table=chain, settings=settings,
                               progress=lambda m: typer.echo(m, err=True))
    except (MicrovibError, Interrupted) as exc:
        folder.fail(str(exc) if isinstance(exc, MicrovibError) else "interrupted")
        kept = folder.kept()
        what = (f"interrupted ({signal.Signals(exc.signum).name})" if isinstance(exc, Interrupted)
                else f"error: {exc}")
        typer.echo(what, err=True)
        typer.echo(f"kept {kept} in {out}; run the same command again to go on from there (what was measured is "
                   "not played again)" if kept else f"nothing was measured; {out} is left as it was", err=True)
        raise typer.Exit(128 + exc.signum if isinstance(exc, Interrupted) else 2) from None
    typer.echo(f"{summary['stopped']}; best drive {out / str(summary['final_drive'])}")


@app.command()
@user_errors
def iterate(drive: Path = typer.Option(..., "--drive", dir_okay=False, help="The drive played, D_k."),
            measured: Path = typer.Option(..., "--measured", dir_okay=False, help="What it gave, M_k (time,Fx..Mz)."),
            out: Path = typer.Option(..., "--out", dir_okay=False, help="The corrected drive D_k+1 to write."),
            target: Optional[Path] = typer.Option(None, "--target", dir_okay=False,
                                                  help="Tone table or constant-speed wheel; from the drive's "
                                                       "provenance when omitted."),
            frf_file: Optional[Path] = typer.Option(None, "--frf", dir_okay=False,
                                                    help="Identified response (FRF.npz); the model's when omitted."),
            config: Optional[Path] = ConfigOption,
            gain: float = typer.Option(1.0, "--gain", help="B, the step's gain (0 < B <= 1.5)."),
            rcond: float = typer.Option(1e-3, "--rcond", help="Singular values of H below this fraction of the "
                                                              "largest are left out of its inverse."),
            band: Optional[tuple[float, float]] = typer.Option(None, "--band", help="Lines corrected LO HI [Hz] "
                                                               "(time series); when omitted, where the target has "
                                                               "content (all but 1e-8 of its energy) and the "
                                                               "response is known.")):
    """One drive correction, d_k+1 = d_k + B H^+ (r - y_k), tone by tone or line by line.

    Tone targets (tone tables, constant-speed wheels) are corrected tone by
    tone; time series and wheel run-ups line by line of the record's Fourier
    transform. Prints the error before the step (per tone and channel; or
    each channel's RMS error and TRAC, with the error spectrum in the
    sidecar) and records it in the new drive's sidecar; refuses a step whose
    error grew since the last one (the loop diverges, or stalls at the noise
    floor: within four times the measurement's noise), notes a step that
    gained less than a tenth, and refuses any drive beyond the limits.
    Without --frf the response is the model's, through the measuring chain
    its file declares.
    """
    import numpy as np

    from .config import load_model, model_rig
    from .files import check_outputs, compared_target, drive_columns, read_played, read_sidecar, sidecar, write_columns
    from .iteration import check_gain, check_rcond
    from .loop import iterate_drive
    from .planning.limits import check_drive_limits
    from .wheel import WheelModel, wheel_tone_table

    check_gain(gain)
    check_rcond(rcond)
    check_outputs(_drive_inputs(drive, config) | {"--measured": measured, "--frf": frf_file, "--target": target},
                  {"--out": out, "the sidecar of --out": sidecar(out)})
    loaded = load_model(config)
    model = loaded.simulator
    drive_meta = read_sidecar(drive)
    target_path = compared_target(drive, target, drive_meta)
    tgt = _load_target(target_path, model)
    if isinstance(tgt, WheelModel) and tgt.speed.duration <= 0:
        tgt = wheel_tone_table(tgt)             # a constant-speed wheel: its tones
    time, d, y = read_played(drive, measured, model)
    ramp = drive_meta.get("ramp_s")
    if ramp is None:
        raise MicrovibError(f"no ramp known for {drive}: its sidecar must record ramp_s")
    frf_data = None
    if frf_file is not None:
        from .files import read_frf
        frf_data = read_frf(frf_file)
    previous_meta = drive_meta.get("iteration") or {}
    step = iterate_drive(tgt, time, d, y, ramp=ramp, rig=model_rig(loaded), frf=frf_data, band=band, gain=gain,
                         rcond=rcond, previous_error=previous_meta.get("max_error_pct_before"))
    record, report = step.record, step.report
    if step.note is not None:
        typer.echo(f"note: {step.note}", err=True)
    check_drive_limits(model, time, step.drive)
    write_columns(out, drive_columns(model), time, step.drive)
    kept = {k: v for k, v in drive_meta.items() if k not in ("legs", "diagnostics")}     # stale for the new drive
    meta = {**kept, "method": "iterated", "drive": str(drive.resolve()), "measured": str(measured.resolve()),
            "peak": np.max(np.abs(step.drive), axis=0).tolist(),
            "iteration": {"gain": gain, "rcond": rcond, "response": str(frf_file) if frf_file else "model", **record,
                          "step": int(previous_meta.get("step", 0)) + 1}}
    _write_sidecar(out, meta)
    typer.echo(f"{report}; wrote {out}")


@app.command()
@user_errors
def frf(config: Optional[Path] = ConfigOption,
        freq: list[float] = typer.Option([50.0, 100.0, 200.0, 250.0], "--freq",
                                         help="Frequency [Hz]; repeat the option for several (--freq 50 --freq 100)."),
        out: Optional[Path] = typer.Option(None, "--out", dir_okay=False,
                                           help="CSV of the complex 6x6 responses (re/im per entry).")):
    """Linear 6x6 frequency response from the drive to the base wrench [N, N m].

    The drive is leg forces [N], or with [actuators] the amplifier commands
    [V] (the back-EMF of voltage amplifiers included).
    """
    import numpy as np

    from .config import load_model
    from .files import atomic_output
    from .small_motion import drive_response
    from .targets import CHANNELS

    from .files import check_outputs
    check_outputs({"--config": config}, {"--out": out})
    model = load_model(config).simulator
    f = np.asarray(freq, dtype=float)
    if not np.all(np.isfinite(f)) or np.any(f < 0):
        raise MicrovibError(f"--freq must be finite and not negative, got {freq}")
    G = drive_response(model, f)
    for k, fk in enumerate(f):
        typer.echo(f"{fk:g} Hz  |G| (rows {', '.join(CHANNELS)}; columns legs 1-6, "
                   f"{'N' if model.actuators is None else 'V'})")
        with np.printoptions(precision=4, suppress=False, linewidth=120):
            typer.echo(str(np.abs(G[k])))
    if out is not None:
        names = [f"{c}_f{j + 1}_{part}" for c in CHANNELS for j in range(6) for part in ("re", "im")]
        table = np.column_stack([f, np.stack([G.real, G.imag], axis=-1).reshape(len(f), -1)])
        with atomic_output(out) as fh:
            fh.write(",".join(["frequency_hz"] + names) + "\n")
            np.savetxt(fh, table, delimiter=",", fmt="%.17g")
        typer.echo(f"wrote {out}")


@app.command()
@user_errors
def reproduce(out: Path = typer.Option(Path("microvib-out"), "--out", file_okay=False,
                                       help="Folder for report.html, figures, CSV tables and summary.json.")):
    """Reproduce the paper end to end on the built-in model: modes, planning, simulation, engine, report."""
    from .report import reproduce as run
    summary = run(out, progress=lambda msg: typer.echo(msg, err=True))
    t5 = summary["table5"]
    typer.echo(f"Table 3: microvib {', '.join(f'{f:.3f}' for f in summary['table3']['microvib_hz'])} Hz")
    typer.echo(f"Table 5: max difference: paper printed {t5['paper_printed_max_pct']:.2f} %, paper's method re-run "
               f"{t5['paper_method_rerun']['max_difference_pct']:.3g} %, exact in microvib "
               f"{t5['exact_microvib']['max_difference_pct']:.3g} %"
               + (f", exact in MuJoCo {t5['exact_mujoco']['max_difference_pct']:.3g} %" if t5["exact_mujoco"] else ""))
    typer.echo(f"report: {out / 'report.html'}")


@app.command()
def bench(as_json: bool = typer.Option(False, "--json", help="Print a JSON object instead of text."),
          long_minutes: list[float] = typer.Option([1.0, 10.0], "--long-minutes",
                                                   help="Wheel run-up lengths to plan [min]; repeat the option "
                                                        "for several."),
          quick: bool = typer.Option(False, "--quick", help="Every size and duration x 0.01: checks that the "
                                                            "benchmark runs (seconds); the figures mean little.")):
    """Measure speed: inverse dynamics, planning, engine verification, long runs (about a minute)."""
    from .bench import format_benchmarks, run_benchmarks
    result = run_benchmarks(progress=lambda msg: typer.echo(msg, err=True), long_minutes=tuple(long_minutes),
                            scale=0.01 if quick else 1.0)
    typer.echo(json.dumps(result, indent=2) if as_json else format_benchmarks(result))


def main():
    """The ``microvib`` command: SIGINT and SIGTERM unwind (exit 130, 143) and leave no partial output."""
    signal.signal(signal.SIGTERM, _interrupt)
    signal.signal(signal.SIGINT, _interrupt)
    app()
