"""Design questions: ``envelope`` (what the machine can make) and ``study`` (how precisely it must be built)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from ..errors import MicrovibError
from .app import ConfigOption, TargetOption, _load_target, app, user_errors


@app.command(short_help="The largest wrench each axis can make against frequency, and a target's margin.")
@user_errors
def envelope(out: Path = typer.Option(..., "--out", dir_okay=False,
                                      help="CSV to write: frequency_hz,Fx..Mz [Hz, N, N m], limit_Fx..limit_Mz."),
             config: Optional[Path] = ConfigOption,
             target: Optional[Path] = typer.Option(None, "--target", dir_okay=False,
                                                   help="Tone table CSV or wheel TOML whose content and margin to "
                                                        "show; none when omitted."),
             band: tuple[float, float] = typer.Option((1.0, 2000.0), "--band", metavar="LO HI",
                                                      help="Frequencies LO HI [Hz], log-spaced."),
             points: int = typer.Option(200, "--points", help="Frequencies in the band."),
             plot: Optional[Path] = typer.Option(None, "--plot", dir_okay=False, help="PNG of the envelope, "
                                                 "log-log, one panel per axis, the binding limit shaded."),
             sample_rate: float = typer.Option(20_000.0, "--sample-rate", help="The target's plan: sample rate "
                                                                              "[Hz]."),
             duration: float = typer.Option(1.0, "--duration", help="The target's plan: length, ramps included [s]."),
             ramp: float = typer.Option(0.1, "--ramp", help="The target's plan: raised-cosine ramp [s].")):
    """The performance envelope: for each axis alone (Fx .. Mz, the others zero) and each frequency, the
    largest sinusoidal amplitude of the base wrench within every limit of the model file (max_force,
    max_stroke, and with [actuators] max_current and max_voltage), and which limit binds.

    It is the steady state of the small-motion response, exact to the order of the motion. With --target,
    the target's lines are drawn over it and its margin is told: the factor by which the whole target could
    grow before plan refuses it, from the target's exact plan (--duration, --ramp), with the limit, leg and
    frequency that decide it. Near the stroke-bound low end a finite plan's ramps excite slow motion on top
    of the steady one, so there the plan's margin is smaller than the envelope alone suggests.

    Example:

    \b
      microvib envelope --config src/microvib/data/example_coils.toml \\
          --target src/microvib/data/table4_tones.csv --out env.csv --plot env.png
    """
    import numpy as np

    from ..files import check_outputs, write_bytes, write_envelope
    from ..files.model_file import load_model
    from ..planning.envelope import closest_line, envelope as envelope_of, limit_values, target_content, \
        target_margin
    from ..disturbance.targets import CHANNELS, UNITS

    check_outputs({"--config": config, "--target": target}, {"--out": out, "--plot": plot})
    lo, hi = band
    if not (np.isfinite(lo) and np.isfinite(hi) and 0 < lo < hi):
        raise MicrovibError(f"--band must be 0 < LO < HI, got {lo:g} {hi:g}")
    if points < 2:
        raise MicrovibError(f"--points must be at least 2, got {points}")
    loaded = load_model(config)
    model = loaded.simulator
    limits = limit_values(model)
    if not limits:
        raise MicrovibError(f"{loaded.source} sets no limit (legs.max_force, legs.max_stroke, "
                            "actuators.max_current, actuators.max_voltage): there is no envelope to draw")
    env = envelope_of(model, np.geomspace(lo, hi, points))
    content = margin = None
    if target is not None:
        tgt = _load_target(target, model)
        content = target_content(tgt)
        typer.echo(f"planning the target ({duration:g} s at {sample_rate:g} Hz) for its margin ...", err=True)
        margin = target_margin(model, tgt, sample_rate=sample_rate, duration=duration, ramp=ramp)
    write_envelope(out, env)
    if plot is not None:
        from ..report.envelope_plot import envelope_figure
        from ..report.plots import png_bytes
        write_bytes(plot, png_bytes(envelope_figure(env, content, margin, title=f"envelope of {Path(loaded.source).name}")))
    typer.echo(f"Envelope of {loaded.source}, {lo:g}-{hi:g} Hz; limits: "
               + ", ".join(f"{k} {v:g} {dict(force='N', stroke='m', current='A', voltage='V')[k]}"
                           for k, v in limits.items()))
    for c, name in enumerate(CHANNELS):
        amp = env.amplitude[:, c]
        k = int(np.argmin(amp))
        runs = "; ".join(f"{lim} {a:.4g}-{b:.4g} Hz" for lim, a, b in env.regions(c))
        typer.echo(f"  {name}: smallest {amp[k]:.4g} {UNITS[c]} at {env.frequency_hz[k]:.4g} Hz  ({runs})")
    if target is not None:
        line = closest_line(env, content)
        if line is not None:
            f, axis, a, cap, ratio = line
            typer.echo(f"target line nearest the envelope: {axis} {a:.4g} at {f:.4g} Hz, envelope {cap:.4g} "
                       f"({ratio:.3g} times the line)")
        typer.echo(margin.describe())
    typer.echo(f"wrote {out}" + (f" and {plot}" if plot is not None else ""))
