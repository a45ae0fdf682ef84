"""A player that streams: the user's acquisition program, a drive block at a time (:mod:`.stream_protocol`).

:class:`StreamCommandPlayer` runs the user's command (an argument list, never a shell) once per play, its
standard input and output the protocol's pipes, its standard error a log. Unlike the whole-record
:class:`~microvib.files.players.CommandPlayer`, a play can be stopped part way: the loop watches each
measured block as it comes back (:func:`~microvib.loop.streaming.play_watched`) and, on an abort, Ctrl-C, a
signal or a stall, sends a block that ramps the drive down and ends the play.

Threads keep the pipes moving so that the loop never blocks on them: a writer sends the queued blocks (a
program that stops reading cannot hang microvib), a reader parses what comes back. A program that is not
there, fails, breaks the protocol, sends what is not finite, or answers nothing for ``stall`` seconds is an
error naming the command and the play.
"""

from __future__ import annotations

import queue
import subprocess
import tempfile
import threading
from pathlib import Path

import numpy as np

from ..errors import MicrovibError
from .players import _argv, _stop, resolve_program
from .series import LEG_COLUMNS
from .stream_protocol import END, block_bytes, header_line, read_block, read_header

#: Seconds without a measured block after which a play is stalled, when none is given.
DEFAULT_STALL = 10.0
#: Drive blocks sent ahead of the measurements back.
DEFAULT_LEAD = 2
_EOF = object()


class PlayerStalled(MicrovibError):
    """The streaming player answered nothing for its stall time."""


class StreamCommandPlayer:
    """Play drives through a streaming command (the module docstring).

    Parameters
    ----------
    argv : list of str, or str
        The command; a string is split as a POSIX shell would split it (``shlex``), but no shell runs it.
    stall : float
        Seconds without a measured block (its header included) after which the play is stalled. [s]
    lead : int
        Drive blocks sent ahead of the measurements back.
    columns : tuple of str
        The drive's columns, sent in the header.
    """

    def __init__(self, argv, *, stall: float = DEFAULT_STALL, lead: int = DEFAULT_LEAD,
                 columns=LEG_COLUMNS):
        self.argv = _argv(argv)
        if not self.argv:
            raise MicrovibError("the streaming player command is empty")
        resolve_program(self.argv[0])
        if not (isinstance(stall, (int, float)) and np.isfinite(stall) and stall > 0):
            raise MicrovibError(f"the streaming player's stall time must be a positive number of seconds, "
                                f"got {stall!r}")
        if not (isinstance(lead, int) and lead >= 1):
            raise MicrovibError(f"the streaming player's lead must be a whole number of blocks >= 1, got {lead!r}")
        self.stall, self.lead, self.columns = float(stall), lead, tuple(columns)
        self.plays = 0

    def __repr__(self) -> str:
        return f"StreamCommandPlayer({' '.join(self.argv)!r})"

    def open_stream(self, *, sample_rate: float, samples: int, block: int, start_time: float = 0.0,
                    label: str = "") -> "StreamSession":
        """Start the command for one play and exchange the headers."""
        self.plays += 1
        what = f"the streaming player ({' '.join(self.argv)}), {label or f'play {self.plays}'}"
        header = header_line(play=label, sample_rate=float(sample_rate), samples=int(samples), block=int(block),
                             lead=self.lead, start_time=float(start_time), columns=list(self.columns), dtype="<f4")
        return StreamSession(self.argv, header, what, self.stall, len(self.columns), block)

    def play(self, time, drive) -> np.ndarray:
        """A whole play, streamed without a watch (:class:`~microvib.machine.rig.Player`)."""
        from ..loop.streaming import play_watched
        fs = 1.0 / float(time[1] - time[0])
        t, _, measured, aborted, interrupt = play_watched(self, np.asarray(time), np.asarray(drive), None,
                                                          block=max(1, int(round(0.1 * fs))), shutdown=0.25,
                                                          sample_rate=fs, label=f"play {self.plays + 1}")
        if interrupt is not None:
            raise interrupt
        if aborted is not None:
            raise MicrovibError(aborted)
        return measured


class StreamSession:
    """One play's process and pipes: :meth:`send` queues a block, :meth:`receive` waits for the next measured
    one, :meth:`end` sends the end marker, :meth:`finish` ends the play, :meth:`abandon` stops the process."""

    def __init__(self, argv, header: bytes, what: str, stall: float, columns: int, block: int):
        self.what, self.stall, self.columns = what, stall, columns
        self._log = tempfile.NamedTemporaryFile(prefix="microvib-stream-", suffix=".log", delete=False)
        try:
            self.proc = subprocess.Popen(argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._log,
                                         start_new_session=True, bufsize=0)
        except OSError as exc:
            self._log.close()
            Path(self._log.name).unlink(missing_ok=True)
            raise MicrovibError(f"{what} could not start: {exc.strerror or exc}") from None
        self._out: queue.Queue = queue.Queue()
        self._in: queue.Queue = queue.Queue()
        self.owed = 0                                   # samples sent and not measured yet
        self._ended = False
        self._writer = threading.Thread(target=self._write, args=(header,), daemon=True)
        self._reader = threading.Thread(target=self._read, args=(block,), daemon=True)
        self._writer.start()
        self._reader.start()
        self.header = self._get("its header")

    # --- the threads -------------------------------------------------------------------------------------

    def _write(self, header: bytes) -> None:
        try:
            self.proc.stdin.write(header)
            while True:
                data = self._out.get()
                if data is None:
                    break
                self.proc.stdin.write(data)
            self.proc.stdin.close()
        except (BrokenPipeError, OSError, ValueError):
            pass                                       # the program stopped reading: the reader tells

    def _read(self, block: int) -> None:
        try:
            self._in.put(read_header(self.proc.stdout, self.what))
            while True:
                y = read_block(self.proc.stdout, 6, self.what, most=None)
                self._in.put(_EOF if y is None else y)
                if y is None:
                    return
        except MicrovibError as exc:
            self._in.put(exc)
        except (OSError, ValueError) as exc:
            self._in.put(MicrovibError(f"{self.what}: its output could not be read ({exc})"))

    def _get(self, waiting_for: str):
        try:
            item = self._in.get(timeout=self.stall)
        except queue.Empty:
            raise PlayerStalled(f"{self.what} answered nothing for {self.stall:g} s, waiting for "
                                f"{waiting_for}") from None
        if isinstance(item, MicrovibError):
            raise MicrovibError(f"{item}{self._last_words()}")
        if item is _EOF:
            raise MicrovibError(f"{self.what} ended its output while it owed {self.owed} samples"
                                f"{self._last_words()}")
        return item

    def _last_words(self) -> str:
        """`` (exit status N: the last line of its log)``, where the program has exited."""
        try:
            self.proc.wait(timeout=1.0)
        except subprocess.TimeoutExpired:
            return ""
        try:
            lines = Path(self._log.name).read_text(errors="replace").strip().splitlines()
        except OSError:
            lines = []
        return f" (exit status {self.proc.returncode}{': ' + lines[-1][:300] if lines else ''})"

    # --- the play ------------------------------------------------------------------------------------------

    def send(self, time_block, drive_block) -> None:
        d = np.asarray(drive_block, dtype=float)
        self.owed += d.shape[0]
        self._out.put(block_bytes(d))

    def receive(self, samples: int) -> np.ndarray:
        """The measurement of the next ``samples`` samples sent (``samples``, 6)."""
        y = self._get(f"the measurement of a block of {samples} samples")
        if y.shape != (samples, 6):
            raise MicrovibError(f"{self.what} answered a block of {samples} samples with {y.shape[0]} samples of "
                                f"{y.shape[1]} columns, not ({samples}, 6)")
        if not np.all(np.isfinite(y)):
            raise MicrovibError(f"{self.what}'s measurement of a block is not finite everywhere")
        self.owed -= samples
        return y

    def end(self) -> None:
        """Send the end marker: no block follows (the program writes what it owes, then ends its output)."""
        if not self._ended:
            self._ended = True
            self._out.put(END)
            self._out.put(None)

    def finish(self) -> None:
        """End the play: the end marker (where not sent), the program's output read to its end, its exit
        awaited."""
        self.end()
        try:
            item = self._in.get(timeout=self.stall)
        except queue.Empty:
            item = PlayerStalled(f"{self.what} did not end its output within {self.stall:g} s of the play's end")
        if isinstance(item, MicrovibError):
            words = self._last_words()
            self.abandon()
            raise MicrovibError(f"{item}{words}")
        if item is not _EOF:
            self.abandon()
            raise MicrovibError(f"{self.what} sent a block after the play's end")
        try:
            code = self.proc.wait(timeout=self.stall)
        except subprocess.TimeoutExpired:
            self.abandon()
            raise PlayerStalled(f"{self.what} did not exit within {self.stall:g} s of the play's end") from None
        status = self._last_words()
        self._close()
        if code != 0:
            raise MicrovibError(f"{self.what} failed{status}")

    def abandon(self) -> None:
        """Stop the program and every process of its session now."""
        self._out.put(None)
        _stop(self.proc)
        self._close()

    def _close(self) -> None:
        for pipe in (self.proc.stdout,):
            try:
                pipe.close()
            except OSError:
                pass
        self._log.close()
        Path(self._log.name).unlink(missing_ok=True)
