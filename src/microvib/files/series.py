"""Time series (drives, wrenches) in CSV or ``.npy``, read and written block by block.

CSV files have a header (``time,f1,...,f6``); ``.npy`` files hold one float64
array of shape (n, 1 + k) with the same columns in the same order (exact,
about half the size and forty times faster to write). Both are read and
written in blocks (:class:`SeriesReader`, :class:`SeriesWriter`), so their
length is not bounded by memory; readers name the file, line and column of
every problem. A UFF 58 or Rattlesnake-layout netCDF file is read by the same
interface (:data:`EXCHANGE_READERS`: :mod:`.uff`, :mod:`.rattlesnake_nc`).
"""

from __future__ import annotations

import importlib

import contextlib
import csv
import itertools
import math
from pathlib import Path

import numpy as np

from ..errors import InputFileError, OutputError
from ..planning.commands import force_commands
from ..disturbance.targets import CHANNELS
from .output import atomic_output
from .textfile import csv_header, text_lines


LEG_COLUMNS = tuple(f"f{i}" for i in range(1, 7))
#: Columns of a drive of amplifier commands (a model with [actuators]) [V].
COMMAND_COLUMNS = tuple(f"u{i}" for i in range(1, 7))


def drive_columns(model) -> tuple[str, ...]:
    """The columns of a drive for ``model``: leg forces ``f1..f6``, or with actuators commands ``u1..u6``."""
    return LEG_COLUMNS if getattr(model, "actuators", None) is None else COMMAND_COLUMNS


UNIFORM_RTOL = 1e-6


#: Rows per block when time series are read or written in pieces.
SERIES_BLOCK = 50_000


#: Readers of the exchange formats, by suffix: modules that build on this one (they subclass SeriesReader),
#: so they are found by name when a file of theirs is opened, not imported here.
EXCHANGE_READERS = {".uff": (".uff", "UffSeriesReader"), ".unv": (".uff", "UffSeriesReader"),
                    ".nc": (".rattlesnake_nc", "NetcdfSeriesReader"), ".nc4": (".rattlesnake_nc", "NetcdfSeriesReader")}


def is_npy(path) -> bool:
    return Path(path).suffix.lower() == ".npy"


class SeriesReader:
    """A uniformly sampled time series ``time`` + ``columns``, read block by block.

    Parameters
    ----------
    path : path-like
        CSV with a header naming ``time`` and ``columns`` (any order, ``#``
        comments and blank lines allowed), ``.npy`` of shape (n, 1 + k)
        in the order ``time, *columns``, or an exchange file: UFF 58
        (``.uff``, ``.unv``, :mod:`.uff`) or the Rattlesnake netCDF4 layout
        (``.nc``, ``.nc4``, :mod:`.rattlesnake_nc`), its channels matched to
        the columns (:mod:`.channels`).
    columns : sequence of str

    Attributes
    ----------
    rows : int
        Number of samples.
    sample_interval : float
        ``dt`` from the first two samples. [s]
    start_time, end_time : float
        [s]

    Notes
    -----
    Every block is checked as it is read: finite values and a uniform step
    (within :data:`UNIFORM_RTOL` of ``dt``); errors name the file, line and
    column (for ``.npy`` files the line is the row number, counted from 1).
    """

    def __new__(cls, path, columns):
        if cls is SeriesReader:           # the file's suffix chooses the reader
            suffix = Path(path).suffix.lower()
            if suffix in EXCHANGE_READERS:
                module, name = EXCHANGE_READERS[suffix]
                cls = getattr(importlib.import_module(module, __package__), name)
            else:
                cls = NpySeriesReader if is_npy(path) else CsvSeriesReader
        return super().__new__(cls)

    def __init__(self, path, columns):
        self.path, self.columns = Path(path), tuple(columns)
        if not self.path.is_file():
            raise InputFileError(str(self.path), "file not found" if not self.path.exists() else "not a file")
        self.rows, first, last = self._open()
        if self.rows < 2:
            raise InputFileError(str(self.path), "need at least two samples")
        self.start_time, self.end_time = float(first[0]), last
        self.sample_interval = float(first[1] - first[0])
        if not self.sample_interval > 0:
            raise InputFileError(str(self.path), "time must increase", line=self._line_of(1), column="time")

    def _open(self):
        """Read what the reader needs up front: ``(rows, first two times, last time)``."""
        raise NotImplementedError

    def _raw_blocks(self, size):
        """``(first row, block (m, 1 + k))`` in ``time, *columns`` order, finite values checked."""
        raise NotImplementedError

    def _line_of(self, row) -> int:
        """The line (CSV) or row (``.npy``, from 1) that holds data row ``row`` (from 0)."""
        raise NotImplementedError

    def blocks(self, size: int = SERIES_BLOCK):
        """Yield ``(time (m,), values (m, k))`` in order, ``size`` rows at a time."""
        dt = self.sample_interval
        previous = None
        for s, block in self._raw_blocks(size):
            time = block[:, 0]
            full = time if previous is None else np.concatenate([[previous], time])
            step = np.diff(full)
            bad = np.nonzero(np.abs(step - dt) > UNIFORM_RTOL * dt)[0]
            if bad.size:
                k = s + int(bad[0]) + (0 if previous is not None else 1)
                raise InputFileError(str(self.path), f"time is not uniformly sampled: step {step[bad[0]]:.9g} s "
                                                     f"here, {dt:.9g} s at the start", line=self._line_of(k),
                                     column="time")
            previous = time[-1]
            yield time, block[:, 1:]


class NpySeriesReader(SeriesReader):
    """:class:`SeriesReader` of a ``.npy`` file: one float array (n, 1 + k), memory-mapped."""

    def _open(self):
        try:
            self._array = np.load(self.path, mmap_mode="r", allow_pickle=False)
        except Exception as exc:  # noqa: BLE001 - numpy's header parser raises many kinds for a corrupt file
            raise InputFileError(str(self.path), "not a readable .npy file: "
                                 + " ".join(f"{type(exc).__name__}: {exc}".split())) from None
        width = 1 + len(self.columns)
        if self._array.ndim != 2 or self._array.shape[1] != width or self._array.dtype.kind != "f":
            raise InputFileError(str(self.path), f"expected a float array of shape (n, {width}) with columns "
                                                 f"{', '.join(('time',) + self.columns)}; got "
                                                 f"{self._array.dtype} {self._array.shape}")
        rows = self._array.shape[0]
        return rows, np.asarray(self._array[:2, 0], dtype=float), float(self._array[-1, 0]) if rows else np.nan

    def _line_of(self, row):
        return row + 1

    def _raw_blocks(self, size):
        for s in range(0, self.rows, size):
            block = np.array(self._array[s:s + size], dtype=float)
            bad = np.argwhere(~np.isfinite(block))
            if bad.size:
                r, c = bad[0]
                raise InputFileError(str(self.path), f"value must be finite, got {block[r, c]!r}",
                                     line=s + int(r) + 1, column=(("time",) + self.columns)[c])
            yield s, block


class CsvSeriesReader(SeriesReader):
    """:class:`SeriesReader` of a CSV file with a header (any column order, ``#`` comments, a BOM)."""

    def _open(self):
        self._header_line, header = self._header()
        self._order = [header.index(c) for c in ("time",) + self.columns]
        self._width = len(header)
        return self._scan()

    # --- CSV helpers
    def _header(self):
        required = ("time",) + self.columns
        number, header = csv_header(self.path, required)
        header = [h.strip() for h in header]
        for name in required:
            if name not in header:
                raise InputFileError(str(self.path), f"missing column {name!r} (header has {', '.join(header)})",
                                     line=number)
        for name in header:
            if name not in required:
                raise InputFileError(str(self.path), "unknown column (expected " + ", ".join(required) + ")",
                                     line=number, column=name)
        if len(set(header)) != len(header):
            raise InputFileError(str(self.path), "duplicate column names", line=number)
        return number, header

    def _csv_lines(self):
        """``(line number, text)`` of the data lines after the header."""
        for number, text in text_lines(self.path, start=self._header_line):
            if text.strip() and not text.lstrip().startswith("#"):
                yield number, text

    def _scan(self):
        """Count the data rows and read the first two and the last time values."""
        rows, head, last_text = 0, [], None
        for number, text in self._csv_lines():
            rows += 1
            if len(head) < 2:
                head.append(self._parse([(number, text)])[0])
            last_text = (number, text)
        if rows == 0:
            raise InputFileError(str(self.path), "no data rows after the header", line=self._header_line)
        if rows < 2:
            raise InputFileError(str(self.path), "need at least two samples", line=head[0][1] if head else None)
        last = self._parse([last_text])[0][0][0]
        return rows, np.array([head[0][0][0], head[1][0][0]]), float(last)

    def _parse(self, numbered):
        """Careful parse of ``(line, text)`` pairs: rows in ``time, *columns`` order, with their lines."""
        header = ["time"] + list(self.columns)
        names = [None] * self._width
        for j, k in enumerate(self._order):
            names[k] = header[j]
        out = []
        for number, text in numbered:
            try:
                row = next(csv.reader([text]))
            except (csv.Error, StopIteration) as exc:
                raise InputFileError(str(self.path), f"not a CSV row: {exc}", line=number) from None
            if len(row) != self._width:
                raise InputFileError(str(self.path), f"expected {self._width} values, got {len(row)}", line=number)
            values = []
            for j, cell in enumerate(row):
                try:
                    value = float(cell)
                except ValueError:
                    raise InputFileError(str(self.path), f"not a number: {cell.strip()!r}", line=number,
                                         column=names[j]) from None
                if not math.isfinite(value):
                    raise InputFileError(str(self.path), f"value must be finite, got {cell.strip()!r}",
                                         line=number, column=names[j])
                values.append(value)
            out.append(([values[k] for k in self._order], number))
        return out

    def _line_of(self, row):
        return next(itertools.islice(self._csv_lines(), row, None))[0]

    def _raw_blocks(self, size):
        lines = self._csv_lines()
        s = 0
        while True:
            numbered = list(itertools.islice(lines, size))
            if not numbered:
                return
            try:       # numpy's C parser first; on any problem the careful parser finds and names it
                block = np.loadtxt([t for _, t in numbered], delimiter=",", ndmin=2)
                if block.shape[1] != self._width or not np.all(np.isfinite(block)):
                    raise ValueError
                block = block[:, self._order]
            except Exception:  # noqa: BLE001 - any failure of the fast parser: the careful one names the problem
                block = np.array([r for r, _ in self._parse(numbered)], dtype=float)
            yield s, block
            s += block.shape[0]


#: Rows formatted per string operation in :func:`csv_rows`.
CSV_ROWS_AT_ONCE = 4096


def csv_rows(table, precision: int = 17) -> bytes:
    """``table`` (m, k) as CSV lines, ``%.{precision}g`` a value, the bytes ``np.savetxt(fh, table,
    delimiter=",", fmt=...)`` writes. One format string for a block of rows applied to its values as Python
    floats: ``savetxt`` formats a row at a time from numpy scalars, 1.5 times slower (100 000 rows of 7
    columns, 2026-12-23: 0.49 s against 0.33 s)."""
    table = np.asarray(table, dtype=float)
    row = ",".join([f"%.{precision}g"] * table.shape[1]) + "\n"
    parts = []
    for start in range(0, table.shape[0], CSV_ROWS_AT_ONCE):
        block = table[start:start + CSV_ROWS_AT_ONCE]
        parts.append((row * block.shape[0]) % tuple(block.ravel().tolist()))
    return "".join(parts).encode()


class SeriesWriter:
    """Write ``time`` + named columns block by block, atomically (CSV, or ``.npy`` by suffix).

    Use as a context manager; nothing appears at ``path`` unless the block
    completes (and, for ``.npy``, exactly ``rows`` rows were written).

    Parameters
    ----------
    path : path-like
    names : sequence of str
        Column names after ``time``.
    rows : int, optional
        Total rows; required for ``.npy`` (its header holds the shape).
    precision : int
        Significant digits in CSV (17 round-trips a float64 exactly).
    """

    def __init__(self, path, names, *, rows=None, precision=17):
        self.path, self.names, self.rows, self.precision = Path(path), tuple(names), rows, precision
        self.npy = is_npy(path)
        if self.npy and rows is None:
            raise ValueError("a .npy output needs the number of rows up front")
        self.written = 0

    def __enter__(self):
        self._stack = contextlib.ExitStack()
        self._fh = self._stack.enter_context(atomic_output(self.path, "wb"))
        if self.npy:
            header = {"descr": np.lib.format.dtype_to_descr(np.dtype("<f8")), "fortran_order": False,
                      "shape": (self.rows, 1 + len(self.names))}
            np.lib.format.write_array_header_1_0(self._fh, header)
        else:
            self._fh.write((",".join(("time",) + self.names) + "\n").encode())
        return self

    def write(self, time, values):
        """Append rows: ``time`` (m,) and ``values`` (m, k)."""
        table = np.column_stack([np.asarray(time, dtype=float), np.asarray(values, dtype=float)])
        if table.shape[1] != 1 + len(self.names):
            raise ValueError(f"expected {len(self.names)} value columns, got {table.shape[1] - 1}")
        try:
            if self.npy:
                self._fh.write(np.ascontiguousarray(table, dtype="<f8").tobytes())
            else:
                self._fh.write(csv_rows(table, self.precision))
        except OSError as exc:
            raise OutputError(f"{self.path}: cannot write: {exc.strerror or exc}") from None
        self.written += table.shape[0]

    def __exit__(self, kind, value, tb):
        if kind is None and self.rows is not None and self.written != self.rows:
            error = ValueError(f"{self.path}: wrote {self.written} rows, expected {self.rows}")
            self._stack.__exit__(ValueError, error, None)        # removes the temporary file
            raise error
        return self._stack.__exit__(kind, value, tb)


def write_columns(path, names, time, values, *, precision=17):
    """Write ``time`` and ``values`` (n, k) with the given column names, atomically (CSV or ``.npy``)."""
    values = np.asarray(values)
    with SeriesWriter(path, names, rows=values.shape[0], precision=precision) as out:
        out.write(time, values)


def read_time_series(path, columns):
    """Uniformly sampled ``time`` plus ``columns``: (time (n,), values (n, k))."""
    reader = SeriesReader(path, columns)
    blocks = list(reader.blocks())
    return np.concatenate([b[0] for b in blocks]), np.concatenate([b[1] for b in blocks])


def read_drive(path):
    """Read ``time,f1,...,f6``; returns (time (n,), forces (n, 6))."""
    return read_time_series(path, LEG_COLUMNS)


#: The largest wrench a measurement may hold [N, N m]: a micro-vibration simulator's are mN to N.
MAX_WRENCH = 1e6


def read_wrench(path):
    """Read ``time,Fx,...,Mz``; returns (time (n,), wrench (n, 6)).

    A value beyond :data:`MAX_WRENCH` is refused, naming its line and column: no micro-vibration simulator
    measures it, and a transform of it would be inf.
    """
    reader = SeriesReader(path, CHANNELS)
    blocks = list(reader.blocks())
    time, values = np.concatenate([b[0] for b in blocks]), np.concatenate([b[1] for b in blocks])
    bad = np.argwhere(np.abs(values) > MAX_WRENCH)
    if bad.size:
        row, col = (int(v) for v in bad[0])
        raise InputFileError(str(path), f"{values[row, col]:.4g} is beyond any micro-vibration wrench "
                                        f"(|value| <= {MAX_WRENCH:g} N or N m)", line=reader._line_of(row),
                             column=CHANNELS[col])
    return time, values


def write_drive_stream(path, stream, monitor=None) -> None:
    """Write a streamed plan's leg-force commands (forces over the model's ``force_gain``) to ``path`` chunk by
    chunk, atomically (CSV or ``.npy``).

    ``stream`` is a :class:`microvib.planning.ExactPlanStream`; ``monitor``
    (a :class:`microvib.planning.DriveMonitor`), when given, sees every
    chunk first, so a limit it raises leaves no file behind.
    """
    with SeriesWriter(path, LEG_COLUMNS, rows=stream.n) as writer:
        for chunk in stream:
            if monitor is not None:
                monitor.update(chunk.trajectory)
            writer.write(chunk.trajectory.time, force_commands(stream.model, chunk.trajectory.leg_forces))
