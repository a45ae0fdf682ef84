"""Command line: a thin layer over the library (``microvib --help``).

Every user error (:class:`~microvib.errors.MicrovibError`) is printed as one
line ``error: ...`` with exit status 2, never as a traceback.
"""

from __future__ import annotations

import functools
import json
from pathlib import Path
from typing import Optional

import typer

from .errors import MicrovibError

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="Model and plan the drive of a Gough-Stewart micro-vibration simulator.")
config_app = typer.Typer(no_args_is_help=True, help="Inspect model files.")
app.add_typer(config_app, name="config")

ConfigOption = typer.Option(None, "--config", help="Model file (TOML); the paper's simulator when omitted.",
                            dir_okay=False)


def user_errors(func):
    """Turn :class:`MicrovibError` into a one-line message and exit status 2."""
    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        try:
            return func(*args, **kwargs)
        except MicrovibError as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(2) from None
    return wrapper


@config_app.command("show")
@user_errors
def config_show(config: Optional[Path] = ConfigOption):
    """Print the effective model with units."""
    from .config import describe, load_model
    typer.echo(describe(load_model(config)))


def _modes_table(freqs, names, reference_rows) -> str:
    head = "mode        " + "".join(f"{f'f{i + 1}':>9}" for i in range(6))
    lines = [head, "name        " + "".join(f"{n:>9}" for n in names)]
    lines.append("microvib    " + "".join(f"{f:9.3f}" for f in freqs))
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
    typer.echo(_modes_table(result.frequencies_hz, result.mode_names, refs))
    typer.echo("\nMode shapes (columns; rows x [m], y [m], z [m], gamma, beta, alpha [rad]; largest entry 1):")
    with np.printoptions(precision=3, suppress=True, floatmode="fixed"):
        typer.echo(str(result.mode_shapes))


def main():  # pragma: no cover
    app()
