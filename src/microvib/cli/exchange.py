"""``export``: microvib's records, responses and campaign folders as UFF 58 or the Rattlesnake netCDF layout."""

from __future__ import annotations

from pathlib import Path

import typer

from .app import app, user_errors


@app.command(short_help="A record, a response or a campaign as UFF 58 or netCDF (Rattlesnake's layout).")
@user_errors
def export(source: Path = typer.Argument(..., help="A record (drive, measured wrench, plate channels: CSV or .npy), "
                                                   "an frf.npz, or a campaign folder."),
           fmt: str = typer.Option(..., "--format", metavar="[uff|netcdf]",
                                   help="uff: UFF 58 (binary float64; pyuff, SDynPy and modal packages read it); "
                                        "netcdf: netCDF4 in the layout Rattlesnake writes and SDynPy's "
                                        "read_rattlesnake_output opens."),
           out: Path = typer.Option(..., "--out", help="The file to write; for a campaign folder, a new folder.")):
    """Export microvib's data to the field's exchange formats, channel by channel with units and directions.

    A record becomes one UFF 58 record per channel (or a netCDF4 stream with
    its channel table): the wrench Fx..Mz at node 1 in X+ .. RZ+ [N, N m], the
    drives f1..f6 (u1..u6) at nodes 101-106 [N or V], the plate's channels at
    nodes 201-204. An frf.npz becomes its 36 responses, the axes' coherences
    and the standard errors (UFF only). A campaign folder becomes a folder:
    excitation and play_K files (each drive with its measured wrench), frf.uff
    and export.json. Every command that reads a drive, a measurement or a
    response reads these files back by their extension (.uff, .unv, .nc,
    .nc4). Long records are written block by block.

    Example:

    \b
      microvib export c --format netcdf --out c_nc
      microvib export c/frf.npz --format uff --out frf.uff
    """
    from ..files.export import export as run

    run(source, fmt, out, progress=lambda m: typer.echo(m, err=True))
