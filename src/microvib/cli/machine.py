"""``plate``, ``rig run``, ``rig serve`` and ``rig draw``: a force plate's channels, the virtual rig (a file at a time or streamed), and machines drawn as built."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import numpy as np
import typer

from ..errors import MicrovibError, RequestError
from .app import (ConfigOption, _drive_inputs, _progress_bar,
                  _write_sidecar, app, rig_app, user_errors)


@app.command(short_help="A force plate's eight channels to the wrench on the mount.")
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

    Example:

    \b
      microvib plate --plate src/microvib/data/example_plate.toml --channels raw.csv --out wrench.csv
    """
    import hashlib

    from ..files.plate_file import load_plate
    from ..files import SeriesReader, SeriesWriter, check_outputs, sidecar
    from ..machine.plate import PLATE_CHANNELS
    from ..disturbance.targets import CHANNELS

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


@rig_app.command("run", short_help="Play a drive on the virtual rig, measured like hardware.")
@user_errors
def rig_run(rig_file: Path = typer.Option(..., "--rig", dir_okay=False,
                                          help="Rig file: a model file (the machine as built) with an optional "
                                               "[measurement] table."),
            drive: Path = typer.Option(..., "--drive", dir_okay=False, help="Drive file: CSV (time,f1..f6) or .npy."),
            out: Path = typer.Option(..., "--out", dir_okay=False,
                                     help="Measured wrench to write: CSV (time,Fx..Mz) or .npy."),
            raw: Optional[Path] = typer.Option(None, "--raw", dir_okay=False,
                                               help="Also write the plate's eight measured channels (plate rigs)."),
            fidelity: Optional[str] = typer.Option(None, "--fidelity",
                                                   help="The machine played: linear (about its pose, exact, fast), "
                                                        "second-order (that with its second-order correction), "
                                                        "nonlinear (the full dynamics) or auto (the first of "
                                                        "these whose estimated error is small); the rig file's, "
                                                        "else auto.")):
    """Play a drive on the virtual rig: held by the DAC, saturated at max_force, measured with noise and delay.

    Writes the measured wrench on the mount about O (for a plate rig, the
    measured channels converted by the makers' formulae) and a sidecar with
    the rig's and the drive's SHA-256, the seed, the samples clipped at
    max_force and the latency applied. The noise of a play is drawn from the
    rig's seed and the drive's hash: same rig and drive, same bytes; another
    drive, other noise, as on hardware.

    Example:

    \b
      microvib rig run --rig src/microvib/data/example_rig.toml --drive drive.csv --out meas.csv
    """
    import contextlib
    import dataclasses
    import hashlib

    from ..files.rig_file import load_rig
    from ..machine.linear_mechanics import check_fidelity
    from ..files import SeriesReader, SeriesWriter, check_outputs, drive_columns, sidecar
    from ..machine.plate import PLATE_CHANNELS
    from ..disturbance.targets import CHANNELS

    outputs = {"--out": out, "the sidecar of --out": sidecar(out), "--raw": raw}
    check_outputs(_drive_inputs(drive, None) | {"--rig": rig_file}, outputs)
    loaded = load_rig(rig_file)
    drive_sha = hashlib.sha256(drive.read_bytes()).hexdigest()
    # hardware's noise differs from play to play: the noise is drawn from the rig's seed and the drive's hash,
    # so the same drive on the same rig gives the same bytes and another drive other noise
    rig = loaded.rig.for_drive(drive_sha)
    if fidelity is not None:
        rig = dataclasses.replace(rig, fidelity=check_fidelity(fidelity, "fidelity", RequestError))
    if raw is not None and rig.plate is None:
        raise RequestError("raw", "this rig measures the wrench itself (no [measurement.plate]): no raw channels")
    reader = SeriesReader(drive, drive_columns(rig.machine))

    def play(rig):
        saturated, latency, step, stops, played, error = 0, 0, None, 0, "nonlinear", None
        with _progress_bar(reader.rows, "rig", unit="samples") as bar, \
                SeriesWriter(out, CHANNELS, rows=reader.rows) as writer, contextlib.ExitStack() as stack:
            raw_writer = stack.enter_context(SeriesWriter(raw, PLATE_CHANNELS, rows=reader.rows)) if raw else None
            for piece in rig.run_blocks(reader.blocks()):
                writer.write(piece.time, piece.measured)
                if raw_writer is not None:
                    raw_writer.write(piece.time, piece.raw)
                saturated, latency = saturated + piece.saturated_samples, piece.latency_samples
                stops += piece.end_stop_steps
                played, error = piece.fidelity, piece.linearisation_error
                if piece.time.size > 1:
                    step = float(piece.time[1] - piece.time[0])
                bar.update(piece.time.size)
        return saturated, latency, step, stops, played, error

    # auto: where the machine leaves its range, the whole drive again on the next fidelity
    saturated, latency, step, stops, played, error = rig.with_fallback(play)
    from ..files import read_sidecar
    drive_meta = read_sidecar(drive)
    meta = {"kind": "microvib wrench", "engine": "virtual rig", "rig": str(rig_file.resolve()),
            "rig_sha256": loaded.model.sha256, "seed": loaded.rig.seed, "noise_seed": rig.seed,
            "drive": str(drive.resolve()), "drive_sha256": drive_sha,
            "target": drive_meta.get("target"), "target_sha256": drive_meta.get("target_sha256"),
            "ramp_s": drive_meta.get("ramp_s"), "saturated_samples": saturated, "latency_samples": latency,
            "oversampling": rig.oversampling, "end_stop_steps": stops, "fidelity": played,
            "linearisation_error": error, "columns": ["time"] + list(CHANNELS)}
    _write_sidecar(out, meta)
    note = f"; {saturated} drive samples clipped at max_force" if saturated else ""
    if stops:
        note += (f"; the legs hit their end stops (max_stroke {rig.machine.max_stroke:g} m) for {stops} integration "
                 f"steps ({stops * step / rig.oversampling * 1e3:.3g} ms): the wrench shows the impacts")
    typer.echo(f"wrote {out}: {reader.rows} samples{note}; machine played "
               + ("nonlinear (the full dynamics)" if played == "nonlinear" else
                  "linear about its pose" + (" with its second-order correction" if played == "second-order" else "")
                  + f" (estimated error {error:.2g} of the signal)"))
    if step is not None and rig.anti_alias_hz is not None and rig.anti_alias_hz >= 0.5 / step:
        typer.echo(f"warning: the record aliases: the chain's anti-alias filter ({rig.anti_alias_hz:g} Hz) lies at "
                   f"or above the Nyquist frequency of the drive's rate ({0.5 / step:g} Hz), so what the wrench "
                   "holds between them folds back into the band, as on hardware", err=True)


@rig_app.command("draw", short_help="Draw a machine as built from a design and its tolerances.")
@user_errors
def rig_draw(tolerances: Path = typer.Option(..., "--tolerances", dir_okay=False,
                                             help="Tolerance file: [tolerances] (joint offsets [m], relative mass, "
                                                  "inertia, stiffness, force-gain and sensitivity spreads, damping "
                                                  "[N s/m]) and an optional [measurement] to copy."),
             seed: int = typer.Option(..., "--seed", help="Seed of the draw: the same seed, the same machine."),
             out: Path = typer.Option(..., "--out", dir_okay=False, help="Rig file to write (TOML)."),
             config: Optional[Path] = ConfigOption):
    """Draw a machine as built at random from a design model and tolerances; write it as a rig file.

    Example:

    \b
      microvib rig draw --tolerances src/microvib/data/example_tolerances.toml --seed 1 --out rig.toml
    """
    from ..files.model_file import load_model
    from ..files.rig_file import draw_rig_text, load_rig
    from ..files import check_outputs, write_text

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


def _fault(text: Optional[str]) -> Optional[tuple[float, float]]:
    """``FACTOR@SECONDS`` -> (factor, seconds), checked."""
    if text is None:
        return None
    try:
        factor, at = (float(v) for v in text.split("@"))
    except ValueError:
        raise RequestError("gain-step", f"must be FACTOR@SECONDS (for example 3@2.0), got {text!r}") from None
    if not (np.isfinite(factor) and factor > 0 and np.isfinite(at) and at >= 0):
        raise RequestError("gain-step", f"needs a positive factor and a time >= 0 s, got {text!r}")
    return factor, at


@rig_app.command("serve", short_help="The virtual rig as a streaming player (--player-stream's reference).")
@user_errors
def rig_serve(rig_file: Path = typer.Option(..., "--rig", dir_okay=False, help="Rig file, as for rig run."),
              gain_step: Optional[str] = typer.Option(None, "--gain-step",
                                                      help="Rehearse a fault: the amplifiers' gain steps by "
                                                           "FACTOR at SECONDS into the play (FACTOR@SECONDS, "
                                                           "e.g. 3@2.0)."),
              stall_after: Optional[float] = typer.Option(None, "--stall-after",
                                                          help="Rehearse a hung driver: from SECONDS into the "
                                                               "play, read and answer nothing."),
              fault_in: Optional[str] = typer.Option(None, "--fault-in",
                                                     help="The faults only in the play whose label starts with "
                                                          "this (the loop's: 'the excitation', 'play 2 (step)', "
                                                          "...); in every play when omitted.")):
    """Play one streamed play on the virtual rig: the other end of the streaming protocol, over stdin and stdout.

    Reads the protocol's header and drive blocks on standard input, plays each
    block on the rig as it comes and writes its measured wrench to standard
    output (the protocol: docs/guide/streaming.md). This is what a user's
    acquisition program does with hardware; the loop watches each block and
    ramps the drive down on an abort, Ctrl-C, a signal or a stall.

    Example:

    \b
      microvib campaign --target T --player-stream "microvib rig serve --rig src/microvib/data/example_rig.toml" --out c
    """
    import sys

    from ..files.rig_file import load_rig
    from ..files.rig_server import serve

    if stall_after is not None and not (np.isfinite(stall_after) and stall_after >= 0):
        raise RequestError("stall-after", f"must be a time >= 0 s, got {stall_after!r}")
    rig = load_rig(rig_file).rig
    played = serve(rig, sys.stdin.buffer, sys.stdout.buffer, gain_step=_fault(gain_step), stall_after=stall_after,
                   fault_in=fault_in)
    typer.echo(f"served {played} samples on the rig {rig_file}", err=True)
