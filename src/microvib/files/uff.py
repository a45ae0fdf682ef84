"""Universal File Format dataset 58: time histories and frequency responses, written and read with ``pyuff``.

UFF 58 ("function at nodal DOF") is what modal packages and SDynPy (``readuff``) exchange: one record per
function, each with its response point and direction, its reference point and direction (for a response
function), its abscissa and its units (a specific data type and the length and force exponents, with a
label). microvib writes its records **binary, in float64** (58b: the numbers exact), as
:mod:`.channels` names them:

* a **time history** (a drive, a measured wrench, a plate's channels): one record per channel (function type
  1, time response), its abscissa in s; the wrench as reaction force (data type 9) in N or N m (length
  exponent 1), a leg's drive as excitation force (13) in N, or in V (data type 1, general, labelled V). A record
  of more than :data:`SEGMENT_ROWS` samples is written as consecutive records of that many, each starting
  where the last ended (a 10-minute 20 kHz play is 46 records a channel): the file is written a segment at a
  time and the record stays a valid UFF 58, which microvib reads back as one;
* an **identified response** (``FRF.npz``): 36 frequency response functions (type 4, complex) from each leg
  (reference node 101-106) to each wrench axis (node 1), N/N and N m/N (or per V), their abscissa in Hz;
  each wrench axis' multiple coherence (type 6, coherence, with no reference node: pyuff writes no type 26);
  and each element's standard error (type 0, general, real,
  ID line 2 ``standard error``).

Reading takes any UFF 58 file with those quantities in it, written by anyone: the channels are matched as
:func:`~microvib.files.channels.match_columns` says, the units checked, the abscissa checked uniform.
A file that is not UFF 58, or a record that cannot be what it claims, is refused naming the record and the
field.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np

from ..errors import InputFileError, MicrovibError, OutputError
from .channels import Channel, column_channel, match_columns, normal_unit
from .series import SeriesReader

SUFFIXES = (".uff", ".unv")
#: Samples in one UFF record of a long time history (2 MB of float64): longer ones are written in segments.
#: pyuff builds a record's bytes one value at a time, about ten times the record's size at its peak (20 MB
#: for one of 2^18 samples): in segments of 2^20 an export of 6.4 million samples peaked at 460 MiB, of 2^18
#: at 187 MiB (docs/by-hand/export_memory.py measures it).
SEGMENT_ROWS = 1 << 18
_BLANK = {"orddenom_spec_data_type": 0, "orddenom_len_unit_exp": 0, "orddenom_force_unit_exp": 0,
          "orddenom_temp_unit_exp": 0, "orddenom_axis_units_lab": "NONE", "z_axis_spec_data_type": 0,
          "z_axis_len_unit_exp": 0, "z_axis_force_unit_exp": 0, "z_axis_temp_unit_exp": 0,
          "z_axis_axis_units_lab": "NONE", "abscissa_len_unit_exp": 0, "abscissa_force_unit_exp": 0,
          "abscissa_temp_unit_exp": 0, "ordinate_temp_unit_exp": 0, "ver_num": 0, "load_case_id": 0,
          "ref_ent_name": "NONE", "id3": "", "id4": "", "id5": ""}


def is_uff(path) -> bool:
    return Path(path).suffix.lower() in SUFFIXES


def _pyuff():
    try:
        import pyuff
    except ImportError:
        raise MicrovibError("UFF files need pyuff, an optional extra: pip install 'microvib[interchange]'") from None
    return pyuff


def _quantity(unit: str, drive: bool) -> dict:
    """A unit's UFF data characteristics: specific data type, length and force exponents, label."""
    if unit == "N":
        return {"spec": 13 if drive else 9, "length": 0, "force": 1, "label": "N"}
    if unit == "N m":
        return {"spec": 13 if drive else 9, "length": 1, "force": 1, "label": "N m"}
    if unit == "rpm":
        return {"spec": 19, "length": 0, "force": 0, "label": "rpm"}
    return {"spec": 1, "length": 0, "force": 0, "label": unit}


def _record(channel: Channel, x, data, *, function: int, abscissa: str, id2: str = "", reference=None,
            over: str | None = None) -> dict:
    q = _quantity(channel.unit, channel.drive)
    fields = dict(_BLANK, binary=1, func_type=function, id1=channel.name, id2=id2, rsp_ent_name=channel.name,
                  rsp_node=channel.node, rsp_dir=channel.direction, ref_node=0, ref_dir=0, data=data, x=x,
                  abscissa_spec_data_type=17 if abscissa == "s" else 18, abscissa_axis_units_lab=abscissa,
                  ordinate_spec_data_type=q["spec"], ordinate_len_unit_exp=q["length"],
                  ordinate_force_unit_exp=q["force"], ordinate_axis_units_lab=q["label"])
    if reference is not None:
        r = _quantity(reference.unit, True)
        fields.update(ref_ent_name=reference.name, ref_node=reference.node, ref_dir=reference.direction,
                      orddenom_spec_data_type=r["spec"], orddenom_len_unit_exp=r["length"],
                      orddenom_force_unit_exp=r["force"], orddenom_axis_units_lab=r["label"])
    if over is not None:
        fields["ordinate_axis_units_lab"] = over
    return _pyuff().prepare_58(**fields)


class _Output:
    """Records written to a temporary file beside ``path``, moved into place only when all are written.

    Each batch of records is written by pyuff to a file of its own, then appended to the output (a UFF file is
    its datasets one after another): pyuff reads the whole of a file it writes to on every write (to index its
    datasets), so writing a long record's segments into one file would hold ever more of it in memory."""

    def __init__(self, path):
        self.path = Path(path)
        self.tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.part")
        self.batch = self.path.with_name(f".{self.path.name}.{os.getpid()}.batch")

    def __enter__(self):
        try:
            self.tmp.unlink(missing_ok=True)
            self.tmp.touch()
        except OSError as exc:
            raise OutputError(f"{self.path}: cannot write: {exc.strerror or exc}") from None
        return self

    def add(self, records) -> None:
        try:
            self.batch.unlink(missing_ok=True)
            self.batch.touch()          # records are only ever added: pyuff's "overwrite" of a binary record
            _pyuff().UFF(str(self.batch)).write_sets(records, mode="add")   # reopens the file, loses its header
            with open(self.batch, "rb") as part, open(self.tmp, "ab") as whole:
                shutil.copyfileobj(part, whole, 1 << 20)
        except OSError as exc:
            raise OutputError(f"{self.path}: cannot write: {exc.strerror or exc}") from None
        finally:
            self.batch.unlink(missing_ok=True)

    def __exit__(self, kind, value, tb):
        if kind is None:
            try:
                os.replace(self.tmp, self.path)
            except OSError as exc:
                self.tmp.unlink(missing_ok=True)
                raise OutputError(f"{self.path}: cannot write: {exc.strerror or exc}") from None
        else:
            self.tmp.unlink(missing_ok=True)
        return False


def write_time_uff(path, blocks, columns, *, segment: int = SEGMENT_ROWS) -> int:
    """Write a time history given as ``blocks`` (an iterable of ``(time (m,), values (m, k))``) of ``columns``
    to a UFF 58 file, a segment of ``segment`` samples at a time; the samples written."""
    channels = [column_channel(c) for c in columns]
    pending_t, pending_v, rows = [], [], 0

    def flush(out):
        t, v = np.concatenate(pending_t), np.concatenate(pending_v)
        out.add([_record(ch, t, np.ascontiguousarray(v[:, k]), function=1, abscissa="s")
                 for k, ch in enumerate(channels)])
        pending_t.clear()
        pending_v.clear()

    with _Output(path) as out:
        held = 0
        for t, v in blocks:
            t, v = np.asarray(t, dtype=float), np.asarray(v, dtype=float)
            while t.size:
                take = min(t.size, segment - held)
                pending_t.append(t[:take])
                pending_v.append(v[:take])
                held += take
                rows += take
                t, v = t[take:], v[take:]
                if held == segment:
                    flush(out)
                    held = 0
        if held:
            flush(out)
        if rows == 0:
            raise MicrovibError("nothing to write: the record is empty")
    return rows


def write_frf_uff(path, arrays: dict, *, drive_unit: str = "N") -> int:
    """Write an identified response (``FRF.npz``'s arrays) to a UFF 58 file; the records written."""
    f = np.asarray(arrays["frequency_hz"], dtype=float)
    H = np.asarray(arrays["H"])
    outputs = [column_channel(c) for c in ("Fx", "Fy", "Fz", "Mx", "My", "Mz")]
    drives = [Channel(f"{'f' if drive_unit == 'N' else 'u'}{j + 1}", 101 + j, 0, drive_unit, drive=True)
              for j in range(H.shape[2])]
    finite = np.all(np.isfinite(H), axis=(1, 2)) & (f > 0)
    f = f[finite]
    records = []
    for i, out in enumerate(outputs):
        for j, ref in enumerate(drives):
            records.append(_record(out, f, np.ascontiguousarray(H[finite, i, j]), function=4, abscissa="Hz",
                                   reference=ref))
    if "coherence" in arrays:
        C = np.asarray(arrays["coherence"], dtype=float)[finite]
        for i, out in enumerate(outputs):
            records.append(_record(out, f, np.ascontiguousarray(C[:, i]), function=6, abscissa="Hz",
                                   id2="multiple coherence", over="NONE"))
    if "standard_error" in arrays:
        E = np.asarray(arrays["standard_error"], dtype=float)[finite]
        for i, out in enumerate(outputs):
            for j, ref in enumerate(drives):
                records.append(_record(out, f, np.ascontiguousarray(E[:, i, j]), function=0, abscissa="Hz",
                                       id2="standard error", reference=ref))
    with _Output(path) as sink:
        sink.add(records)
    return len(records)


# --- reading ---------------------------------------------------------------------------------------------


def read_uff(path) -> list[dict]:
    """The UFF 58 records of ``path`` (pyuff's dictionaries, with ``number``: the record's position from 1)."""
    source = str(path)
    p = Path(path)
    if not p.is_file():
        raise InputFileError(source, "UFF file not found" if not p.exists() else "not a file")
    with open(p, "rb") as fh:         # pyuff drops a record cut short without a word: a dataset ends with -1
        fh.seek(max(0, p.stat().st_size - 256))
        tail = fh.read().rstrip()
    if tail and not tail.endswith(b"    -1"):
        raise InputFileError(source, "does not end with the -1 that closes a UFF dataset: the file is truncated, "
                                     "or not UFF")
    try:
        sets = _pyuff().UFF(source).read_sets()
    except MicrovibError:
        raise
    except Exception as exc:  # noqa: BLE001 - pyuff's parser raises what the bytes make it raise
        raise InputFileError(source, "not a readable UFF file: " + " ".join(f"{type(exc).__name__}: {exc}".split())
                             ) from None
    sets = [sets] if isinstance(sets, dict) else list(sets or [])
    records = []
    for k, record in enumerate(sets, start=1):
        if record.get("type") == 58:
            records.append(dict(record, number=k))
    if not records:
        raise InputFileError(source, "holds no dataset 58 (function at nodal DOF)")
    return records


def _unit(record: dict, numerator: bool = True) -> str:
    """The record's unit: its units label where it has one (``lbf in`` stays ``lbf in``: the exponents give the
    quantity, not the unit system), else from the data type and the exponents (9 or 13 with force exponent 1:
    N, or N m with length exponent 1)."""
    prefix = "ordinate" if numerator else "orddenom"
    label = normal_unit(record.get(f"{prefix}_axis_units_lab", "") or "")
    if label and label.upper() != "NONE":
        return label
    spec = int(record.get(f"{prefix}_spec_data_type", 0) or 0)
    length, force = int(record.get(f"{prefix}_len_unit_exp", 0) or 0), int(record.get(f"{prefix}_force_unit_exp", 0)
                                                                         or 0)
    if spec in (9, 13) and force == 1:
        return "N" if length == 0 else "N m" if length == 1 else label
    if spec == 19:
        return "rpm"
    return label or "?"


def _channel(record: dict) -> Channel:
    name = str(record.get("rsp_ent_name", "") or "").strip()
    if not name or name.upper() == "NONE":
        name = str(record.get("id1", "") or "").strip()
    unit = _unit(record)
    spec = int(record.get("ordinate_spec_data_type", 0) or 0)
    return Channel(name, int(record.get("rsp_node", 0) or 0), int(record.get("rsp_dir", 0) or 0), unit,
                   drive=spec == 13 or (unit == "V"))


def _checked_data(source, record, complex_ok=False) -> tuple[np.ndarray, np.ndarray]:
    x, y = np.asarray(record.get("x", []), dtype=float), np.asarray(record.get("data", []))
    where = f"record {record['number']} ({_channel(record).name or 'unnamed'})"
    if y.ndim != 1 or x.shape != y.shape or x.size < 2:
        raise InputFileError(source, f"{where}: its abscissa and data must be two equal vectors of at least two "
                                     f"values, got {x.shape} and {y.shape}")
    if np.iscomplexobj(y) and not complex_ok:
        raise InputFileError(source, f"{where}: holds complex values where a time history is real")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        k = int(np.flatnonzero(~(np.isfinite(x) & np.isfinite(y)))[0])
        raise InputFileError(source, f"{where}: value {k + 1} is not finite")
    return x, y


class UffSeriesReader(SeriesReader):
    """:class:`~.series.SeriesReader` of a UFF 58 file's time histories (function type 1), its channels
    matched to the columns asked for (:func:`~.channels.match_columns`); a channel written as consecutive
    records is read as one."""

    def _open(self):
        source = str(self.path)
        records = [r for r in read_uff(self.path) if int(r.get("func_type", 0)) == 1]
        if not records:
            raise InputFileError(source, "holds no time history (UFF 58 of function type 1)")
        keys, segments = [], {}
        for r in records:
            ch = _channel(r)
            x, y = _checked_data(source, r)
            key = (ch.name, ch.node, ch.direction, 0)
            while key in segments and x[0] <= segments[key][1][-1][1][-1]:
                key = key[:3] + (key[3] + 1,)   # not the next segment of that channel: another channel like it
            if key not in segments:
                keys.append(key)
                segments[key] = (ch, [])
            if int(r.get("abscissa_spec_data_type", 17) or 17) not in (0, 17):
                raise InputFileError(source, f"record {r['number']} ({ch.name}): its abscissa is not time (data "
                                             f"type {r.get('abscissa_spec_data_type')}, 17 is time)")
            segments[key][1].append((float(x[0]), x, y))
        channels = [segments[k][0] for k in keys]
        self.channels = channels
        picks = match_columns(self.path, channels, self.columns)
        series = []
        for key in keys:
            parts = sorted(segments[key][1], key=lambda p: p[0])
            series.append((np.concatenate([p[1] for p in parts]), np.concatenate([p[2] for p in parts]).real))
        t0 = series[picks[0][0]][0]
        for (index, _), column in zip(picks, self.columns):
            t = series[index][0]
            if t.shape != t0.shape or np.max(np.abs(t - t0)) > 1e-9 * max(abs(t0[-1]), 1.0):
                raise InputFileError(source, f"{column} (channel {channels[index].name or index + 1}) is sampled at "
                                             "other times than the first column asked for")
        self._array = np.column_stack([t0] + [sign * series[i][1] for i, sign in picks])
        return self._array.shape[0], self._array[:2, 0], float(self._array[-1, 0])

    def _line_of(self, row):
        return row + 1

    def _raw_blocks(self, size):
        for s in range(0, self.rows, size):
            yield s, self._array[s:s + size]


def read_frf_uff(path) -> dict:
    """An identified response from a UFF 58 file's frequency response functions (type 4): ``frequency_hz``
    (f,), ``H`` (f, 6, 6) from each of six references (by name ``f1..f6``/``u1..u6``, else in node order) to
    each wrench axis (by direction and unit, a negative direction flipping the sign), ``coherence`` (f, 6)
    where the file holds each axis' multiple coherence (type 6 with no reference node), and ``standard_error``
    (f, 6, 6) where it holds each element's (type 0, ID line 2 ``standard error``, as microvib writes them)."""
    source = str(path)
    records = read_uff(path)
    frfs = [r for r in records if int(r.get("func_type", 0)) == 4]
    if not frfs:
        raise InputFileError(source, "holds no frequency response function (UFF 58 of function type 4)")
    outputs = [column_channel(c) for c in ("Fx", "Fy", "Fz", "Mx", "My", "Mz")]
    refs = sorted({(int(r.get("ref_node", 0) or 0), int(r.get("ref_dir", 0) or 0)) for r in frfs})
    names = {}
    for r in frfs:
        names.setdefault((int(r.get("ref_node", 0) or 0), int(r.get("ref_dir", 0) or 0)),
                         str(r.get("ref_ent_name", "") or "").strip())
    if len(refs) != 6:
        raise InputFileError(source, f"its frequency responses have {len(refs)} references, not the six drives: "
                                     + ", ".join(f"node {n} dir {d}" for n, d in refs[:8]))
    order = sorted(refs, key=lambda k: (names[k] if names[k][:1] in "fu" and names[k][1:].isdigit() else "~", k))
    f0, H = None, None
    for r in frfs:
        x, y = _checked_data(source, r, complex_ok=True)
        if f0 is None:
            f0 = x
            H = np.full((x.size, 6, 6), np.nan, dtype=complex)
        elif x.shape != f0.shape or np.max(np.abs(x - f0)) > 1e-9 * max(f0[-1], 1.0):
            raise InputFileError(source, f"record {r['number']}: its frequencies are not the first record's")
        ch = _channel(r)
        hit = [i for i, o in enumerate(outputs) if abs(ch.direction) == o.direction and ch.unit == o.unit]
        if not hit:
            raise InputFileError(source, f"record {r['number']} ({ch.name or 'unnamed'}): its response, direction "
                                         f"{ch.direction_text or 'scalar'} in {ch.unit!r}, is none of Fx..Mz "
                                         "(X+..RZ+ in N or N m)")
        j = order.index((int(r.get("ref_node", 0) or 0), int(r.get("ref_dir", 0) or 0)))
        H[:, hit[0], j] = (1.0 if ch.direction > 0 else -1.0) * y
    missing = np.argwhere(np.all(np.isnan(H), axis=0))
    if missing.size:
        i, j = missing[0]
        raise InputFileError(source, f"no frequency response from drive {j + 1} to {outputs[i].name}")
    out = {"frequency_hz": f0, "H": H}
    coherence = [r for r in records if int(r.get("func_type", 0)) == 6 and not int(r.get("ref_node", 0) or 0)]
    if coherence:
        C = np.full((f0.size, 6), np.nan)
        for r in coherence:
            x, y = _checked_data(source, r)
            ch = _channel(r)
            hit = [i for i, o in enumerate(outputs) if abs(ch.direction) == o.direction]
            if hit and x.shape == f0.shape:
                C[:, hit[0]] = y.real
        if np.all(np.isfinite(C)):
            out["coherence"] = C
    errors = [r for r in records if int(r.get("func_type", 0)) == 0
              and str(r.get("id2", "")).strip().lower() == "standard error"]
    if errors:
        E = np.full(H.shape, np.nan)
        for r in errors:
            x, y = _checked_data(source, r)
            ch = _channel(r)
            key = (int(r.get("ref_node", 0) or 0), int(r.get("ref_dir", 0) or 0))
            hit = [i for i, o in enumerate(outputs) if abs(ch.direction) == o.direction]
            if hit and key in order and x.shape == f0.shape:
                E[:, hit[0], order.index(key)] = np.abs(y.real)
        if np.all(np.isfinite(E)):
            out["standard_error"] = E
    return out
