"""Command line: a thin layer over the library (``microvib --help``).

Each command parses its options, calls the library and prints; the orchestration lives in the library.
One module per group of commands (:mod:`.model`, :mod:`.plan`, :mod:`.machine`, :mod:`.loop`, :mod:`.campaign`, :mod:`.design`, :mod:`.exchange`,
:mod:`.report`), the application and its shared options in :mod:`.app`. Every user error
(:class:`~microvib.errors.MicrovibError`) is printed as one line ``error: ...`` with exit status 2, never
as a traceback.
"""

import signal

# each registers its commands on the app, in the order --help lists them
from . import model, plan, machine, loop, campaign, design, report, wheel, exchange  # noqa: F401, I001
from .app import Interrupted, _interrupt, app

__all__ = ["app", "main", "Interrupted"]


def main():
    """The ``microvib`` command: SIGINT and SIGTERM unwind (exit 130, 143) and leave no partial output."""
    signal.signal(signal.SIGTERM, _interrupt)
    signal.signal(signal.SIGINT, _interrupt)
    app()
