"""``excite``, ``identify``, ``calibrate``, ``iterate`` and ``campaign``: the loop on a machine, step by step or whole."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from ..errors import MicrovibError, RequestError
from .app import ConfigOption, _drive_inputs, _load_target, _write_sidecar, app, user_errors


@app.command(short_help="An identification drive: six uncorrelated random signals.")
@user_errors
def excite(out: Path = typer.Option(..., "--out", dir_okay=False,
                                    help="Excitation drive to write: CSV or .npy, in the model's drive units."),
           config: Optional[Path] = ConfigOption,
           sample_rate: float = typer.Option(20_000.0, "--sample-rate", help="Drive sample rate [Hz]."),
           duration: float = typer.Option(10.0, "--duration", help="Length, ramps included [s]."),
           band: tuple[float, float] = typer.Option((5.0, 500.0), "--band", metavar="LO HI",
                                                    help="Excited band LO HI [Hz]."),
           level: float = typer.Option(0.5, "--level", help="RMS per leg [N, or V with [actuators]]: 0.5 N, as "
                                       "campaign excites."),
           ramp: float = typer.Option(0.5, "--ramp", help="Raised-cosine ramp in and out [s]."),
           seed: int = typer.Option(0, "--seed", help="Seed of the random signals.")):
    """An identification drive: six uncorrelated band-limited random signals, ramped, within the limits.

    In the model's drive units (leg forces, or amplifier commands with
    [actuators]); max_force is checked on a force drive, max_voltage and
    max_current (through the amplifier gain) on commands. Writes a sidecar.

    Example:

    \b
      microvib excite --band 2 1000 --duration 4 --out exc.csv
    """
    import numpy as np

    from ..files.model_file import load_model
    from ..files import check_outputs, drive_columns, sidecar, write_columns
    from ..loop.identification import random_excitation
    from ..planning.limits import check_drive_limits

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
    unit = "V (amplifier command)" if model.actuators is not None else "N (leg force)"
    typer.echo(f"wrote {out}: {time.size} samples, band {band[0]:g}-{band[1]:g} Hz, {level:g} {unit} RMS per leg")


def _identified(drive: Path, measured: Path, model, resolution: float):
    """``(time, FrequencyResponse)``: H1 of a played drive and its measurement, the sidecar's ramps left out."""
    from ..files import read_played, read_sidecar
    from ..loop.identification import estimate_frf

    time, u, y = read_played(drive, measured, model)
    ramp = read_sidecar(drive).get("ramp_s") or 0.0
    return time, estimate_frf(time, u, y, resolution=resolution, window=(time[0] + ramp, time[-1] - ramp))


@app.command(short_help="The 6x6 frequency response of a played excitation (H1).")
@user_errors
def identify(drive: Path = typer.Option(..., "--drive", dir_okay=False, help="The excitation drive played."),
             measured: Path = typer.Option(..., "--measured", dir_okay=False, help="The wrench measured (time,Fx..Mz)."),
             out: Path = typer.Option(..., "--out", dir_okay=False, help="FRF file to write (.npz)."),
             resolution: float = typer.Option(5.0, "--resolution", help="Frequency resolution [Hz], as calibrate and "
                                              "campaign take it: blocks of 1/resolution s, at least 8 of them "
                                              "(half overlapped) in the excitation's steady part."),
             config: Optional[Path] = ConfigOption):
    """The 6x6 frequency response from drive to measured wrench (H1), with coherence and condition per line.

    FRF.npz holds frequency_hz (f,), H (f, 6, 6) complex (rows Fx..Mz,
    columns legs), coherence (f, 6), condition (f,), relative_error (f, 6),
    blocks and resolution_hz. The ramps named in the drive's sidecar are left
    out of the estimate.

    Example:

    \b
      microvib identify --drive exc.csv --measured meas.csv --out frf.npz
    """
    import numpy as np

    from ..files.model_file import load_model
    from ..files import atomic_output, check_outputs

    check_outputs({"--drive": drive, "--measured": measured}, {"--out": out})
    _, result = _identified(drive, measured, load_model(config).simulator, resolution)
    with atomic_output(out, "wb") as fh:
        np.savez(fh, **result.as_arrays())
    band = result.coherence.min(axis=1) > 0.9
    typer.echo(f"wrote {out}: {result.frequency_hz.size} lines at {result.resolution_hz:g} Hz from {result.blocks} "
               f"blocks; coherence above 0.9 on {int(band.sum())} lines")


@app.command(short_help="Fit the design and its drive path to a played excitation.")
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
              frf_file: Optional[Path] = typer.Option(None, "--frf", dir_okay=False,
                                                      help="Fit this identified response instead of identifying "
                                                           "one from --drive and --measured (FRF.npz, or another "
                                                           "system's UFF 58 with each element's standard error); "
                                                           "the record's low band is fitted too."),
              band: Optional[tuple[float, float]] = typer.Option(None, "--band", metavar="LO HI", help="Lines fitted LO HI [Hz]; "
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

    Example:

    \b
      microvib calibrate --drive exc.csv --measured meas.csv --measurement src/microvib/data/example_rig.toml --out cal.toml
    """
    import numpy as np

    from ..loop.calibration import calibrate as fit
    from ..files.model_file import load_model, model_file_text
    from ..files.rig_file import declared_chain, model_rig, read_tolerances
    from ..files import check_outputs, read_sidecar, sidecar, write_text
    from ..loop.closed_loop import LOW_BAND_FACTOR
    from ..mechanics.modes import normal_modes
    from ..loop.records import low_band_record

    check_outputs({"--drive": drive, "--measured": measured, "--frf": frf_file, "--config": config,
                   "--measurement": measurement, "--tolerances": tolerances},
                  {"--out": out, "the sidecar of --out": sidecar(out)})
    loaded = load_model(config)
    table = loaded.values.get("measurement")
    if table is None and measurement is not None:
        table = declared_chain(load_model(measurement).values.get("measurement", {}))
    design_rig = model_rig(loaded, table or {})
    priors = {} if tolerances is None else read_tolerances(tolerances)[0]     # the rest: calibration's defaults
    time, frf = _identified(drive, measured, loaded.simulator, resolution)
    if frf_file is not None:
        from ..files import read_frf
        frf = read_frf(frf_file)
        if "standard_error" not in frf:
            raise MicrovibError(f"--frf {frf_file}: holds no standard error of H, which the fit weighs each line "
                                "by (microvib's FRF.npz and its UFF 58 export do; for another system's, give them "
                                "as UFF 58 function type 0 records with ID line 2 'standard error')")
        frf.setdefault("coherence", np.ones(frf["H"].shape[:2]))
    fs = 1.0 / (time[1] - time[0])
    from ..loop.calibration import MODE_MARGIN
    from ..files import read_played
    _, u, y = read_played(drive, measured, loaded.simulator)
    from ..disturbance.targets import CHANNELS
    flat = [CHANNELS[c] for c in range(y.shape[1]) if np.ptp(y[:, c]) == 0]
    if flat:
        raise MicrovibError(f"--measured {measured}: channel{'s' if len(flat) > 1 else ''} {', '.join(flat)} "
                            "never change (all zero or constant): nothing was measured there")
    excited = read_sidecar(drive).get("band_hz")          # an excite drive records its band
    excited = tuple(excited) if isinstance(excited, list) and len(excited) == 2 else None
    if band is not None and excited is not None:
        lo, hi = max(band[0], excited[0]), min(band[1], excited[1])
        if lo >= hi:
            raise MicrovibError(f"--band {band[0]:g} {band[1]:g} Hz lies outside the excitation's band "
                                f"({excited[0]:g}-{excited[1]:g} Hz): no excited line to fit")
        if (lo, hi) != tuple(band):
            typer.echo(f"note: fitting {lo:g}-{hi:g} Hz, the part of --band the excitation covers", err=True)
            band = (lo, hi)
    cutoff = LOW_BAND_FACTOR * MODE_MARGIN * float(np.max(normal_modes(loaded.simulator).frequencies_hz))
    record = low_band_record(time, u, y, cutoff_hz=cutoff) if cutoff < 0.2 * fs else None
    records = [record] if record is not None and np.all(np.isfinite(record.sigma)) else []
    from tqdm import tqdm
    with tqdm(desc="fitting", unit=" model evaluations", disable=None, leave=False) as bar:
        result = fit(design_rig, frf, sample_rate=fs, band=band, priors=priors, records=records,
                     excited=excited, progress=lambda n: bar.update(n - bar.n))
    if band is not None and result.lines == 0:
        raise MicrovibError(f"--band {band[0]:g} {band[1]:g} Hz holds no coherent line of the identified response: "
                            "nothing to fit there (give the band the excitation covered)")
    typer.echo(result.table())
    typer.echo(f"\nmisfit of the response over {result.lines} lines ({result.band_hz[0]:g}-{result.band_hz[1]:g} "
               f"Hz): design {result.misfit_design_pct:.3g} %, calibrated {result.misfit_pct:.3g} %; "
               f"{result.record_samples} samples of the record's low band (below {cutoff:.3g} Hz) fitted too")
    typer.echo(result.verdict())
    if result.indistinguishable:
        typer.echo(f"{len(result.indistinguishable)} combinations the data cannot tell apart (kept near the design); "
                   "the largest components of the five weakest:")
        for info, combo in result.indistinguishable[:5]:
            told = f"{info:.2g}" if info > 1e-6 else "~0"            # (a negative one is rounding)
            typer.echo(f"  information {told}: " + " ".join(f"{c:+.2f} {n}" for n, c in combo))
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


@app.command(short_help="One drive correction from a play, tone by tone or in time.")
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
            tolerance: float = typer.Option(0.1, "--tolerance", help="Say whether this play is within it [%]: each "
                                            "tone's amplitude, or each channel's RMS for a series, as campaign."),
            phase_tolerance: float = typer.Option(0.1, "--phase-tolerance",
                                                  help="Each tone's phase error to be within [deg]."),
            band: Optional[tuple[float, float]] = typer.Option(None, "--band", metavar="LO HI", help="Lines corrected LO HI [Hz] "
                                                               "(time series); when omitted, where the target has "
                                                               "content (all but 1e-8 of its energy) and the "
                                                               "response is known.")):
    """One drive correction, d_k+1 = d_k + B b H^+ (r - y_k), as campaign steps.

    H is learnt from this play and every earlier one that the drives'
    sidecars name (each drive iterate writes records the drive and
    measurement it came from), with the model's or --frf's response as the
    prior; b is each line's share from that response's uncertainty. The step
    is taken from the best of those plays: where the latest is worse, half a
    step from the best play's drive, with a note. Tone targets (tone tables, constant-speed wheels) are corrected tone by
    tone; time series and wheel run-ups line by line of the record's Fourier
    transform. Prints this play's error before the step (tones: the largest
    amplitude, phase and vector error over tones and channels; series: each
    channel's RMS error and TRAC, with the error spectrum in the sidecar),
    says when it is within --tolerance and --phase-tolerance (no further
    play needed), and records it in the new drive's sidecar; without the earlier
    plays' files, refuses a step whose error grew since the last one (the
    loop diverges, or stalls at the noise floor: within four times the
    measurement's noise), notes a step that gained less than a tenth, and
    refuses any drive beyond the limits.
    Without --frf the response is the model's, through the measuring chain
    its file declares.

    Example:

    \b
      microvib iterate --drive drive.csv --measured meas.csv --config calibrated.toml --out drive_2.csv
    """
    import numpy as np

    from ..files.model_file import load_model

    from ..files.rig_file import model_rig
    from ..files import check_outputs, compared_target, drive_columns, read_played, read_sidecar, sidecar, write_columns
    from ..loop.iteration import check_gain, check_rcond
    from ..loop.closed_loop import iterate_drive
    from ..planning.limits import check_drive_limits
    from ..disturbance.wheel import WheelModel, wheel_tone_table

    check_gain(gain)
    check_rcond(rcond)
    for name, value in (("tolerance", tolerance), ("phase_tolerance", phase_tolerance)):
        if not (np.isfinite(value) and value > 0):
            raise RequestError(name, f"must be positive, got {value!r}")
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
        from ..files import read_frf
        frf_data = read_frf(frf_file)
    previous_meta = drive_meta.get("iteration") or {}
    history = _earlier_plays(drive, model)
    step = iterate_drive(tgt, time, d, y, ramp=ramp, rig=model_rig(loaded), frf=frf_data, band=band, gain=gain,
                         rcond=rcond, previous_error=previous_meta.get("max_error_pct_before"), history=history,
                         tolerance=(tolerance, phase_tolerance))
    record, report = step.record, step.report
    if history:
        typer.echo(f"learnt the response from {len(history) + 1} plays (this one and the {len(history)} before it "
                   f"that the drives' sidecars name); stepped from play {record['stepped_from_play']}", err=True)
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


def _earlier_plays(drive: Path, model, limit: int = 16) -> list:
    """The plays before ``drive`` that its sidecar names, oldest first, as ``(time, drive, measured)``: each
    drive ``iterate`` writes records the drive and measurement it stepped from. The chain ends at a drive that
    ``iterate`` did not write, or whose files are gone or do not belong together."""
    from ..files import read_played, read_sidecar
    plays = []
    meta = read_sidecar(drive)
    while len(plays) < limit and meta.get("method") == "iterated":
        before, measured = Path(str(meta.get("drive", ""))), Path(str(meta.get("measured", "")))
        if not (before.is_file() and measured.is_file()):
            break
        try:
            plays.append(read_played(before, measured, model))
        except MicrovibError:
            break
        meta = read_sidecar(before)
    return plays[::-1]
