"""``config show``, ``modes`` and ``frf``: the model, its normal modes and its frequency response."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer

from ..errors import MicrovibError
from .app import (ConfigOption, app, config_app, user_errors)


@config_app.command("show", short_help="Print the effective model with units (a loadable model file).")
@user_errors
def config_show(config: Optional[Path] = ConfigOption):
    """Print the effective model with units.

    Example:

    \b
      microvib config show --config src/microvib/data/example_rig.toml
    """
    from ..files.model_file import describe, load_model
    typer.echo(describe(load_model(config)))


def _modes_table(freqs, names, reference_rows, label="microvib") -> str:
    head = "mode        " + "".join(f"{f'f{i + 1}':>9}" for i in range(6))
    lines = [head, "name        " + "".join(f"{n:>9}" for n in names)]
    lines.append(f"{label:<12}" + "".join(f"{f:9.3f}" for f in freqs))
    for label, ref in reference_rows:
        lines.append(f"{label:<12}" + "".join(f"{f:9.2f}" for f in ref))
        lines.append(f"{'  diff %':<12}" + "".join(f"{100 * (a - b) / b:9.2f}" for a, b in zip(freqs, ref)))
    return "\n".join(lines)


@app.command(short_help="Natural frequencies and mode shapes (the paper's Table 3).")
@user_errors
def modes(config: Optional[Path] = ConfigOption,
          engine: str = typer.Option("microvib", "--engine", metavar="[microvib|mujoco]", help="'microvib' (our model) or 'mujoco'."),
          as_json: bool = typer.Option(False, "--json", help="Print a JSON object instead of a table.")):
    """Natural frequencies and mode shapes (paper Table 3, eq. 74).

    Example:

    \b
      microvib modes --engine mujoco
    """
    import numpy as np

    from ..files.model_file import load_model
    from ..mechanics.modes import PAPER_NASTRAN_HZ, PAPER_THEORETICAL_HZ, normal_modes

    loaded = load_model(config)
    if engine == "microvib":
        result = normal_modes(loaded.simulator)
    elif engine == "mujoco":
        from ..machine.engine import engine_modes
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

@app.command(short_help="The model's linear 6x6 frequency response (drive to wrench).")
@user_errors
def frf(config: Optional[Path] = ConfigOption,
        freq: list[float] = typer.Option([50.0, 100.0, 200.0, 250.0], "--freq",
                                         help="Frequency [Hz]; repeat the option for several (--freq 50 --freq 100)."),
        out: Optional[Path] = typer.Option(None, "--out", dir_okay=False,
                                           help="CSV of the complex 6x6 responses (re/im per entry).")):
    """Linear 6x6 frequency response from the drive to the base wrench [N, N m].

    The drive is leg forces [N], or with [actuators] the amplifier commands
    [V] (the back-EMF of voltage amplifiers included).

    Example:

    \b
      microvib frf --freq 50 --freq 250 --out frf.csv
    """
    import numpy as np

    from ..files.model_file import load_model
    from ..files import atomic_output
    from ..mechanics.small_motion import drive_response
    from ..disturbance.targets import CHANNELS

    from ..files import check_outputs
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
