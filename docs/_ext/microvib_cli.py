"""The command line as a click command, for sphinx-click (the CLI reference is generated from the Typer app)."""

import typer

from microvib.cli import app

command = typer.main.get_command(app)
