"""A play watched block by block, and ramped down when it must stop.

:func:`play_watched` plays a drive on whichever player the loop has:

* a **streaming session** (a player with ``open_stream``: the user's program behind the streaming protocol,
  :class:`~microvib.files.stream_player.StreamCommandPlayer`): blocks are sent ``lead`` ahead of the
  measurements back; each measured block is watched as it arrives;
* an **in-process stream** (a player with ``stream(blocks)``, the virtual rig's): each block's measurement is
  watched as it is computed;
* a **whole-record** player (``play(time, drive)`` only): the play is watched after it ends, and the note says
  so.

The watch (``watch(t, y) -> str | None``) returns why a block aborts the play. On an abort the drive ramps down
(a raised cosine over ``shutdown`` s) from the next block the player takes, and nothing after is sent. Ctrl-C
or a signal (an exception with ``signum``) does the same on a streaming session: the ramp down is sent and
measured, and the interrupt is handed back to be raised once the play is kept. A session that answers nothing
for its stall time, or fails, ends the play there (stopped, its process ended): what was measured is kept.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from ..errors import LimitError, MicrovibError


class Feed:
    """The drive's blocks as the player asks for them; after an abort the next block ramps down, then none."""

    def __init__(self, time, drive, block: int, shutdown: float, sample_rate: float):
        self.time, self.drive, self.block, self.ramp = time, drive, block, int(round(shutdown * sample_rate))
        self.stop, self.given = False, 0

    def __iter__(self):
        n = self.time.size
        while self.given < n:
            a = self.given
            if self.stop:
                b = min(n, a + max(self.ramp, 1))
                fall = np.cos(0.5 * np.pi * np.arange(1, b - a + 1) / (b - a)) ** 2
                self.given = b
                self.drive = self.drive[:b].copy()
                self.drive[a:b] *= fall[:, None]
                yield self.time[a:b], self.drive[a:b]
                return
            b = min(n, a + self.block)
            self.given = b
            yield self.time[a:b], self.drive[a:b]


def _is_interrupt(exc: BaseException) -> bool:
    return isinstance(exc, KeyboardInterrupt) or hasattr(exc, "signum")


def play_watched(player, time, drive, watch, *, block: int, shutdown: float, sample_rate: float,
                 label: str = ""):
    """Play ``drive`` (n, c) at ``time`` (n,) watched by ``watch`` (None: not watched) (the module docstring).

    Returns ``(time, drive, measured, aborted, interrupt)``: what was played and measured (cut where the play
    ended), why it was aborted (None when it was not), and the Ctrl-C or signal caught in it (None when none).
    """
    feed = Feed(time, drive, block, shutdown, sample_rate)
    if hasattr(player, "open_stream"):
        return _session(player, time, feed, watch, label)
    if hasattr(player, "stream"):
        return _in_process(player, time, feed, watch)
    measured = np.asarray(player.play(time, drive), dtype=float)
    if measured.shape != (time.size, 6) or not np.all(np.isfinite(measured)):
        raise MicrovibError(f"the player returned {measured.shape} (or values not finite), not ({time.size}, 6)")
    if watch is not None:
        for a in range(0, time.size, block):
            aborted = watch(time[a:a + block], measured[a:a + block])
            if aborted:
                n = min(time.size, a + 2 * block)
                return (time[:n], drive[:n], measured[:n],
                        aborted + " (found after the play: this player plays whole records)", None)
    return time, drive, measured, None, None


def _session(player, time, feed: Feed, watch, label: str):
    pieces, aborted, interrupt, at, ended = [], None, None, 0, False
    blocks = iter(feed)
    lead = max(1, int(getattr(player, "lead", 1)))
    session = player.open_stream(sample_rate=1.0 / float(time[1] - time[0]) if time.size > 1 else 1.0,
                                 samples=time.size, block=feed.block, start_time=float(time[0]), label=label)
    pending: deque = deque()                     # the sizes of the blocks sent and not measured yet

    def advance() -> None:
        """Send blocks up to the lead (the end marker right after the last), then take one measured block."""
        nonlocal at, aborted, ended
        while not ended and len(pending) < lead:
            b = next(blocks, None)
            if b is None:
                session.end()
                ended = True
            else:
                pending.append(b[0].size)
                session.send(*b)
        if not pending:
            return
        y = session.receive(pending[0])
        pending.popleft()
        pieces.append(y)
        t = time[at:at + y.shape[0]]
        at += y.shape[0]
        if aborted is None and watch is not None:
            aborted = watch(t, y)
            feed.stop = aborted is not None

    try:
        while pending or not ended:
            try:
                advance()
            except BaseException as exc:
                if not _is_interrupt(exc) or interrupt is not None:
                    raise
                interrupt, feed.stop = exc, True        # ramp down, measure it, then hand the interrupt back
                aborted = "interrupted; the drive ramped down"
        session.finish()
    except (MicrovibError, LimitError, ValueError) as exc:
        session.abandon()
        aborted = f"the player failed: {exc}" if aborted is None else f"{aborted}; then the player failed: {exc}"
    except BaseException:
        session.abandon()
        raise
    measured = np.concatenate(pieces) if pieces else np.zeros((0, 6))
    n = measured.shape[0]
    return time[:n], feed.drive[:n], measured, aborted, interrupt


def _in_process(player, time, feed: Feed, watch):
    pieces, aborted, at, interrupt = [], None, 0, None
    stream = player.stream(iter(feed))

    def measure():
        nonlocal at, aborted
        for y in stream:
            y = np.asarray(y, dtype=float)
            if y.ndim != 2 or y.shape[1] != 6 or y.shape[0] > time.size - at or not np.all(np.isfinite(y)):
                raise MicrovibError(f"the player's measurement of a block is {y.shape} or not finite, not "
                                    "(samples, 6)")
            pieces.append(y)
            t = time[at:at + y.shape[0]]
            at += y.shape[0]
            if aborted is None and watch is not None:
                aborted = watch(t, y)
                feed.stop = aborted is not None
    try:
        measure()
    except (MicrovibError, LimitError, RuntimeError, ValueError) as exc:
        aborted = f"the player failed: {exc}"
    except BaseException as exc:            # Ctrl-C, a signal: ramp down where the stream still runs
        if not _is_interrupt(exc):
            raise
        interrupt, feed.stop = exc, True
        aborted = "interrupted; the drive ramped down"
        try:
            measure()
        except Exception:                   # the stream was stopped by the interrupt itself
            aborted = "interrupted while the player computed; its stream ended there"
    measured = np.concatenate(pieces) if pieces else np.zeros((0, 6))
    n = measured.shape[0]
    return time[:n], feed.drive[:n], measured, aborted, interrupt
