"""CSV files in and out (the edge of the package).

Readers name the file, line and column of every problem. Writers write to a
temporary file beside the target and rename it into place, so that no
partial output file is ever left behind.
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import tempfile
from importlib import resources
from pathlib import Path

import numpy as np

from .errors import InputFileError
from .targets import CHANNELS, DEFAULT_PHASES_DEG, SampledTarget, ToneTable

DEFAULT_TARGET_NAME = "table4_tones.csv"
LEG_COLUMNS = tuple(f"f{i}" for i in range(1, 7))
UNIFORM_RTOL = 1e-6


def _read_rows(path, required, optional=()):
    """Header and float rows of a CSV file; errors name file, line and column."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise InputFileError(str(path), "file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputFileError(str(path), f"cannot read: {exc}") from None
    rows = [(i + 1, r) for i, r in enumerate(csv.reader(text.splitlines()))
            if r and not r[0].lstrip().startswith("#") and any(c.strip() for c in r)]
    if not rows:
        raise InputFileError(str(path), "the file is empty (expected a header line " + ",".join(required) + ")")
    header_line, header = rows[0]
    header = [h.strip() for h in header]
    for name in required:
        if name not in header:
            raise InputFileError(str(path), f"missing column {name!r} (header has {', '.join(header)})",
                                 line=header_line)
    for name in header:
        if name not in required and name not in optional:
            raise InputFileError(str(path), "unknown column (expected " + ", ".join(required + tuple(optional)) + ")",
                                 line=header_line, column=name)
    if len(set(header)) != len(header):
        raise InputFileError(str(path), "duplicate column names", line=header_line)
    if len(rows) < 2:
        raise InputFileError(str(path), "no data rows after the header", line=header_line)
    data = np.empty((len(rows) - 1, len(header)))
    lines = np.empty(len(rows) - 1, dtype=int)
    for k, (line, row) in enumerate(rows[1:]):
        if len(row) != len(header):
            raise InputFileError(str(path), f"expected {len(header)} values, got {len(row)}", line=line)
        lines[k] = line
        for j, cell in enumerate(row):
            try:
                value = float(cell)
            except ValueError:
                raise InputFileError(str(path), f"not a number: {cell.strip()!r}", line=line,
                                     column=header[j]) from None
            if not math.isfinite(value):
                raise InputFileError(str(path), f"value must be finite, got {cell.strip()!r}", line=line,
                                     column=header[j])
            data[k, j] = value
    return header, data, lines


def _uniform_time(path, time, lines, sample_rate_name="time"):
    if time.size < 2:
        raise InputFileError(str(path), "need at least two samples", line=int(lines[0]))
    step = np.diff(time)
    dt = (time[-1] - time[0]) / (time.size - 1)
    if dt <= 0:
        raise InputFileError(str(path), "time must increase", line=int(lines[1]), column=sample_rate_name)
    bad = np.nonzero(np.abs(step - dt) > UNIFORM_RTOL * dt)[0]
    if bad.size:
        k = int(bad[0]) + 1
        raise InputFileError(str(path), f"time is not uniformly sampled: step {step[k - 1]:.9g} s here, "
                                        f"{dt:.9g} s on average", line=int(lines[k]), column=sample_rate_name)
    return dt


def read_tone_table(path) -> ToneTable:
    """Read a tone table ``frequency_hz,Fx,...,Mz[,phase_Fx,...,phase_Mz]`` (phases in degrees).

    Without phase columns the phases are :data:`~microvib.targets.DEFAULT_PHASES_DEG`
    (Fy lags Fx by 90 deg, My lags Mx by 90 deg, the rest 0).
    """
    phase_cols = tuple(f"phase_{c}" for c in CHANNELS)
    header, data, lines = _read_rows(path, ("frequency_hz",) + CHANNELS, phase_cols)
    col = {name: j for j, name in enumerate(header)}
    freqs = data[:, col["frequency_hz"]]
    for k, f in enumerate(freqs):
        if f <= 0:
            raise InputFileError(str(path), f"frequency must be positive, got {f:g}", line=int(lines[k]),
                                 column="frequency_hz")
    _, first = np.unique(freqs, return_index=True)
    if first.size != freqs.size:
        dup = sorted(set(range(freqs.size)) - set(first.tolist()))[0]
        raise InputFileError(str(path), f"frequency {freqs[dup]:g} Hz appears twice", line=int(lines[dup]),
                             column="frequency_hz")
    amps = data[:, [col[c] for c in CHANNELS]]
    for k, c in zip(*np.nonzero(amps < 0)):
        raise InputFileError(str(path), "amplitude must not be negative (use the phase)", line=int(lines[k]),
                             column=CHANNELS[c])
    given = [c for c in phase_cols if c in col]
    if given and len(given) != 6:
        missing = [c for c in phase_cols if c not in col][0]
        raise InputFileError(str(path), f"missing column {missing!r}: give all six phase columns or none",
                             line=1)
    if given:
        phases = np.deg2rad(data[:, [col[c] for c in phase_cols]])
    else:
        phases = np.tile(np.deg2rad(DEFAULT_PHASES_DEG), (freqs.size, 1))
    return ToneTable(freqs, amps, phases)


def _read_time_series(path, columns):
    """Uniformly sampled ``time`` plus ``columns``: (time (n,), values (n, k))."""
    header, data, lines = _read_rows(path, ("time",) + tuple(columns))
    col = {name: j for j, name in enumerate(header)}
    time = data[:, col["time"]]
    _uniform_time(path, time, lines)
    return time, data[:, [col[c] for c in columns]]


def read_sampled_target(path) -> SampledTarget:
    """Read a time series ``time,Fx,...,Mz``, uniformly sampled."""
    time, values = _read_time_series(path, CHANNELS)
    return SampledTarget(time - time[0], values)


def read_target(path):
    """A tone table or a time series, told apart by the first column."""
    if path is None:
        return default_target()
    try:
        first = Path(path).read_text().lstrip().split("\n", 1)[0]
    except FileNotFoundError:
        raise InputFileError(str(path), "file not found") from None
    if first.split(",")[0].strip() == "time":
        return read_sampled_target(path)
    return read_tone_table(path)


def default_target() -> ToneTable:
    """The paper's Table 4 with the default phases."""
    with resources.as_file(resources.files("microvib.data").joinpath(DEFAULT_TARGET_NAME)) as p:
        return read_tone_table(p)


def read_drive(path):
    """Read ``time,f1,...,f6``; returns (time (n,), forces (n, 6))."""
    return _read_time_series(path, LEG_COLUMNS)


def read_wrench(path):
    """Read ``time,Fx,...,Mz``; returns (time (n,), wrench (n, 6))."""
    return _read_time_series(path, CHANNELS)


@contextlib.contextmanager
def atomic_output(path, mode="w"):
    """Open a temporary file beside ``path``; rename it into place only on success."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
    try:
        with os.fdopen(fd, mode) as fh:
            yield fh
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def write_columns(path, names, time, values, *, precision=17):
    """Write ``time`` and ``values`` (n, k) as CSV with the given header, atomically."""
    table = np.column_stack([time, values])
    with atomic_output(path) as fh:
        fh.write(",".join(("time",) + tuple(names)) + "\n")
        np.savetxt(fh, table, delimiter=",", fmt=f"%.{precision}g")


def write_json(path, obj):
    with atomic_output(path) as fh:
        json.dump(obj, fh, indent=2)
        fh.write("\n")


def sidecar(path) -> Path:
    """The JSON file that travels with a CSV output: ``DRIVE.csv`` -> ``DRIVE.json``."""
    return Path(path).with_suffix(".json")
