"""Provenance: the JSON sidecar beside every data file, and the chain drive -> wrench -> comparison.

A drive's sidecar records the model and the target (absolute path, or
:data:`BUILTIN_TARGET`, with the file's SHA-256), the method, rate and ramp;
a wrench computed from the drive copies the target and ramp into its own
sidecar (:func:`wrench_provenance`), so that a comparison finds both without
being told.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..errors import InputFileError, RequestError
from .output import same_file
from .series import SeriesReader, drive_columns, read_wrench
from .targets import target_sha256
from .textfile import read_text

BUILTIN_TARGET = "built-in paper Table 4"


def sidecar(path) -> Path:
    """The JSON file that travels with a data file: ``DRIVE.csv`` -> ``DRIVE.json``."""
    return Path(path).with_suffix(".json")


def read_sidecar(path) -> dict:
    """The provenance beside a data file (:func:`sidecar`), or ``{}`` when there is none."""
    meta = sidecar(path)
    if not meta.is_file() or same_file(meta, path):
        return {}
    try:
        value = json.loads(read_text(meta))
    except json.JSONDecodeError as exc:
        raise InputFileError(str(meta), f"not valid JSON: {exc.msg}", line=exc.lineno) from None
    if not isinstance(value, dict):
        raise InputFileError(str(meta), "expected a JSON object")
    return value


def target_provenance(target_path) -> dict:
    """``target`` (absolute path, or :data:`BUILTIN_TARGET`) and ``target_sha256`` of a target file."""
    name = BUILTIN_TARGET if target_path is None else str(Path(target_path).resolve())
    return {"target": name, "target_sha256": target_sha256(target_path)}


def file_sha256(path) -> str:
    """SHA-256 of a file's bytes, read in blocks."""
    import hashlib
    digest = hashlib.sha256()
    try:
        with open(path, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                digest.update(block)
    except OSError as exc:
        raise InputFileError(str(path), f"cannot read: {exc.strerror or exc}") from None
    return digest.hexdigest()


def wrench_provenance(drive_path, loaded, engine: str) -> dict:
    """The sidecar fields of a wrench computed from ``drive_path``: engine, model, the drive (path and SHA-256)
    and its target and ramp.

    ``loaded`` is the :class:`~microvib.files.model_file.LoadedModel` the wrench was computed with.
    """
    drive_meta = read_sidecar(drive_path)
    return {"kind": "microvib wrench", "engine": engine, "drive": str(Path(drive_path).resolve()),
            "drive_sha256": file_sha256(drive_path), "model": loaded.source, "model_sha256": loaded.sha256,
            "target": drive_meta.get("target"), "target_sha256": drive_meta.get("target_sha256"),
            "ramp_s": drive_meta.get("ramp_s")}


def check_played(drive, measured) -> None:
    """Refuse a measurement whose sidecar says it is the play of another drive than ``drive``.

    The sidecar records the drive's SHA-256 (and path); a measurement with no sidecar, or one that records no
    drive, is taken as given.
    """
    meta = read_sidecar(measured)
    recorded, recorded_hash = meta.get("drive"), meta.get("drive_sha256")
    if recorded is None and recorded_hash is None:
        return
    if recorded_hash is not None:
        if file_sha256(drive) != recorded_hash:
            raise InputFileError(str(measured), f"its sidecar says it is the play of {recorded}, not of {drive} "
                                                "(the drives' contents differ): give the drive it was measured with")
    elif not same_file(recorded, drive) and Path(recorded).is_file():
        raise InputFileError(str(measured), f"its sidecar says it is the play of {recorded}, not of {drive}: give "
                                            "the drive it was measured with")


def wrench_provenance_chain(wrench) -> dict:
    """The wrench's sidecar, with the target and ramp filled in from its drive's sidecar where it lacks them."""
    meta = read_sidecar(wrench)
    drive = meta.get("drive")
    if drive and Path(drive).is_file() and (meta.get("target") is None or meta.get("ramp_s") is None):
        drive_meta = read_sidecar(drive)
        for key in ("target", "target_sha256", "ramp_s"):
            if meta.get(key) is None:
                meta[key] = drive_meta.get(key)
    return meta


def compared_target(wrench, given, meta: dict) -> Path | None:
    """The target to compare ``wrench`` with: ``given`` (checked against the provenance ``meta``), else the recorded.

    Returns the target's path, or None for the built-in Table 4.
    """
    recorded, recorded_hash = meta.get("target"), meta.get("target_sha256")
    if given is not None:
        if recorded_hash is not None and target_sha256(given) != recorded_hash:
            raise RequestError("target", f"{given} is not the target that {wrench} was planned for ({recorded}); "
                                         "leave it out to compare with that one")
        return given
    if recorded is None or recorded == BUILTIN_TARGET:
        return None
    path = Path(recorded)
    if not path.is_file():
        raise RequestError("target", f"{wrench} was planned for {recorded}, which is no longer there: give the "
                                     "target")
    if recorded_hash is not None and target_sha256(path) != recorded_hash:
        raise RequestError("target", f"{recorded} has changed since {wrench} was planned for it: give the target")
    return path


def read_played(drive, measured, model):
    """A drive file in ``model``'s units and the wrench measured while it played: ``(time, drive, measured)``.

    Raises :class:`~microvib.errors.InputFileError` naming ``measured`` when its samples are not at the drive's
    times, or when its sidecar says it is the play of another drive (:func:`~microvib.files.provenance.check_played`).
    """
    check_played(drive, measured)
    blocks = list(SeriesReader(drive, drive_columns(model)).blocks())
    time, u = np.concatenate([b[0] for b in blocks]), np.concatenate([b[1] for b in blocks])
    measured_time, y = read_wrench(measured)
    if measured_time.shape != time.shape or not np.allclose(measured_time, time, rtol=0, atol=1e-9):
        raise InputFileError(str(measured), f"its samples are not at the drive's times ({drive}: {time.size} "
                                            f"samples, this file {measured_time.size})")
    return time, u, y
