"""The virtual rig behind the streaming protocol: the reference program for ``--player-stream``.

``microvib rig serve --rig R`` is the other end of :mod:`.stream_protocol`: it reads a play's header and its
drive blocks on standard input, plays each on the virtual rig as it comes (:meth:`~microvib.machine.rig_player.
RigPlayer.stream`: held, saturated, measured with noise and delay) and writes each measured block to standard
output. A user's acquisition program does what this does with hardware instead.

To rehearse what the loop does when hardware misbehaves, :func:`serve` can inject a fault: the amplifiers'
gain stepping by a factor at a time into the play (``gain_step``), or the program going silent at a time
(``stall_after``, as a hung driver does: it reads nothing more and answers nothing).
"""

from __future__ import annotations

import time as _time

import numpy as np

from ..errors import MicrovibError
from ..machine.rig_player import RigPlayer
from .stream_protocol import block_bytes, header_line, read_block, read_header

WRENCH_COLUMNS = ["Fx", "Fy", "Fz", "Mx", "My", "Mz"]


def serve(rig, stdin, stdout, *, gain_step: tuple[float, float] | None = None,
          stall_after: float | None = None, fault_in: str | None = None) -> int:
    """Serve one play of ``rig`` (a :class:`~microvib.machine.rig.VirtualRig`) over binary ``stdin`` and
    ``stdout``; the samples played. ``gain_step = (factor, seconds)``: from that time into the play the drive
    is multiplied by ``factor``; ``stall_after`` [s]: from that time into the play nothing more is read or
    written (the process waits to be stopped); ``fault_in``: the faults only in a play whose label (the
    header's ``play``) starts with it."""
    header = read_header(stdin, "microvib")
    if fault_in is not None and not str(header.get("play", "")).startswith(fault_in):
        gain_step = stall_after = None
    try:
        fs, start, columns = float(header["sample_rate"]), float(header.get("start_time", 0.0)), header["columns"]
        block = int(header["block"])
    except (KeyError, TypeError, ValueError) as exc:
        raise MicrovibError(f"microvib's header lacks or garbles a field ({exc})") from None
    if len(columns) != 6:
        raise MicrovibError(f"the virtual rig plays six drives, the header names {len(columns)} columns")
    stdout.write(header_line(columns=WRENCH_COLUMNS))
    stdout.flush()
    played = 0

    def blocks():
        nonlocal played
        while True:
            d = read_block(stdin, 6, "microvib", most=max(block, 1) * 64)
            if d is None:
                return
            t = start + (played + np.arange(d.shape[0])) / fs
            if gain_step is not None:
                d = d * np.where(t - start >= gain_step[1], gain_step[0], 1.0)[:, None]
            played += d.shape[0]
            yield t, d

    for y in RigPlayer(rig).stream(blocks()):
        if stall_after is not None and played / fs >= stall_after:
            while True:                                 # a hung driver: stopped from outside
                _time.sleep(3600)
        stdout.write(block_bytes(y))
        stdout.flush()
    return played
