"""Time histories in netCDF4, in the layout of Sandia's Rattlesnake controller (what SDynPy's
``read_rattlesnake_output`` opens), written and read with ``netCDF4``.

Rattlesnake streams a test as a netCDF4 file: a global attribute ``sample_rate`` [Hz]; a dimension
``response_channels`` and an unlimited one ``time_samples``; a variable ``time_data`` (response_channels,
time_samples) of float64; and a group ``channels`` holding the channel table, one string per channel in each
of ``node_number``, ``node_direction``, ``unit``, ``channel_type``, ``comment``, ``feedback_device`` (not
empty for a drive: the controller's outputs are recorded as channels too), ``physical_device``, ... (the full
list is :data:`CHANNEL_TABLE`). microvib writes its records so, as :mod:`.channels` names them (the measured
wrench at node 1 in ``X+ .. RZ+``, the drives at nodes 101-106 with ``feedback_device = "microvib drive"``, the
plate's channels at nodes 201-204), and adds the attributes ``start_time`` [s] and ``microvib_kind``. The
record is appended a block at a time along the unlimited dimension (:func:`write_time_netcdf`), so its
length is not bounded by memory; reading is by blocks too.

Reading takes any file of that layout: the columns are matched by the ``comment`` (microvib's column name),
else by direction and unit, else the drives as the six channels with a feedback device in node order
(:func:`~microvib.files.channels.match_columns`).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..errors import InputFileError, MicrovibError, OutputError
from .channels import Channel, column_channel, direction_code, match_columns, normal_unit
from .series import SERIES_BLOCK, SeriesReader

SUFFIXES = (".nc", ".nc4")
#: The channel table's string variables, as Rattlesnake writes them (SDynPy's reader reads most of them).
CHANNEL_TABLE = ("node_number", "node_direction", "comment", "serial_number", "triax_dof", "sensitivity", "unit",
                 "make", "model", "expiration", "physical_device", "physical_channel", "channel_type",
                 "minimum_value", "maximum_value", "coupling", "excitation_source", "excitation", "feedback_device",
                 "feedback_channel", "warning_level", "abort_level")
KINDS = {"N": "force", "N m": "moment", "V": "voltage", "rpm": "speed"}


def is_netcdf(path) -> bool:
    return Path(path).suffix.lower() in SUFFIXES


def _netcdf4():
    try:
        import netCDF4
    except ImportError:
        raise MicrovibError("netCDF files need netCDF4, an optional extra: pip install 'microvib[interchange]'"
                            ) from None
    return netCDF4


def _table_row(channel: Channel, k: int) -> dict:
    row = {name: "" for name in CHANNEL_TABLE}
    row.update(node_number=str(channel.node), node_direction=channel.direction_text, comment=channel.name,
               unit=channel.unit, channel_type=KINDS.get(channel.unit, "general"), physical_device="microvib",
               physical_channel=str(k + 1), make="microvib", sensitivity="1.0")
    if channel.drive:
        row.update(feedback_device="microvib drive", feedback_channel=str(k + 1))
    return row


def write_time_netcdf(path, blocks, columns, *, sample_rate: float, kind: str = "record") -> int:
    """Write a time history given as ``blocks`` (``(time (m,), values (m, k))``, uniformly sampled at
    ``sample_rate``) of ``columns`` to a netCDF4 file in the Rattlesnake layout, block by block; the samples
    written. Nothing appears at ``path`` unless all are."""
    nc = _netcdf4()
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.part")
    channels = [column_channel(c) for c in columns]
    rows = 0
    try:
        with nc.Dataset(str(tmp), "w", format="NETCDF4") as ds:
            ds.createDimension("response_channels", len(channels))
            ds.createDimension("time_samples", None)
            ds.createDimension("num_environments", 1)
            ds.sample_rate = float(sample_rate)
            ds.microvib_kind = kind
            data = ds.createVariable("time_data", "f8", ("response_channels", "time_samples"),
                                     chunksizes=(len(channels), 8192))
            names = ds.createVariable("environment_names", str, ("num_environments",))
            names[0] = "microvib"
            table = ds.createGroup("channels")
            rows_of = [_table_row(c, k) for k, c in enumerate(channels)]
            for name in CHANNEL_TABLE:
                var = table.createVariable(name, str, ("response_channels",))
                for k, row in enumerate(rows_of):
                    var[k] = row[name]
            for t, v in blocks:
                t, v = np.asarray(t, dtype=float), np.asarray(v, dtype=float)
                if rows == 0 and t.size:
                    ds.start_time = float(t[0])
                data[:, rows:rows + t.size] = v.T
                rows += t.size
            if rows == 0:
                raise MicrovibError("nothing to write: the record is empty")
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise OutputError(f"{path}: cannot write: {exc.strerror or exc}") from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return rows


def _strings(ds, source, name, count) -> list[str]:
    group = ds.groups.get("channels")
    if group is None or name not in group.variables:
        return [""] * count
    values = [str(v) for v in np.asarray(group.variables[name][:], dtype=object).ravel()]
    if len(values) != count:
        raise InputFileError(source, f"channels/{name} has {len(values)} entries for {count} channels")
    return values


def netcdf_channels(ds, source) -> list[Channel]:
    """The channel table of an open Rattlesnake-layout file as :class:`~.channels.Channel` s."""
    count = ds.dimensions["response_channels"].size if "response_channels" in ds.dimensions else 0
    nodes, directions = _strings(ds, source, "node_number", count), _strings(ds, source, "node_direction", count)
    units, comments = _strings(ds, source, "unit", count), _strings(ds, source, "comment", count)
    feedback = _strings(ds, source, "feedback_device", count)
    out = []
    for k in range(count):
        digits = "".join(ch for ch in nodes[k] if ch.isdigit())
        try:
            direction = direction_code(directions[k])
        except ValueError:
            raise InputFileError(source, f"channel {k + 1}: node_direction {directions[k]!r} is not one of "
                                         "X+ Y+ Z+ RX+ RY+ RZ+ (or their negatives)") from None
        out.append(Channel(comments[k].strip(), int(digits) if digits else 0, direction, normal_unit(units[k]),
                           drive=bool(feedback[k].strip())))
    return out


class NetcdfSeriesReader(SeriesReader):
    """:class:`~.series.SeriesReader` of a Rattlesnake-layout netCDF4 file, read block by block."""

    def _open(self):
        nc = _netcdf4()
        source = str(self.path)
        try:
            ds = nc.Dataset(source, "r")
        except OSError as exc:
            raise InputFileError(source, f"not a readable netCDF4 file ({exc})") from None
        with ds:
            variable = ds.variables.get("time_data")
            if variable is None or variable.ndim != 2:
                raise InputFileError(source, "no time_data (response_channels, time_samples): not a "
                                             "Rattlesnake-layout record")
            rate = getattr(ds, "sample_rate", None)
            try:
                rate = float(rate)
            except (TypeError, ValueError):
                raise InputFileError(source, f"its sample_rate attribute is {rate!r}, not a rate in Hz") from None
            if not (np.isfinite(rate) and rate > 0):
                raise InputFileError(source, f"its sample_rate attribute is {rate!r}, not a positive rate in Hz")
            channels = netcdf_channels(ds, source)
            if len(channels) != variable.shape[0]:
                raise InputFileError(source, f"time_data has {variable.shape[0]} channels, the channel table "
                                             f"{len(channels)}")
            self.channels = channels
            self._picks = match_columns(self.path, channels, self.columns)
            self._rate, self._start = rate, float(getattr(ds, "start_time", 0.0))
            rows = variable.shape[1]
        return rows, self._start + np.arange(2) / rate, self._start + (rows - 1) / rate

    def _line_of(self, row):
        return row + 1

    def _raw_blocks(self, size):
        size = max(1, min(size, SERIES_BLOCK))
        with _netcdf4().Dataset(str(self.path), "r") as ds:
            data = ds.variables["time_data"]
            for s in range(0, self.rows, size):
                e = min(self.rows, s + size)
                block = np.ma.filled(data[:, s:e], np.nan).astype(float)
                values = np.column_stack([sign * block[i] for i, sign in self._picks])
                bad = np.argwhere(~np.isfinite(values))
                if bad.size:
                    r, c = bad[0]
                    raise InputFileError(str(self.path), f"time_data sample {s + int(r) + 1} of {self.columns[c]} "
                                                         "is not finite", line=s + int(r) + 1, column=self.columns[c])
                yield s, np.column_stack([self._start + np.arange(s, e) / self._rate, values])
