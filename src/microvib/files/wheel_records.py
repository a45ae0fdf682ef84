"""A wheel's records from a force table: time histories of the forces and moments, with the wheel's speed.

Format (CSV, one record per file)::

    # speed_rpm = 1500               <- constant speed: a header comment, or a sidecar RECORD.toml
    time,Fx,Fy,Fz,Mx,My,Mz           <- Mz may be missing (five-channel tables)
    0.0000,0.0123,...

with the speed given in one of three ways:

* constant over the file: a ``# speed_rpm = ...`` comment before the header, or ``speed_rpm = ...`` in a
  sidecar TOML file named after the record with ``.toml`` added (``w1500.csv.toml``);
* a ``speed_rpm`` column (a run-up or run-down, monotonic);
* a ``tacho`` column: a once-per-revolution pulse train (any two levels; rising edges count).

A record may also be a UFF 58 file (``.uff``, ``.unv``) or a Rattlesnake-layout netCDF4 file (``.nc``,
``.nc4``), its wrench found by name or by direction and unit (:mod:`.channels`), its ``speed_rpm`` or
``tacho`` channel by name (microvib writes them at nodes 301 and 302) or by the file's ``.channels.toml``; a
constant speed then comes from the sidecar (``w1500.uff.toml``), and a problem's "line" is the sample's number,
from 1.

Forces in N and moments in N m, in the table's frame about the table's origin; the spin axis and the
wheel's centre in that frame are given to the fit (:func:`microvib.disturbance.wheel_fit.fit_wheel`).
Every problem names the file, and the line where there is one: a gap in time, a value that is not finite,
a speed that reverses in a run, a tachometer that misses pulses, records of different sample rates.
"""

from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.interpolate import make_smoothing_spline
from scipy.integrate import cumulative_trapezoid

from ..errors import InputFileError
from .textfile import csv_header, csv_rows, read_text, text_lines

RECORD_CHANNELS = ("Fx", "Fy", "Fz", "Mx", "My", "Mz")
_OPTIONAL = ("Mz", "speed_rpm", "tacho")
#: Relative step tolerance of a uniform time column.
TIME_RTOL = 1e-6
#: A speed column may step back by this fraction of its span (measurement noise) before it counts as reversing.
SPEED_REVERSAL = 0.005
#: A tachometer interval longer than this many times its neighbours' median is a missed pulse.
MISSED_PULSE = 1.5
_SPEED_COMMENT = re.compile(r"^\s*#\s*speed_rpm\s*[=:]\s*([^\s#]+)")
RPM = 2 * np.pi / 60.0


@dataclass(frozen=True)
class WheelRecord:
    """One record: ``wrench`` (n, 6) in the table's frame about its origin (``Mz`` NaN when not measured),
    ``speed`` (n,) [rad/s] and ``angle`` (n,) [rad] of the wheel; ``steady`` for a constant-speed file."""

    path: str
    time: np.ndarray
    wrench: np.ndarray
    speed: np.ndarray
    angle: np.ndarray
    steady: bool

    @property
    def rate(self) -> float:
        return 1.0 / (self.time[1] - self.time[0])

    @property
    def has_axial_moment(self) -> bool:
        return bool(np.all(np.isfinite(self.wrench[:, 5])))


#: Exchange files a record may be (read through :class:`~.series.SeriesReader`).
EXCHANGE_SUFFIXES = (".uff", ".unv", ".nc", ".nc4")


def stated_speed(path: Path):
    """The constant speed [rpm] stated in a header comment or a sidecar, or None."""
    for number, text in ([] if path.suffix.lower() in EXCHANGE_SUFFIXES else text_lines(path)):
        if text.strip() and not text.lstrip().startswith("#"):
            break
        match = _SPEED_COMMENT.match(text)
        if match:
            try:
                return float(match.group(1)), number
            except ValueError:
                raise InputFileError(str(path), f"speed_rpm is not a number: {match.group(1)!r}",
                                     line=number) from None
    sidecar = Path(str(path) + ".toml")
    if sidecar.is_file():
        try:
            value = tomllib.loads(read_text(sidecar)).get("speed_rpm")
        except tomllib.TOMLDecodeError as exc:
            raise InputFileError(str(sidecar), f"not TOML: {exc}") from None
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise InputFileError(str(sidecar), f"speed_rpm must be a number, got {value!r}")
        return float(value), None
    return None


def _table(path: Path, header_line: int, header):
    """The data rows (m, columns) and their line numbers; the slow reader runs only to name a bad cell."""
    try:
        data = np.loadtxt(path, delimiter=",", comments="#", skiprows=header_line, ndmin=2,
                          encoding="utf-8-sig")
        if data.shape[1] == len(header) and np.all(np.isfinite(data)):
            lines = [n for n, _ in csv_rows(path, (t for _, t in text_lines(path, header_line)))]
            return data, np.asarray(lines) + header_line
    except ValueError:
        pass
    for line, cells in csv_rows(path, (t for _, t in text_lines(path, header_line))):
        line += header_line
        if len(cells) != len(header):
            raise InputFileError(str(path), f"expected {len(header)} values, got {len(cells)}", line=line)
        for name, cell in zip(header, cells):
            try:
                value = float(cell)
            except ValueError:
                raise InputFileError(str(path), f"not a number: {cell.strip()!r}", line=line, column=name) from None
            if not np.isfinite(value):
                raise InputFileError(str(path), f"value must be finite, got {cell.strip()!r}", line=line,
                                     column=name)
    raise InputFileError(str(path), "cannot read the rows as numbers")


def _tacho_angle(path, time, pulses, lines):
    """Wheel angle and speed from a once-per-revolution pulse train, and the rows between its first and last pulse."""
    level = 0.5 * (pulses.min() + pulses.max())
    high = pulses > level
    rises = np.nonzero(~high[:-1] & high[1:])[0]
    if pulses.max() == pulses.min() or rises.size < 4:
        raise InputFileError(str(path), f"the tacho column has {rises.size} pulses; at least 4 are needed",
                             column="tacho")
    a, b = pulses[rises], pulses[rises + 1]
    edges = time[rises] + (level - a) / (b - a) * (time[rises + 1] - time[rises])
    interval = np.diff(edges)
    for k in range(interval.size):
        around = interval[max(k - 3, 0):k + 4]
        if interval[k] > MISSED_PULSE * np.median(around) or (k > 0 and interval[k] < interval[k - 1] / MISSED_PULSE
                                                             and interval[k] < np.median(around) / MISSED_PULSE):
            raise InputFileError(str(path), f"the tachometer missed a pulse (or gave an extra one): interval "
                                            f"{interval[k]:.6g} s here against {np.median(around):.6g} s around it",
                                 line=int(lines[rises[k + 1] + 1]), column="tacho")
    keep = (time >= edges[0]) & (time <= edges[-1])
    # each edge is known to within a sample (a pulse is a step between two samples): a smoothing spline
    # (its smoothing chosen by generalised cross-validation) follows the wheel's smooth speed, not that jitter
    angle = make_smoothing_spline(edges, 2 * np.pi * np.arange(edges.size))
    return angle(time[keep]), angle.derivative()(time[keep]), keep


def _exchange_table(path: Path):
    """``(header, data, sample numbers)`` of a UFF 58 or netCDF record: Fx..My, and Mz, speed_rpm and tacho where
    the file holds them."""
    from .channels import match_columns
    from .series import SeriesReader

    required = SeriesReader(path, RECORD_CHANNELS[:5])
    picks = match_columns(path, required.channels, _OPTIONAL, optional=_OPTIONAL)
    header = ["time", *RECORD_CHANNELS[:5], *(n for n, p in zip(_OPTIONAL, picks) if p is not None)]
    reader = SeriesReader(path, header[1:])
    data = np.concatenate([np.column_stack([t, v]) for t, v in reader.blocks()])
    return header, data, np.arange(1, data.shape[0] + 1)


def _csv_table(path: Path):
    """``(header, data, line numbers, header line)`` of a CSV record, its columns checked."""
    header_line, header = csv_header(path, ("time",) + RECORD_CHANNELS)
    header = [h.strip() for h in header]
    for name in ("time",) + RECORD_CHANNELS[:5]:
        if name not in header:
            raise InputFileError(str(path), f"missing column {name!r} (header has {', '.join(header)})",
                                 line=header_line)
    for name in header:
        if name not in ("time",) + RECORD_CHANNELS + _OPTIONAL:
            raise InputFileError(str(path), "unknown column (expected time, Fx..Mz, and speed_rpm or tacho)",
                                 line=header_line, column=name)
    if len(set(header)) != len(header):
        raise InputFileError(str(path), "duplicate column names", line=header_line)
    data, lines = _table(path, header_line, header)
    return header, data, lines, header_line


def read_record(path) -> WheelRecord:
    """Read one record (see the module's format); raises :class:`InputFileError` naming file and line."""
    path = Path(path)
    if not path.is_file():
        raise InputFileError(str(path), "file not found" if not path.exists() else "not a file")
    if path.suffix.lower() in EXCHANGE_SUFFIXES:
        (header, data, lines), header_line = _exchange_table(path), None
    else:
        header, data, lines, header_line = _csv_table(path)
    if data.shape[0] < 16:
        raise InputFileError(str(path), f"only {data.shape[0]} samples; a record needs many revolutions")
    col = {name: data[:, header.index(name)] for name in header}
    time = col["time"]
    step = np.diff(time)
    dt = np.median(step)
    bad = np.nonzero(np.abs(step - dt) > max(TIME_RTOL * dt, 1e-12))[0]
    if not dt > 0 or bad.size:
        k = int(bad[0]) if bad.size else 0
        raise InputFileError(str(path), f"time is not uniformly sampled (a gap or a repeat): step {step[k]:.9g} s "
                                        f"here, {dt:.9g} s elsewhere", line=int(lines[k + 1]), column="time")
    wrench = np.stack([col.get(name, np.full(time.size, np.nan)) for name in RECORD_CHANNELS], axis=1)
    stated = stated_speed(path)
    given = [name for name in ("speed_rpm", "tacho") if name in col] + (["a stated speed"] if stated else [])
    if len(given) != 1:
        raise InputFileError(str(path), "the wheel's speed must be given once: a '# speed_rpm = ...' comment "
                                        "or sidecar (constant), a speed_rpm column or a tacho column; "
                             + (f"found {' and '.join(given)}" if given else "found none"), line=header_line)
    if stated:
        rpm, line = stated
        if not rpm > 0:
            raise InputFileError(str(path), f"speed_rpm must be positive, got {rpm!r}", line=line)
        speed = np.full(time.size, rpm * RPM)
        return WheelRecord(str(path), time, wrench, speed, speed * (time - time[0]), True)
    if "tacho" in col:
        angle, speed, keep = _tacho_angle(path, time, col["tacho"], lines)
        time, wrench = time[keep], wrench[keep]
    else:
        speed = col["speed_rpm"] * RPM
        if np.any(speed <= 0):
            k = int(np.argmax(speed <= 0))
            raise InputFileError(str(path), "speed must be positive", line=int(lines[k]), column="speed_rpm")
        span = max(np.ptp(speed), 1e-12 * speed.max())
        sign = np.sign(speed[-1] - speed[0]) or 1.0
        back = sign * (speed - (np.maximum.accumulate(speed) if sign > 0 else np.minimum.accumulate(speed)))
        if np.any(back < -SPEED_REVERSAL * span):
            k = int(np.argmax(back < -SPEED_REVERSAL * span))
            raise InputFileError(str(path), "the speed is not monotonic: it reverses here in a "
                                            + ("run-up" if sign > 0 else "run-down"), line=int(lines[k]),
                                 column="speed_rpm")
        angle = cumulative_trapezoid(speed, time, initial=0.0)
    steady = np.ptp(speed) <= 1e-3 * np.mean(speed)
    return WheelRecord(str(path), time, wrench, speed, angle, bool(steady))


def read_records(paths) -> list[WheelRecord]:
    """Read records that belong together: one sample rate and one set of channels for all."""
    records = [read_record(p) for p in paths]
    if not records:
        raise InputFileError("records", "no record files given")
    first = records[0]
    for rec in records[1:]:
        if abs(rec.rate - first.rate) > 1e-6 * first.rate:
            raise InputFileError(rec.path, f"sampled at {rec.rate:.6g} Hz, but {first.path} at {first.rate:.6g} Hz; "
                                           "records fitted together must share one sample rate")
        if rec.has_axial_moment != first.has_axial_moment:
            raise InputFileError(rec.path, "has " + ("an" if rec.has_axial_moment else "no") + " Mz column, "
                                 f"{first.path} " + ("has" if first.has_axial_moment else "has not")
                                 + "; give records with the same channels")
    return records


def write_record(path, time, wrench, *, speed_rpm=None, speed=None, tacho=None, axial_moment=True) -> None:
    """Write a record in the module's format (constant ``speed_rpm``, or a ``speed`` [rad/s] or ``tacho`` column)."""
    from .output import atomic_output

    columns = ["time"] + list(RECORD_CHANNELS[:6 if axial_moment else 5])
    data = [np.asarray(time)[:, None], np.asarray(wrench)[:, :len(columns) - 1]]
    if speed is not None:
        columns.append("speed_rpm")
        data.append(np.asarray(speed)[:, None] / RPM)
    if tacho is not None:
        columns.append("tacho")
        data.append(np.asarray(tacho)[:, None])
    head = (f"# speed_rpm = {speed_rpm:.10g}\n" if speed_rpm is not None else "") + ",".join(columns)
    with atomic_output(Path(path)) as tmp:
        np.savetxt(tmp, np.concatenate(data, axis=1), delimiter=",", fmt="%.9g", header=head, comments="")
