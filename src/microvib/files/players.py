"""Players at the edge: acquisition software that plays a drive file and records a measurement file.

This whole-record player hands the program a whole drive and gets a whole measurement back: a play cannot be
stopped part way, and is judged only after it ends. For hardware that should be watched and stopped
mid-play, the streaming player (:mod:`.stream_player`, ``--player-stream``) sends a block at a time.

:class:`CommandPlayer` implements :class:`microvib.machine.rig.Player` by running the
user's own command, an argument list with ``{drive}`` and ``{measured}`` in
it (never a shell): microvib writes the drive there, the command plays it
on the hardware and writes the measured wrench (``time,Fx..Mz``, CSV or
``.npy``) there, and microvib reads it back.

What can go wrong with someone else's program is checked: a command that is
not there or not executable (before any play), one that fails, writes
nothing, writes something that is not a wrench at the drive's times or not
finite, or runs past its timeout (its whole process group is stopped). The
command's own output goes to files, not pipes, so a child it leaves running
(a DAQ daemon holding its parent's stdout) cannot make a finished play look
like a hang. Errors name the command and the play, never the temporary files.
"""

from __future__ import annotations

import os
import shlex
import shutil
import signal
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from ..errors import InputFileError, MicrovibError
from .series import LEG_COLUMNS, read_wrench, write_columns

PLACEHOLDERS = ("{drive}", "{measured}")
#: A play's timeout when none is given [s]: ten minutes, longer than any micro-vibration test drive.
DEFAULT_TIMEOUT = 600.0


def _argv(command) -> list[str]:
    if isinstance(command, str):
        try:
            return shlex.split(command)
        except ValueError as exc:           # an unbalanced quote
            raise MicrovibError(f"the player command cannot be split into arguments ({exc}): {command}") from None
    return [str(a) for a in command]


def resolve_program(program: str) -> str:
    """The program a player command runs, found on the path or as a file; a clear error where it is not there,
    is a folder, or is not executable (before any play)."""
    found = shutil.which(program)
    if found is None:
        where = Path(program)
        if where.is_dir():
            raise MicrovibError(f"the player command {program!r} is a folder, not a program")
        if where.exists() and not os.access(where, os.X_OK):
            raise MicrovibError(f"the player command {program!r} is not executable (chmod +x?)")
        raise MicrovibError(f"the player command {program!r} was not found")
    return found


class CommandPlayer:
    """Play drives through an external command (``argv`` with ``{drive}`` and ``{measured}`` placeholders).

    Parameters
    ----------
    argv : list of str, or str
        The command; a string is split as a POSIX shell would split it
        (``shlex``), but no shell runs it.
    suffix : str
        File format of the drive and of the measurement the command writes: ".csv", ".npy", ".uff" (UFF 58) or
        ".nc" (the Rattlesnake netCDF layout).
    timeout : float
        Seconds one play may take before the command (and every process it started) is stopped. [s]
    """

    def __init__(self, argv, suffix: str = ".csv", timeout: float = DEFAULT_TIMEOUT, columns=LEG_COLUMNS):
        self.argv = _argv(argv)
        if not self.argv:
            raise MicrovibError("the player command is empty")
        for placeholder in PLACEHOLDERS:
            if not any(placeholder in a for a in self.argv):
                raise MicrovibError(f"the player command must contain {placeholder}: {' '.join(self.argv)}")
        if suffix not in (".csv", ".npy", ".uff", ".nc"):
            raise MicrovibError(f"the player's file format must be .csv, .npy, .uff (UFF 58) or .nc (the "
                                f"Rattlesnake netCDF layout), got {suffix!r}")
        if not (isinstance(timeout, (int, float)) and np.isfinite(timeout) and timeout > 0):
            raise MicrovibError(f"the player's timeout must be a positive number of seconds, got {timeout!r}")
        resolve_program(self.argv[0])
        self.suffix, self.timeout, self.columns = suffix, float(timeout), tuple(columns)
        self.plays = 0

    def __repr__(self) -> str:
        return f"CommandPlayer({' '.join(self.argv)!r})"

    def _describe(self) -> str:
        return f"the player command ({' '.join(self.argv)}), play {self.plays}"

    def play(self, time: np.ndarray, drive: np.ndarray) -> np.ndarray:
        """Write the drive, run the command, read the measured wrench at the drive's times (:class:`Player`)."""
        self.plays += 1
        what = self._describe()
        with tempfile.TemporaryDirectory(prefix="microvib-play-") as folder:
            drive_path = Path(folder) / f"drive{self.suffix}"
            measured_path = Path(folder) / f"measured{self.suffix}"
            _write_drive(drive_path, time, drive, self.columns)
            argv = [a.replace("{drive}", str(drive_path)).replace("{measured}", str(measured_path))
                    for a in self.argv]
            log = Path(folder) / "output.log"
            with open(log, "wb") as out:
                try:
                    proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT,
                                            start_new_session=True)
                except OSError as exc:
                    raise MicrovibError(f"{what} could not start: {exc.strerror or exc}") from None
                try:
                    returncode = proc.wait(timeout=self.timeout)
                except subprocess.TimeoutExpired:
                    _stop(proc)
                    raise MicrovibError(f"{what} ran past its timeout of {self.timeout:g} s and was stopped "
                                        "(--player-timeout)") from None
                except BaseException:
                    _stop(proc)
                    raise
            if returncode != 0:
                lines = log.read_text(errors="replace").strip().splitlines() or ["(it printed nothing)"]
                raise MicrovibError(f"{what} failed with exit status {returncode}: {lines[-1][:300]}")
            if not measured_path.is_file():
                raise MicrovibError(f"{what} exited 0 but wrote no measurement at {{measured}}")
            try:
                measured_time, measured = read_wrench(measured_path)
            except InputFileError as exc:
                detail = exc.message + (f" (line {exc.line})" if exc.line is not None else "")
                raise MicrovibError(f"{what} wrote a measurement that is not a wrench file: {detail}") from None
        if measured_time.shape != np.shape(time) or not np.allclose(measured_time, time, rtol=0,
                                                                     atol=1e-9 * max(abs(time[-1]), 1.0)):
            raise MicrovibError(f"{what}: the measurement has {measured_time.size} samples at other times than "
                                f"the drive's {np.size(time)} (from {time[0]:g} s every {time[1] - time[0]:.6g} s)")
        if not np.all(np.isfinite(measured)):
            raise MicrovibError(f"{what}: the measurement is not finite everywhere")
        return measured


def _write_drive(path: Path, time, drive, columns=LEG_COLUMNS) -> None:
    """The drive as the player reads it: CSV or ``.npy``, or UFF 58 or netCDF (:mod:`.export`'s writers)."""
    if path.suffix == ".uff":
        from .uff import write_time_uff
        write_time_uff(path, [(time, drive)], columns)
    elif path.suffix == ".nc":
        from .rattlesnake_nc import write_time_netcdf
        write_time_netcdf(path, [(time, drive)], columns, sample_rate=1.0 / float(time[1] - time[0]),
                          kind="drive")
    else:
        write_columns(path, columns, time, drive)


def _stop(proc: subprocess.Popen) -> None:
    """Stop a command and every process of its session: SIGTERM, then SIGKILL after a second."""
    for sig, wait in ((signal.SIGTERM, 1.0), (signal.SIGKILL, 5.0)):
        try:
            os.killpg(proc.pid, sig)
        except (ProcessLookupError, PermissionError):
            return
        try:
            proc.wait(timeout=wait)
            return
        except subprocess.TimeoutExpired:
            continue
