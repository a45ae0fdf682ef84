"""The streaming player protocol: drive blocks to a user's acquisition program, measured blocks back.

A program that plays drives on hardware and streams (``microvib campaign --player-stream CMD``) talks to
microvib over its standard input and output, one process per play. Everything after the two header lines is
binary, little-endian:

1. **microvib writes a header**: one line of JSON ending in a newline, ``{"protocol": "microvib-stream",
   "version": 1, "play": "play 3 (step)", "sample_rate": 10000.0, "samples": 40000, "block": 1000,
   "lead": 2, "start_time": 0.0, "columns": ["f1", ..., "f6"], "dtype": "<f4"}``: the drive's sample rate
   [Hz], its length in samples (what a play that is not aborted sends), the largest block, how many blocks
   microvib sends ahead of the measurements it has back, the time of the first sample [s], and the drive's
   columns (leg forces [N] or commands [V], as the design's drive files name them).
2. **The program writes its header**: one line of JSON, ``{"protocol": "microvib-stream", "version": 1,
   "columns": ["Fx", "Fy", "Fz", "Mx", "My", "Mz"]}``: it is ready.
3. **Blocks.** microvib writes each drive block as a 4-byte unsigned sample count ``m`` then ``m x c``
   float32 values, row by row (``c`` the columns). For each, in order, the program writes the measured
   wrench over the same ``m`` samples the same way (6 columns, [N] and [N m]). microvib keeps at most
   ``lead`` blocks unanswered.
4. **The end.** A count of ``0`` ends the play: the program writes what it still owes and exits with status 0.
   After an abort, Ctrl-C, a signal or a stall microvib sends a block that ramps the drive down to zero
   and then the ``0``: a play can end before ``samples``. A program that gets no block for a while should
   hold its output at zero; one whose input closes (microvib stopped) should ramp down and exit. A program
   that stops answering for the stall time is ended (SIGTERM to its process group, SIGKILL a second later).

The program's standard error goes to a log whose last line microvib quotes when the program fails. The
reference program is ``microvib rig serve`` (the virtual rig behind this protocol).
"""

from __future__ import annotations

import json
import struct

import numpy as np

from ..errors import MicrovibError

PROTOCOL = "microvib-stream"
VERSION = 1
DTYPE = "<f4"
#: A header line longer than this is not one (a program printing something else to its output).
HEADER_LIMIT = 65536
_COUNT = struct.Struct("<I")


def header_line(**fields) -> bytes:
    """A header: ``{"protocol", "version", **fields}`` as one JSON line."""
    return (json.dumps({"protocol": PROTOCOL, "version": VERSION, **fields}) + "\n").encode()


def read_header(stream, who: str) -> dict:
    """Read and check a header line from ``stream`` (binary); ``who`` names the writer in errors."""
    line = stream.readline(HEADER_LIMIT)
    if not line:
        raise MicrovibError(f"{who} closed its output before its header line")
    try:
        header = json.loads(line.decode("utf-8"))
    except (UnicodeDecodeError, ValueError):
        raise MicrovibError(f"{who}'s first line is not the protocol's JSON header: {line[:80]!r}") from None
    if not isinstance(header, dict) or header.get("protocol") != PROTOCOL:
        raise MicrovibError(f"{who}'s header does not name the protocol {PROTOCOL!r}: {line[:80]!r}")
    if header.get("version") != VERSION:
        raise MicrovibError(f"{who} speaks version {header.get('version')!r} of {PROTOCOL}, microvib {VERSION}")
    return header


def block_bytes(values) -> bytes:
    """A block: its sample count, then its values as float32 row by row (``values`` (m, c))."""
    a = np.ascontiguousarray(values, dtype=DTYPE)
    return _COUNT.pack(a.shape[0]) + a.tobytes()


END = _COUNT.pack(0)


def _exactly(stream, n: int) -> bytes:
    data = b""
    while len(data) < n:
        part = stream.read(n - len(data))
        if not part:
            break
        data += part
    return data


def read_block(stream, columns: int, who: str, *, most: int | None = None) -> np.ndarray | None:
    """The next block (m, columns) as float64, or None at the end (a count of 0, or the stream's end before a
    count). A block cut short, or longer than ``most`` samples, is an error naming ``who``."""
    head = _exactly(stream, _COUNT.size)
    if len(head) < _COUNT.size:
        if head:
            raise MicrovibError(f"{who} ended its output inside a block's sample count")
        return None
    (m,) = _COUNT.unpack(head)
    if m == 0:
        return None
    if most is not None and m > most:
        raise MicrovibError(f"{who} sent a block of {m} samples, more than the {most} it could owe")
    size = m * columns * 4
    data = _exactly(stream, size)
    if len(data) < size:
        raise MicrovibError(f"{who} ended its output inside a block ({len(data)} of {size} bytes)")
    return np.frombuffer(data, dtype=DTYPE).reshape(m, columns).astype(float)
