"""``microvib wheel``: a wheel's model fitted from its force-table records, and records drawn from a model."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from ..errors import MicrovibError
from .app import app, user_errors

wheel_app = typer.Typer(no_args_is_help=True, rich_markup_mode=None,
                        help="A reaction wheel from its measurements: wheel fit, wheel record, wheel check, wheel psd.")
app.add_typer(wheel_app, name="wheel", short_help="A wheel from its records: fit, record, check, psd.")


def _vector(text: str, option: str):
    import numpy as np
    try:
        v = np.array([float(x) for x in text.split(",")])
    except ValueError:
        raise MicrovibError(f"{option} must be three numbers x,y,z, got {text!r}") from None
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise MicrovibError(f"{option} must be three finite numbers x,y,z, got {text!r}")
    return v


@wheel_app.command("fit", short_help="Fit harmonics, modes and floor to a wheel's records; write a wheel file.")
@user_errors
def fit(records: list[Path] = typer.Argument(..., help="Record CSVs (time,Fx,Fy,Fz,Mx,My[,Mz] with a stated "
                                                       "speed, a speed_rpm column or a tacho column)."),
        out: Path = typer.Option(..., "--out", dir_okay=False, help="Wheel TOML to write (harmonics, modes, floor)."),
        report: Optional[Path] = typer.Option(None, "--report", file_okay=False,
                                              help="Folder for the report: index.html and fit.json."),
        spin_axis: str = typer.Option("0,0,1", "--spin-axis", help="The spin axis in the table's frame, x,y,z."),
        centre: str = typer.Option("0,0,0.05", "--centre", help="The wheel's centre in the table's frame, x,y,z [m] "
                                                                 "(the default is where wheel record puts it)."),
        band: Optional[tuple[float, float]] = typer.Option(None, "--band", metavar="LO HI",
                                                           help="Frequencies fitted [Hz]; by default from half "
                                                                "the lowest fundamental to 0.4 of the sample rate."),
        speed_step: Optional[float] = typer.Option(None, "--speed-step", help="A run's speed segments [rpm]; its "
                                                                             "span over 20 by default."),
        axis: str = typer.Option("0,0,1", "--axis", help="The written wheel's spin axis on the simulator, in {B}."),
        position: str = typer.Option("0,0,0.2478", "--position", help="The written wheel's centre in {B} [m] "
                                                                      "(default: the default model's platform "
                                                                      "centroid).")):
    """Fit a wheel's disturbance model to its records: harmonic numbers found from the data (non-integer ones
    included), each harmonic's coefficient C with its standard error, the wheel's modes (forward and backward
    whirl of the rocking mode, axial and radial modes) and the broadband floor. The wheel file written is read
    by every command that takes a wheel (plan, campaign, envelope --target, ...), at any speed inside the
    measured range; a speed outside it is refused.

    Example:

    \b
      microvib wheel record --out recs --speeds 600 3000 --count 20
      microvib wheel fit recs/*.csv --centre 0,0,0.05 --out wheel.toml --report fit
    """
    import numpy as np

    from ..disturbance.wheel_fit import fit_wheel
    from ..files import check_outputs, write_json, write_text
    from ..files.wheel_file import wheel_toml
    from ..files.wheel_records import read_records

    check_outputs({f"record {k + 1}": p for k, p in enumerate(records)}, {"--out": out})
    axis_table, centre_table = _vector(spin_axis, "--spin-axis"), _vector(centre, "--centre")
    if np.linalg.norm(axis_table) == 0:
        raise MicrovibError("--spin-axis must not be zero")
    if band is not None and not 0 < band[0] < band[1]:
        raise MicrovibError(f"--band must be 0 < LO < HI, got {band[0]:g} {band[1]:g}")
    typer.echo(f"reading {len(records)} record{'s' if len(records) != 1 else ''} ...", err=True)
    recs = read_records(records)
    result = fit_wheel(recs, axis=axis_table, centre=centre_table, band=band,
                       speed_step_hz=None if speed_step is None else speed_step / 60,
                       progress=lambda msg: typer.echo(msg, err=True))
    if not result.harmonics:
        raise MicrovibError("no harmonic stands out of the floor in these records: there is no wheel model to write")
    model = result.model(axis=_vector(axis, "--axis"), position=_vector(position, "--position"))
    comments = [f"fitted by microvib wheel fit from {len(result.sources)} records, "
                f"{60 * result.speeds_hz.min():.0f}-{60 * result.speeds_hz.max():.0f} rpm",
                "speed_rpm may be set to any speed in measured_speed_rpm; axis and position place it on the simulator"]
    write_text(out, wheel_toml(model, name=f"fitted from {Path(records[0]).parent}", comments=comments))
    units = {c: "kg m^2" if c.endswith("moment") else "kg m" for c in result.channels}
    typer.echo(f"{'h':>9} {'confidence':>10}  " + "  ".join(f"{c + ' C [' + units[c] + '] (SNR)':>30}"
                                                              for c in result.channels))
    for h in result.harmonics:
        cells = [f"{h.coefficient[c]:>10.4g} ±{h.coefficient_sigma[c]:<8.2g} ({h.snr[c]:>6.3g})" if c in h.coefficient
                 else f"{'-':>30}" for c in result.channels]
        typer.echo(f"{h.order:>9.4f} {h.confidence:>10.2f}  " + "  ".join(cells))
    for m, sd in zip(result.modes, result.mode_fit.sigma):
        shares = ", ".join(f"{c} {g:.3g}" for c, g in m.gains.items())
        typer.echo(f"mode {m.kind} ({m.transmission}): f0 {m.frequency:.5g} ± {sd['frequency']:.2g} Hz, gyroscopic "
                   f"{m.gyroscopic:.4g} ± {sd['gyroscopic']:.2g}, damping {m.damping:.4g} ± {sd['damping']:.2g}, "
                   f"share {shares}")
    for c in result.channels:
        measured, modelled = result.band_rms(c)
        err = 100 * (modelled / measured - 1)
        typer.echo(f"band RMS {c}: model within {np.max(np.abs(err)):.3g} % of the measured at every speed")
    for note in result.findings:
        typer.echo(f"note: {note}")
    if report is not None:
        from ..report.wheel_report import summary, wheel_fit_report
        write_text(report / "index.html", wheel_fit_report(result))
        write_json(report / "fit.json", summary(result))
    typer.echo(f"wrote {out}" + (f" and {report}/index.html" if report is not None else "")
               + f" ({result.seconds:.1f} s)")


@wheel_app.command("record", short_help="Write the records a force table would measure under a wheel model.")
@user_errors
def record(out: Path = typer.Option(..., "--out", file_okay=False, help="Folder for the records (CSV)."),
           wheel: Optional[Path] = typer.Option(None, "--wheel", dir_okay=False,
                                                help="Wheel TOML (its modes and floor included); the shipped "
                                                     "demonstration wheel when omitted."),
           speeds: tuple[float, float] = typer.Option((600.0, 3000.0), "--speeds", metavar="LO HI",
                                                      help="Speed range [rpm]."),
           count: int = typer.Option(20, "--count", help="Constant-speed records, evenly spaced (0: one run-up)."),
           duration: float = typer.Option(10.0, "--duration", help="Each record's length [s]."),
           rate: float = typer.Option(5000.0, "--rate", help="Sample rate [Hz]."),
           centre: str = typer.Option("0,0,0.05", "--centre", help="The wheel's centre in the table's frame [m]."),
           seed: int = typer.Option(0, "--seed", help="Seed of the floor's noise and the records' start angles."),
           no_axial_moment: bool = typer.Option(False, "--no-axial-moment", help="Five channels: leave Mz out.")):
    """Records of a wheel on a hard-mounted force table (spin axis z): the wheel model's harmonics with its
    modes' amplification, plus its broadband floor as Gaussian noise. A ladder of constant speeds (a
    '# speed_rpm' header each), or with --count 0 one run-up with a tacho column. For checking the fit on a
    wheel whose truth is known."""
    from dataclasses import replace

    import numpy as np

    from ..disturbance.wheel_synthesis import measure, tachometer
    from ..files.wheel_file import demonstration_wheel_path, load_wheel
    from ..files.wheel_records import write_record

    if count < 0 or duration <= 0 or rate <= 0 or not 0 < speeds[0] <= speeds[1]:
        raise MicrovibError("need --count >= 0, --duration > 0, --rate > 0 and 0 < LO <= HI in --speeds")
    model = load_wheel(wheel or demonstration_wheel_path(), np.zeros(3))
    model = replace(model, axis=np.array([0.0, 0.0, 1.0]), position=_vector(centre, "--centre"), speed_range=None)
    top = max(model.channels[c].orders.max(initial=0) for c in model.channels) * speeds[1] / 60
    if top > 0.45 * rate:
        raise MicrovibError(f"the highest harmonic reaches {top:.4g} Hz at {speeds[1]:g} rpm, above 0.45 of "
                            f"--rate {rate:g} Hz: raise --rate")
    rng = np.random.default_rng(seed)
    if count == 0:
        t, w, sp, ang = measure(model, duration=duration, rate=rate, rng=rng, run_up=speeds)
        write_record(out / "run_up.csv", t, w, tacho=tachometer(ang), axial_moment=not no_axial_moment)
        typer.echo(f"wrote {out / 'run_up.csv'} ({speeds[0]:g}-{speeds[1]:g} rpm, {duration:g} s, tacho)")
        return
    for rpm in np.linspace(speeds[0], speeds[1], count):
        t, w, _, _ = measure(model, duration=duration, rate=rate, rng=rng, speed_rpm=float(rpm))
        write_record(out / f"speed_{rpm:07.1f}rpm.csv", t, w, speed_rpm=float(rpm), axial_moment=not no_axial_moment)
    typer.echo(f"wrote {count} records to {out} ({speeds[0]:g}-{speeds[1]:g} rpm, {duration:g} s each at {rate:g} Hz)")


@wheel_app.command("check", short_help="A fitted wheel, or a simulator's measurement, against a held-out record.")
@user_errors
def check(record_file: Path = typer.Argument(..., dir_okay=False, help="A constant-speed record the fit did not see."),
          wheel: Path = typer.Option(..., "--wheel", dir_okay=False, help="The fitted wheel TOML."),
          measured: Optional[Path] = typer.Option(None, "--measured", dir_okay=False,
                                                  help="A simulator's measured wrench (time,Fx..Mz in {B} about the "
                                                       "mount point, e.g. a campaign's measured_K.csv) played for "
                                                       "the wheel at the record's speed."),
          window: Optional[tuple[float, float]] = typer.Option(None, "--window", metavar="T0 T1",
                                                               help="Steady part of --measured [s]; its middle "
                                                                    "80 % by default."),
          spin_axis: str = typer.Option("0,0,1", "--spin-axis", help="The spin axis in the table's frame, x,y,z."),
          centre: str = typer.Option("0,0,0.05", "--centre", help="The wheel's centre in the table's frame [m] (the "
                                                                   "default is where wheel record puts it)."),
          config: Optional[Path] = typer.Option(None, "--config", dir_okay=False,
                                                help="Model file whose mount point the wheel is placed about; the "
                                                     "paper's simulator when omitted."),
          min_snr: float = typer.Option(10.0, "--min-snr", help="Compare tones standing this many of the record's "
                                                                "standard errors out.")):
    """Tone by tone, the record's amplitude (with its own standard error) against the fitted model's at the
    record's speed, or with --measured against what the simulator measured when it played the wheel there (the
    record carried onto the simulator where the wheel file places the wheel). Amplitudes only: the record's
    start angle is unknown."""
    import numpy as np

    from ..disturbance.wheel_check import check_model, check_simulator
    from ..files.model_file import load_model
    from ..files.series import read_wrench
    from ..files.wheel_file import load_wheel
    from ..files.wheel_records import read_record

    rec = read_record(record_file)
    if not rec.steady:
        raise MicrovibError(f"{record_file}: a check needs a constant-speed record")
    mount = load_model(config).simulator.mount_point
    model = load_wheel(wheel, mount)
    axis_t, centre_t = _vector(spin_axis, "--spin-axis"), _vector(centre, "--centre")
    try:
        if measured is None:
            result, what = check_model(rec, model, spin_axis=axis_t, centre=centre_t), "model"
        else:
            t, w = read_wrench(measured)
            span = window or (t[0] + 0.1 * (t[-1] - t[0]), t[-1] - 0.1 * (t[-1] - t[0]))
            result = check_simulator(rec, model, t, w, spin_axis=axis_t, centre=centre_t, window=span)
            what = "simulator"
    except ValueError as exc:
        raise MicrovibError(f"{wheel}: {exc}") from None
    rows = result.rows(min_snr)
    names = ("Fx", "Fy", "Fz", "Mx", "My", "Mz")
    typer.echo(f"{'f [Hz]':>9} {'axis':>4} {'record':>11} {'sigma %':>8} {what:>11} {'error %':>8}")
    for f, c, a, s, o, e in rows:
        typer.echo(f"{f:>9.4g} {names[c]:>4} {a:>11.4g} {100 * s / a:>8.3g} {o:>11.4g} {e:>+8.3f}")
    if not rows:
        raise MicrovibError(f"no tone of the record stands {min_snr:g} standard errors out")
    worst = max(rows, key=lambda r: abs(r[5]))
    typer.echo(f"largest |error| {abs(worst[5]):.3g} % ({worst[0]:.4g} Hz {names[worst[1]]}, where the record's own "
               f"sigma is {100 * worst[3] / worst[2]:.2g} %) over {len(rows)} tone-axes")


@wheel_app.command("psd", short_help="A wheel's speed-averaged spectrum as a random target (.npz).")
@user_errors
def psd(wheel: Path = typer.Argument(..., dir_okay=False, help="The wheel file (TOML)."),
        out: Path = typer.Option(..., "--out", dir_okay=False, help="The random target to write (.npz of f, cpsd)."),
        speeds: tuple[float, float] = typer.Option(..., "--speeds", metavar="LO HI",
                                                   help="The speed range, uniformly distributed [rpm]."),
        resolution: float = typer.Option(1.0, "--resolution", help="The lines' spacing [Hz]."),
        band: tuple[float, float] = typer.Option((1.0, 1000.0), "--band", metavar="LO HI", help="[Hz]"),
        no_floor: bool = typer.Option(False, "--no-floor", help="The harmonics alone, without the broadband "
                                                                "floor."),
        config: Optional[Path] = typer.Option(None, "--config", dir_okay=False,
                                              help="The model whose mount point the moments are taken about.")):
    """The base wrench's spectral matrix of a wheel whose speed is uniformly distributed between two speeds:
    each harmonic's power spread over the band it sweeps, the channels of one harmonic coherent, its modes'
    amplification included, and the broadband floor averaged over the speeds; written as the .npz that
    `campaign --target` and `envelope --target` read.

    Example:

    \b
      microvib wheel psd src/microvib/data/ithaco_e_wheel.toml --speeds 1000 3000 --out wheel_psd.npz
    """
    import numpy as np

    from ..disturbance.wheel_psd import wheel_spectral_target
    from ..files import check_outputs
    from ..files.model_file import load_model
    from ..files.spectral_target_file import write_spectral_target
    from ..files.wheel_file import load_wheel

    if out.suffix.lower() != ".npz":
        raise MicrovibError(f"--out must end in .npz (a random target's matrix), got {out}")
    check_outputs({"WHEEL": wheel, "--config": config}, {"--out": out})
    model = load_model(config).simulator
    w = load_wheel(wheel, model.mount_point)
    target = wheel_spectral_target(w, speeds, resolution=resolution, band=band, floor=not no_floor)
    write_spectral_target(out, target)
    rms = target.rms
    typer.echo(f"{target.frequencies.size} lines {target.band[0]:g}-{target.band[1]:g} Hz; RMS "
               + ", ".join(f"{c} {v:.3g}" for c, v in zip(("Fx", "Fy", "Fz", "Mx", "My", "Mz"), rms))
               + f"; wrote {out}")
    if not np.any(rms > 0):
        typer.echo("the wheel has no content in the band at these speeds", err=True)
