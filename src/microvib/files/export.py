"""``microvib export``: microvib's records and responses in the field's exchange formats.

What can be exported (:func:`export`):

* a **record**: a drive (``time,f1..f6`` or ``u1..u6``), a measured wrench (``time,Fx..Mz``), a plate's eight
  channels, or any CSV of those columns; its columns from the CSV's header, or for a ``.npy`` from its
  sidecar (``drive.json``'s ``columns``);
* an **identified response** (``frf.npz``): to UFF 58 (netCDF's Rattlesnake layout holds time data);
* a **campaign folder**: into a new folder, ``excitation.EXT`` and ``play_K.EXT`` (each drive with its measured
  wrench, the twelve channels of one record, as a controller records its outputs beside its responses),
  ``frf.uff`` (in either format), and ``export.json`` naming each file and what it holds.

``EXT`` is ``.uff`` (UFF 58, :mod:`.uff`) or ``.nc`` (the Rattlesnake netCDF4 layout, :mod:`.rattlesnake_nc`).
Every input is opened and checked before anything is written; each file is written block by block to a
temporary name and moved into place whole, so a long record's memory does not grow with its length and a
failure leaves nothing half written.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np

from ..errors import InputFileError, MicrovibError, OutputError
from .channels import column_channel
from .output import check_outputs, write_text
from .series import SERIES_BLOCK, SeriesReader
from .wheel_records import stated_speed

FORMATS = {"uff": ".uff", "netcdf": ".nc"}
#: The sample count a block of an exported record is read in.
BLOCK = SERIES_BLOCK


def _columns_of(path: Path) -> tuple[str, ...]:
    """The value columns of a microvib record: its CSV header, or its ``.npy``'s sidecar."""
    if path.suffix.lower() == ".npy":
        side = path.with_suffix(".json")            # the sidecar microvib writes beside every record
        try:
            columns = json.loads(side.read_text()).get("columns") if side.is_file() else None
        except (ValueError, AttributeError):
            columns = None
        if not columns:
            raise InputFileError(str(path), f"a .npy record's columns come from its sidecar ({side.name}, "
                                            "'columns'), which it lacks: export the CSV, or give the sidecar")
        names = tuple(columns)
    else:
        from .textfile import csv_header
        _, header = csv_header(path, ("time",))
        names = tuple(h.strip() for h in header)
    values = tuple(n for n in names if n != "time")
    if "time" not in names or not values:
        raise InputFileError(str(path), f"has no time and value columns to export (columns: {', '.join(names)})")
    for name in values:
        try:
            column_channel(name)
        except KeyError:
            raise InputFileError(str(path), f"column {name!r} is none microvib exports (Fx..Mz, f1..f6, u1..u6, "
                                            "the plate's fx12..fz4, speed_rpm, tacho)") from None
    return values


def _joined(readers):
    """The blocks of several readers of one time base side by side: ``(time, values)``."""
    if len({r.rows for r in readers}) != 1:
        raise MicrovibError("the records to join have different lengths: "
                            + ", ".join(f"{r.path.name} {r.rows}" for r in readers))
    streams = [r.blocks(BLOCK) for r in readers]
    for parts in zip(*streams):
        t0 = parts[0][0]
        for (t, _), r in zip(parts[1:], readers[1:]):
            if np.max(np.abs(t - t0)) > 1e-9 * max(abs(t0[-1]), 1.0):
                raise MicrovibError(f"{r.path.name} is sampled at other times than {readers[0].path.name}")
        yield t0, np.column_stack([v for _, v in parts])


def _write_record(readers, columns, out: Path, fmt: str) -> int:
    blocks = _joined(readers)
    if fmt == "uff":
        from .uff import write_time_uff
        return write_time_uff(out, blocks, columns)
    from .rattlesnake_nc import write_time_netcdf
    return write_time_netcdf(out, blocks, columns, sample_rate=1.0 / readers[0].sample_interval)


def _check_format(fmt: str) -> None:
    if fmt not in FORMATS:
        raise MicrovibError(f"--format must be uff or netcdf, got {fmt!r}")
    if fmt == "uff":
        from .uff import _pyuff
        _pyuff()
    else:
        from .rattlesnake_nc import _netcdf4
        _netcdf4()


def _frf(path: Path, out: Path) -> int:
    from .frf import read_frf
    from .uff import write_frf_uff
    arrays = read_frf(path)
    return write_frf_uff(out, arrays, drive_unit=_drive_unit(path))


def _drive_unit(frf_path: Path) -> str:
    """The drive's unit of a campaign's response: V where its drives are amplifier commands."""
    for name in ("excitation.csv", "excitation.npy"):
        p = frf_path.with_name(name)
        if p.is_file():
            return "V" if "u1" in _npy_columns(p, "drive") else "N"
    return "N"


def export(source, fmt: str, out, *, progress=print) -> list[Path]:
    """Export ``source`` (a record, an ``frf.npz`` or a campaign folder) as ``fmt`` (``"uff"`` or ``"netcdf"``)
    to ``out`` (a file; a new folder for a campaign); the files written (the module docstring)."""
    source, out = Path(source), Path(out)
    _check_format(fmt)
    if not source.exists():
        raise InputFileError(str(source), "not found")
    if source.is_dir():
        return _campaign(source, fmt, out, progress)
    check_outputs({"SOURCE": source}, {"--out": out, "the speed sidecar of --out": Path(str(out) + ".toml")})
    if source.suffix.lower() == ".npz":
        if fmt != "uff":
            raise MicrovibError(f"{source}: an identified response is exported as UFF 58 (--format uff); the "
                                "Rattlesnake netCDF layout holds time data")
        count = _frf(source, out)
        progress(f"wrote {out}: {count} UFF 58 records (H, coherence, standard errors)")
        return [out]
    columns = _columns_of(source)
    reader = SeriesReader(source, columns)
    speed = stated_speed(source) if source.suffix.lower() == ".csv" else None
    rows = _write_record([reader], columns, out, fmt)
    progress(f"wrote {out}: {rows} samples of {', '.join(columns)}")
    if speed is None:
        return [out]
    side = Path(str(out) + ".toml")            # a wheel record's constant speed, where the reader looks for it
    write_text(side, f"# the wheel's speed over {out.name}, from {source.name}\nspeed_rpm = {speed[0]!r}\n")
    progress(f"wrote {side}: its speed, {speed[0]:g} rpm")
    return [out, side]


def _campaign(folder: Path, fmt: str, out: Path, progress) -> list[Path]:
    marker = folder / "campaign.json"
    if not marker.is_file() and not (folder / "summary.json").is_file():
        raise InputFileError(str(folder), "is not a campaign folder (no campaign.json or summary.json)")
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise MicrovibError(f"--out {out}: must be a new or empty folder for a campaign's files")
    ext = FORMATS[fmt]
    jobs = []                                       # every input opened and checked before anything is written
    for name, drive, measured in [("excitation", "excitation", "excitation_measured")] + sorted(
            ((f"play_{p.stem.split('_')[1]}", p.stem, f"measured_{p.stem.split('_')[1]}")
             for p in folder.glob("drive_*.*") if p.suffix in (".csv", ".npy")),
            key=lambda job: int(job[0].split("_")[1])):
        found = [folder / f"{drive}{s}" for s in (".csv", ".npy") if (folder / f"{drive}{s}").is_file()]
        got = [folder / f"{measured}{s}" for s in (".csv", ".npy") if (folder / f"{measured}{s}").is_file()]
        if not found or not got:
            continue
        drive_columns = _npy_columns(found[0], "drive")
        readers = [SeriesReader(found[0], drive_columns),
                   SeriesReader(got[0], ("Fx", "Fy", "Fz", "Mx", "My", "Mz"))]
        if readers[0].rows != readers[1].rows:
            raise InputFileError(str(got[0]), f"holds {readers[1].rows} samples, its drive {found[0].name} "
                                              f"{readers[0].rows}: not the measurement of that drive")
        jobs.append((name, readers, drive_columns + ("Fx", "Fy", "Fz", "Mx", "My", "Mz")))
    if not jobs:
        raise InputFileError(str(folder), "holds no drive and measurement to export")
    frf = None
    if (folder / "frf.npz").is_file():
        from .frf import read_frf
        frf = read_frf(folder / "frf.npz")            # checked before anything is written
    made = not out.exists()
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"--out {out}: cannot make the folder: {exc.strerror or exc}") from None
    written, index = [], {"kind": "microvib export", "format": fmt, "source": str(folder.resolve()), "files": {}}
    try:                  # a failure part way (a bad sample deep in a record) takes back what was written
        for name, readers, columns in jobs:
            path = out / f"{name}{ext}"
            rows = _write_record(readers, columns, path, fmt)
            written.append(path)
            index["files"][path.name] = {"holds": f"{name.replace('_', ' ')}: its drive and the wrench measured",
                                         "columns": list(columns), "samples": rows,
                                         "from": [r.path.name for r in readers]}
            progress(f"wrote {path}: {rows} samples")
        if frf is not None:
            from .uff import write_frf_uff
            path = out / "frf.uff"
            count = write_frf_uff(path, frf, drive_unit=_drive_unit(folder / "frf.npz"))
            written.append(path)
            index["files"][path.name] = {"holds": "the identified response: H, coherence, standard errors "
                                                  "(UFF 58)", "records": count, "from": ["frf.npz"]}
            progress(f"wrote {path}: {count} UFF 58 records")
        write_text(out / "export.json", json.dumps(index, indent=1) + "\n")
        written.append(out / "export.json")
    except BaseException:
        for path in written:
            path.unlink(missing_ok=True)
        if made:
            shutil.rmtree(out, ignore_errors=True)
        raise
    return written


def _npy_columns(path: Path, kind: str) -> tuple[str, ...]:
    """A campaign's ``.npy`` drive's columns: its sidecar's, else the campaign's design's drive kind (commands
    where its calibrated model has ``[actuators]``)."""
    try:
        return _columns_of(path)
    except InputFileError:
        model = path.with_name("calibrated.toml")
        commands = model.is_file() and "[actuators]" in model.read_text()
        return tuple(f"{'u' if commands else 'f'}{i}" for i in range(1, 7))
