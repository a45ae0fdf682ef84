"""The command line's application, its shared options and helpers (``microvib --help``).

Every user error (:class:`~microvib.errors.MicrovibError`) is printed as one
line ``error: ...`` with exit status 2, never as a traceback.
"""

from __future__ import annotations

import functools
import signal
from pathlib import Path

import typer

from ..errors import MicrovibError, RequestError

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
app.add_typer(config_app, name="config", short_help="Inspect model files: config show.")
rig_app = typer.Typer(no_args_is_help=True, rich_markup_mode=None, help="The virtual test rig: play drives on a "
                                                                         "machine as built, measured like hardware.")
app.add_typer(rig_app, name="rig", short_help="The virtual rig: rig run, rig draw.")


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


TargetOption = typer.Option(None, "--target", dir_okay=False,
                            help="Target: tone table CSV (frequency_hz,Fx..Mz[,phase_Fx..phase_Mz]), time series "
                                 "CSV (time,Fx..Mz), wheel TOML, or (campaign, envelope) a random target: ASD "
                                 "breakpoints CSV (frequency_hz,Fx_asd..Mz_asd[,coherence_A_B,phase_A_B_deg]) or "
                                 ".npz (f, cpsd); the paper's Table 4 when omitted.")


def _load_target(path, model):
    from ..files import read_target
    return read_target(path, model.mount_point)


def _check_outputs(inputs: dict, out: Path) -> None:
    """Refuse ``--out`` (or its sidecar) when it is an input, an input's sidecar, or each other."""
    from ..files import check_outputs, sidecar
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


def _drive_inputs(drive: Path, config) -> dict:
    from ..files import sidecar
    return {"--drive": drive, "the sidecar of --drive": sidecar(drive), "--config": config}


def _write_sidecar(out: Path, meta: dict) -> None:
    """Write ``out``'s sidecar; if that fails, remove ``out`` too (a result without provenance is none)."""
    import contextlib
    import os

    from ..files import sidecar, write_json
    try:
        write_json(sidecar(out), meta)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(out)
        raise
