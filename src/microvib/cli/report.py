"""``reproduce`` and ``bench``: the paper end to end, and the benchmarks."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from .app import (app, user_errors)


@app.command(short_help="The paper end to end: modes, Table 5, report.")
@user_errors
def reproduce(out: Path = typer.Option(Path("microvib-out"), "--out", file_okay=False,
                                       help="Folder for report.html, figures, CSV tables and summary.json.")):
    """Reproduce the paper end to end on the built-in model: modes, planning, simulation, engine, report.

    Example:

    \b
      microvib reproduce --out microvib-out
    """
    from ..report.reproduce import reproduce as run
    summary = run(out, progress=lambda msg: typer.echo(msg, err=True))
    t5 = summary["table5"]
    typer.echo(f"Table 3: microvib {', '.join(f'{f:.3f}' for f in summary['table3']['microvib_hz'])} Hz")
    typer.echo(f"Table 5: max difference: paper printed {t5['paper_printed_max_pct']:.2f} %, paper's method re-run "
               f"{t5['paper_method_rerun']['max_difference_pct']:.3g} %, exact in microvib "
               f"{t5['exact_microvib']['max_difference_pct']:.3g} %"
               + (f", exact in MuJoCo {t5['exact_mujoco']['max_difference_pct']:.3g} %" if t5["exact_mujoco"] else ""))
    typer.echo(f"report: {out / 'report.html'}")


@app.command(short_help="Measure speed and memory (figures, not tests).")
def bench(as_json: bool = typer.Option(False, "--json", help="Print a JSON object instead of text."),
          long_minutes: list[float] = typer.Option([1.0, 10.0], "--long-minutes",
                                                   help="Wheel run-up lengths to plan [min]; repeat the option "
                                                        "for several."),
          quick: bool = typer.Option(False, "--quick", help="Every size and duration x 0.01: checks that the "
                                                            "benchmark runs (seconds); the figures mean little.")):
    """Measure speed: inverse dynamics, planning, engine verification, long runs (about a minute).

    Example:

    \b
      microvib bench --quick
    """
    from ..bench import format_benchmarks, run_benchmarks
    result = run_benchmarks(progress=lambda msg: typer.echo(msg, err=True), long_minutes=tuple(long_minutes),
                            scale=0.01 if quick else 1.0)
    typer.echo(json.dumps(result, indent=2) if as_json else format_benchmarks(result))
