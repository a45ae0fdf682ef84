"""The ``campaign`` command: the whole loop on a machine, every file kept."""

from __future__ import annotations

import signal
from pathlib import Path
from typing import Optional

import typer

from ..errors import MicrovibError, RequestError
from .app import ConfigOption, Interrupted, TargetOption, app, user_errors

#: ``campaign``'s exit status when its plays ended without meeting the tolerance (the best drive kept).
TOLERANCE_NOT_MET = 3
#: Exit status of a campaign a declared limit stopped: the target beyond the machine, or a drive that would pass it.
LIMIT_REFUSED = 4


@app.command(short_help="The whole loop on a machine: excite ... iterate, every file kept.")
@user_errors
def campaign(out: Path = typer.Option(..., "--out", file_okay=False, help="Folder for every drive, measurement, "
                                      "the FRF, the calibrated model, summary.json and report.html (new or empty)."),
             rig: Optional[Path] = typer.Option(None, "--rig", dir_okay=False,
                                                help="Rig file to play on; the example rig when neither --rig nor "
                                                     "--player is given."),
             player: Optional[str] = typer.Option(None, "--player", help="Your acquisition instead, a whole record "
                                                  "at a time: a command with {drive} and {measured} in it (run "
                                                  "without a shell). A play cannot be stopped part way and is "
                                                  "judged only once it ends: for hardware, --player-stream."),
             player_stream: Optional[str] = typer.Option(
                 None, "--player-stream", help="Your acquisition, streamed: a command that reads drive blocks on "
                 "stdin and writes measured blocks to stdout (the streaming protocol; `microvib rig serve` is "
                 "its reference). Every play is watched block by block and ramped down on an abort, Ctrl-C, a "
                 "signal or a stall."),
             player_stall: float = typer.Option(10.0, "--player-stall", help="Seconds without a measured block "
                                                "after which --player-stream's play is stopped as stalled [s]."),
             player_format: str = typer.Option("csv", "--player-format", metavar="[csv|npy|uff|netcdf]",
                                               help="The files --player's command reads and writes: CSV, .npy, "
                                                    "UFF 58 or the Rattlesnake netCDF layout (a measurement's "
                                                    "channels matched by direction and unit)."),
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
             data_format: str = typer.Option("csv", "--data-format", metavar="[csv|npy]",
                                             help="The drives' and measurements' files: csv (text, 17 digits) or "
                                                  "npy (NumPy's binary, 8 bytes a value: 40 % of "
                                                  "the CSV; every command reads both)."),
             engine: bool = typer.Option(False, "--engine", help="Play the rig's machine in the MuJoCo engine "
                                         "instead of the virtual rig: no hold (the engine reads the drive by "
                                         "spline), its own integrator, the rig's noise on the wrench and its delay "
                                         "and latency; needs the optional extra."),
             resolution: float = typer.Option(1.0, "--resolution", help="Random target: the line spacing of a "
                                              "breakpoint table's target, and of its control [Hz]."),
             play_duration: float = typer.Option(30.0, "--play-duration", help="Random target: each play's length, "
                                                 "ramps included [s]."),
             crest: float = typer.Option(3.0, "--crest", help="Random target: the drive's peaks clipped at this many "
                                         "sigma."),
             levels: str = typer.Option("-12,-6,-3", "--levels", help="Random target: the levels before full level "
                                        "[dB], comma-separated."),
             full_level_plays: int = typer.Option(4, "--full-level-plays", help="Random target: plays at full "
                                                  "level, at most."),
             abort_db: float = typer.Option(6.0, "--abort-db", help="Random target: a line or block this far from "
                                            "the target aborts the play [dB]."),
             warning_db: float = typer.Option(3.0, "--warning-db", help="Random target: a line or block this far "
                                              "is reported [dB]."),
             random_drive: str = typer.Option("auto", "--random-drive", metavar="[auto|planned|spectral]",
                                              help="Random target: the drive planned on the model for a wrench's "
                                                   "realisation (through the modes), or synthesised from its own "
                                                   "matrix; auto plans below 3x the highest mode.")):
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

    A random target (ASD breakpoints CSV or .npz spectral matrix) is a random
    test: after the calibration, plays at --levels then at full level, each a
    fresh Gaussian record whose spectral matrix is corrected from the last
    play's Welch estimate, watched block by block for peak, RMS and line
    aborts (--abort-db), ramped down on an abort; each play's spectrum is kept
    (spectrum_N.npz). It meets its tolerance when every line is within 1.5 dB
    and every coherence within 0.05 of the target.

    Every play (the excitation, plans, steps, random levels) is checked first
    against every limit declared: the design's (--config), the rig file's,
    force, stroke, current and voltage, peak and RMS; one that would pass a
    limit is not played, and a target beyond the machine is refused before
    the excitation, with its margin.

    Exit status: 0 when the tolerance is met, 3 when the plays ended without
    meeting it (the best drive is still kept: summary.json says why it
    stopped), 4 when a declared limit refused the target or a play
    (summary.json's "refused" names the leg, the limit and the peak), 2 on an
    error, 128 + N on signal N.

    Example:

    \b
      microvib campaign --target src/microvib/data/example_tones.csv --rig src/microvib/data/example_rig.toml --out c
    """
    import math
    from importlib import resources

    import numpy as np

    from ..campaign import CampaignFolder, CampaignSettings, run_campaign
    from ..files.model_file import load_model
    from ..files.rig_file import declared_chain, load_rig
    from ..files.players import CommandPlayer
    from ..machine.rig_player import RigPlayer

    given = [name for name, v in (("--rig", rig), ("--player", player), ("--player-stream", player_stream))
             if v is not None]
    if len(given) > 1:
        raise MicrovibError(f"give one of --rig, --player and --player-stream, not {' and '.join(given)}")
    if engine and (player is not None or player_stream is not None):
        raise MicrovibError(f"--engine plays a rig's machine in the engine: give --rig, not {given[0]}")
    if not (iterations >= 1):
        raise MicrovibError(f"--iterations must be at least 1, got {iterations}")
    for name, value in (("--tolerance", tolerance), ("--phase-tolerance", phase_tolerance),
                        ("--player-timeout", player_timeout), ("--player-stall", player_stall)):
        if not (value > 0 and math.isfinite(value)):
            raise MicrovibError(f"{name} must be positive, got {value!r}")
    if data_format not in ("csv", "npy"):
        raise MicrovibError(f"--data-format must be csv or npy, got {data_format!r}")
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
    from ..loop.random_control import RandomSettings
    try:
        level_list = tuple(float(v) for v in levels.split(",") if v.strip())
    except ValueError:
        raise RequestError("levels", f"must be numbers [dB] separated by commas, got {levels!r}") from None
    random = RandomSettings(play_duration=play_duration, crest=crest, levels_db=level_list,
                            full_level_plays=full_level_plays, abort_db=abort_db, warning_db=warning_db,
                            drive=random_drive)
    try:
        random.check()
    except RequestError as exc:
        raise RequestError({"levels_db": "levels", "drive": "random_drive"}.get(exc.parameter, exc.parameter),
                           exc.message) from None
    folder = CampaignFolder(out)            # refuses a folder that holds anything but this campaign's leftovers
    design = load_model(config)
    chain = None
    if measurement is not None:
        chain = declared_chain(load_model(measurement).values.get("measurement", {}))
    from ..files import read_target
    tgt = read_target(target, design.simulator.mount_point, resolution=resolution)   # before anything is announced
    from ..machine.limits import PlayLimits
    limits = PlayLimits()
    if player is not None or player_stream is not None:
        from ..files import drive_columns
        if player is not None:
            formats = {"csv": ".csv", "npy": ".npy", "uff": ".uff", "netcdf": ".nc"}
            if player_format not in formats:
                raise RequestError("player_format", f"must be csv, npy, uff or netcdf, got {player_format!r}")
            play = CommandPlayer(player, timeout=player_timeout, suffix=formats[player_format],
                                 columns=drive_columns(design.simulator))
        else:
            from ..files.stream_player import StreamCommandPlayer
            play = StreamCommandPlayer(player_stream, stall=player_stall, columns=drive_columns(design.simulator))
        if not PlayLimits.declared_by(design.simulator, "the design"):
            typer.echo(f"warning: {design.source} declares no limit (legs.max_force, legs.max_stroke, "
                       "legs.max_rms_force, actuators.max_current, max_voltage, max_rms_current): every drive will be "
                       "played as planned; declare your hardware's limits there", err=True)
    else:
        rig_path = rig if rig is not None else resources.files("microvib.data").joinpath("example_rig.toml")
        loaded_rig = load_rig(rig_path)
        limits = PlayLimits.declared_by(loaded_rig.rig.machine, f"the rig file {Path(str(rig_path)).name}")
        design_kind, rig_kind = (m.actuators is not None for m in (design.simulator, loaded_rig.rig.machine))
        if design_kind != rig_kind:
            what = {True: "amplifier commands [V]", False: "leg forces [N]"}
            raise MicrovibError(f"the design's drive is {what[design_kind]} but the rig {rig_path} takes "
                                f"{what[rig_kind]}: both must have [actuators], or neither")
        if engine:
            from ..machine.engine import EnginePlayer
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
    try:
        summary = run_campaign(folder, design, play, tgt, chain_table=chain, settings=settings,
                               progress=lambda m: typer.echo(m, err=True), data_format=data_format, random=random,
                               limits=limits)
    except (MicrovibError, Interrupted) as exc:
        folder.fail(str(exc) if isinstance(exc, MicrovibError) else "interrupted")
        kept = folder.kept()
        what = (f"interrupted ({signal.Signals(exc.signum).name})" if isinstance(exc, Interrupted)
                else f"error: {exc}")
        typer.echo(what, err=True)
        typer.echo(f"kept {kept} in {out}; run the same command again to go on from there (what was measured is "
                   "not played again)" if kept else f"nothing was measured; {out} is left as it was", err=True)
        raise typer.Exit(128 + exc.signum if isinstance(exc, Interrupted) else 2) from None
    if summary.get("refused"):
        if summary["plays"]:              # (a refusal before any play was told as it happened)
            typer.echo(f"a limit stopped the campaign: {summary['stopped']}", err=True)
        if summary["final_drive"]:
            typer.echo(f"best drive played: {out / str(summary['final_drive'])}")
        raise typer.Exit(LIMIT_REFUSED)
    if summary["final_drive"] is None:
        typer.echo(f"no drive was played: {summary['stopped']}", err=True)
        raise typer.Exit(TOLERANCE_NOT_MET)
    typer.echo(f"best drive {out / str(summary['final_drive'])}")
    if not str(summary["stopped"]).startswith(("the tolerance is met", "every line within")):
        raise typer.Exit(TOLERANCE_NOT_MET)
