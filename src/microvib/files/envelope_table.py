"""The envelope's CSV: ``frequency_hz,Fx,Fy,Fz,Mx,My,Mz`` [Hz, N, N m], then ``limit_Fx`` to ``limit_Mz``."""

from __future__ import annotations

from ..disturbance.targets import CHANNELS
from .output import atomic_output

ENVELOPE_COLUMNS = ["frequency_hz", *CHANNELS, *(f"limit_{c}" for c in CHANNELS)]


def write_envelope(path, env) -> None:
    """Write :class:`~microvib.planning.envelope.Envelope` ``env`` to ``path`` (atomically); ``inf`` where no
    limit binds, its limit ``none``."""
    with atomic_output(path) as fh:
        fh.write(",".join(ENVELOPE_COLUMNS) + "\n")
        for row in env.rows():
            fh.write(",".join([f"{row[0]:.10g}", *(f"{v:.8g}" for v in row[1:7]), *row[7:]]) + "\n")
