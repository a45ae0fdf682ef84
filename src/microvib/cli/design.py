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
                                                   help="Tone table CSV, wheel TOML or random target (ASD "
                                                        "breakpoints CSV or .npz) whose content and margin to "
                                                        "show; none when omitted."),
             band: tuple[float, float] = typer.Option((1.0, 2000.0), "--band", metavar="LO HI",
                                                      help="Frequencies LO HI [Hz], log-spaced."),
             points: int = typer.Option(200, "--points", help="Frequencies in the band."),
             plot: Optional[Path] = typer.Option(None, "--plot", dir_okay=False, help="PNG of the envelope, "
                                                 "log-log, one panel per axis, the binding limit shaded."),
             sample_rate: float = typer.Option(20_000.0, "--sample-rate", help="The target's plan: sample rate "
                                                                              "[Hz]."),
             duration: float = typer.Option(1.0, "--duration", help="The target's plan: length, ramps included [s]."),
             ramp: float = typer.Option(0.1, "--ramp", help="The target's plan: raised-cosine ramp [s]."),
             crest: float = typer.Option(3.0, "--crest", help="A random target's crest factor: its peaks are this "
                                                              "many times its RMS."),
             resolution: float = typer.Option(1.0, "--resolution", help="A random target's line spacing from its "
                                                                        "breakpoints [Hz].")):
    """The performance envelope: for each axis alone (Fx .. Mz, the others zero) and each frequency, the
    largest sinusoidal amplitude of the base wrench within every limit of the model file (max_force,
    max_stroke, and with [actuators] max_current and max_voltage), and which limit binds.

    It is the steady state of the small-motion response, exact to the order of the motion. With --target,
    the target's lines are drawn over it and its margin is told: the factor by which the whole target could
    grow before plan refuses it, from the target's exact plan (--duration, --ramp), with the limit, leg and
    frequency that decide it. Near the stroke-bound low end a finite plan's ramps excite slow motion on top
    of the steady one, so there the plan's margin is smaller than the envelope alone suggests.

    A random target (a spectral density) is told whether it fits: each limit's margin in dB of ASD, from the
    legs' RMS force, stroke, current and voltage for its spectral matrix, times --crest, with the leg and the
    line that contributes most; its lines are drawn as the sine of the same power in each line.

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
    random = None
    if target is not None:
        from ..disturbance.spectral_target import SpectralTarget
        from ..files import read_target
        tgt = read_target(target, model.mount_point, resolution=resolution)
        if isinstance(tgt, SpectralTarget):
            from ..planning.random_drive import random_demand
            random = random_demand(model, tgt.frequencies, tgt.cpsd, crest=crest)
            amplitude = np.sqrt(2 * tgt.asd * tgt.resolution)
            content = [(float(f), CHANNELS[c], float(amplitude[k, c]), "random")
                       for k, f in enumerate(tgt.frequencies) for c in range(6) if amplitude[k, c] > 0]
        else:
            content = target_content(tgt)
            typer.echo(f"planning the target ({duration:g} s at {sample_rate:g} Hz) for its margin ...", err=True)
            margin = target_margin(model, tgt, sample_rate=sample_rate, duration=duration, ramp=ramp)
    write_envelope(out, env)
    if plot is not None:
        from ..report.envelope_plot import envelope_figure
        from ..report.plots import png_bytes
        figure = envelope_figure(env, content, margin, title=f"envelope of {Path(loaded.source).name}")
        write_bytes(plot, png_bytes(figure))
    typer.echo(f"Envelope of {loaded.source}, {lo:g}-{hi:g} Hz; limits: "
               + ", ".join(f"{k} {v:g} {dict(force='N', stroke='m', current='A', voltage='V')[k]}"
                           for k, v in limits.items()))
    for c, name in enumerate(CHANNELS):
        amp = env.amplitude[:, c]
        k = int(np.argmin(amp))
        runs = "; ".join(f"{lim} {a:.4g}-{b:.4g} Hz" for lim, a, b in env.regions(c))
        typer.echo(f"  {name}: smallest {amp[k]:.4g} {UNITS[c]} at {env.frequency_hz[k]:.4g} Hz  ({runs})")
    if random is not None:
        units = dict(force="N", stroke="m", current="A", voltage="V")
        for name, m in random.margin.items():
            leg = int(np.argmin(m))
            typer.echo(f"random target, {name}: peak {random.peak[name][leg]:.4g} {units[name]} on leg {leg + 1} "
                       f"({crest:g} x RMS {random.rms[name][leg]:.4g}), margin {10 * np.log10(m[leg]):+.1f} dB")
        name, leg, line, m = random.binding
        if name is not None:
            typer.echo(f"the random target {'fits' if m >= 1 else 'does not fit'}: {name} binds on leg {leg + 1}, "
                       f"margin {10 * np.log10(m):+.1f} dB of ASD (the line at {line:g} Hz contributes most)")
    elif target is not None:
        line = closest_line(env, content)
        if line is not None:
            f, axis, a, cap, ratio = line
            typer.echo(f"target line nearest the envelope: {axis} {a:.4g} at {f:.4g} Hz, envelope {cap:.4g} "
                       f"({ratio:.3g} times the line)")
        typer.echo(margin.describe())
    typer.echo(f"wrote {out}" + (f" and {plot}" if plot is not None else ""))


@app.command(short_help="Many machines, drawn from tolerances or swept, each evaluated, on Dask.")
@user_errors
def study(out: Path = typer.Option(..., "--out", file_okay=False, help="Study folder: results.csv, report.html, "
                                                                       "study.json (new, empty, or this study's)."),
          config: Optional[Path] = typer.Option(None, "--config", dir_okay=False,
                                                help="The design's model file; the paper's simulator when omitted."),
          tolerances: Optional[Path] = typer.Option(None, "--tolerances", dir_okay=False,
                                                    help="Tolerance file: the machines are rig draw's seeds 0 .. N-1."),
          samples: Optional[int] = typer.Option(None, "--samples", help="N, the machines drawn from --tolerances."),
          sweep: list[str] = typer.Option([], "--sweep", metavar="KEY=LO:HI:N",
                                          help="Sweep a design key (geometry.height=0.2:0.24:5); repeat for a grid."),
          target: Optional[Path] = TargetOption,
          evaluate: str = typer.Option("open-loop", "--evaluate", metavar="[open-loop|campaign|modes|envelope]",
                                       help="What each machine gives: the design's plan played open loop "
                                            "(compare's figures), a campaign (plays, final error), its modes or "
                                            "its envelope."),
          scheduler: Optional[str] = typer.Option(None, "--scheduler", metavar="ADDRESS",
                                                  help="A Dask scheduler (tcp://host:8786); a local cluster when "
                                                       "omitted."),
          workers: Optional[int] = typer.Option(None, "--workers", help="The local cluster's worker processes "
                                                "(one per core when omitted, where the study pays for their "
                                                "start: the first machine, timed here, says); 0 evaluates here, "
                                                "without Dask."),
          budget: list[str] = typer.Option([], "--budget", metavar="FIGURE<=VALUE",
                                           help="A budget the report counts machines within "
                                                "(max_difference_pct<=0.5, plays<=3); repeat for several."),
          sample_rate: float = typer.Option(20_000.0, "--sample-rate", help="The drive's sample rate [Hz]."),
          duration: float = typer.Option(1.0, "--duration", help="The open-loop drive's length, ramps included "
                                                                  "[s] (as plan's)."),
          ramp: float = typer.Option(0.1, "--ramp", help="The open-loop drive's ramp [s]."),
          iterations: int = typer.Option(5, "--iterations", help="Campaign: plays at most."),
          tolerance: float = typer.Option(0.1, "--tolerance", help="Campaign: the amplitude (tones) or RMS (series) "
                                                                   "error to reach [%]."),
          band: tuple[float, float] = typer.Option((1.0, 2000.0), "--band", metavar="LO HI",
                                                   help="Envelope: frequencies LO HI [Hz]."),
          points: int = typer.Option(200, "--points", help="Envelope: frequencies in the band.")):
    """A study: many machines, each evaluated, on Dask; how precisely the machine must be built.

    The machines are drawn from a tolerance file (rig draw's seeds 0 .. N-1) or swept over design keys (a
    grid). Each is evaluated as the commands would by hand: open-loop (the design's drive, written to
    OUT/drive.csv as plan writes it, played as rig run plays it, compared as compare --json compares it),
    campaign, modes or envelope. Each machine's row goes into OUT/results.csv as it finishes; a rerun of the
    same command goes on from there, and a machine whose worker died is run again. At the end the table is
    written in the machines' order (the same bytes for any number of workers) and OUT/report.html shows each
    figure's distribution (P50/P95/P99), the fraction within each --budget, the tolerances ranked by how
    much they drive each figure, and the figures against swept keys.

    Examples:

    \b
      microvib study --tolerances src/microvib/data/example_tolerances.toml --samples 200 \\
          --budget "max_difference_pct<=5" --out study
      microvib study --sweep legs.stiffness=1.2e4:2.0e4:9 --evaluate modes --out sweep
    """
    from ..loop.results import LoopSettings
    from ..study import run

    if evaluate == "campaign":
        import math
        if not (tolerance > 0 and math.isfinite(tolerance)):
            raise MicrovibError(f"--tolerance must be positive, got {tolerance!r}")
    settings = LoopSettings(sample_rate=sample_rate, iterations=iterations, tolerance_pct=tolerance,
                            excitation_band=(2.0, min(1000.0, 0.2 * sample_rate)))
    try:
        table = run(out, config=config, tolerances=tolerances, samples=samples, sweep=sweep, target=target,
                    evaluate_as=evaluate, scheduler=scheduler, workers=workers, budgets=budget,
                    sample_rate=sample_rate, duration=duration, ramp=ramp, settings=settings, band=band,
                    points=points)
    except KeyboardInterrupt:
        raise
    evaluated = table.attrs["evaluated"]
    failed = int(table["error"].notna().sum())
    typer.echo(f"{len(table)} machines ({evaluated} evaluated now, {len(table) - evaluated} kept from before) in "
               f"{table.attrs['wall_s']:.1f} s" + (f"; {failed} could not be evaluated (see the error column)"
                                                   if failed else ""))
    parts = table.attrs["parts_s"]
    typer.echo(f"  where the time went: preparing {parts['prepare_s']:.1f} s (the design, the machines, the shared "
               f"plan), starting the cluster {parts['cluster_start_s']:.1f} s, the machines "
               f"{parts['machines_s']:.1f} s, the table and report {parts['report_s']:.1f} s; "
               f"evaluated {table.attrs['workers']}")
    from ..study.summary import distribution, numeric
    from ..study.evaluate import figure_names
    for name in figure_names(evaluate, "tones" if "max_difference_pct" in table else "series"):
        if name in table:
            d = distribution(numeric(table, name))
            if d.get("count"):
                typer.echo(f"  {name}: P50 {d['p50']:.4g}, P95 {d['p95']:.4g}, P99 {d['p99']:.4g}")
    typer.echo(f"wrote {Path(out) / 'results.csv'} and {Path(out) / 'report.html'}")
