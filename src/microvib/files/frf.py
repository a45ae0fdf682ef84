"""FRF files: the identified response ``identify`` writes (``.npz``), read back with every field checked.

An FRF file holds ``frequency_hz`` (f,), ``H`` (f, 6, k) complex, and from ``identify`` also
``coherence`` (f, 6), ``condition`` (f,), ``relative_error`` (f, 6), ``standard_error`` (f, 6, k),
``blocks`` and ``resolution_hz``. :func:`read_frf` is the one reader: a file that is not such an archive,
holds objects (it is never unpickled), lacks a key, has the wrong shapes or dtypes, or has no finite line
is refused with an :class:`~microvib.errors.InputFileError` naming the file and the key.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from ..errors import InputFileError

#: key -> (required, number of axes, whether its values are "real" or "complex")
FRF_KEYS = {
    "frequency_hz": (True, 1, "real"), "H": (True, 3, "complex"), "coherence": (False, 2, "real"),
    "condition": (False, 1, "real"), "relative_error": (False, 2, "real"), "standard_error": (False, 3, "real"),
    "blocks": (False, 0, "real"), "resolution_hz": (False, 0, "real"),
}


def read_frf(path) -> dict:
    """The arrays of an FRF file, checked (the module docstring); a UFF 58 file (``.uff``, ``.unv``) of another
    system's frequency responses is read by :func:`~.uff.read_frf_uff` and checked the same way."""
    source = str(path)
    p = Path(path)
    if p.suffix.lower() in (".uff", ".unv"):
        from .uff import read_frf_uff
        return _checked(source, read_frf_uff(p))
    if not p.is_file():
        raise InputFileError(source, "FRF file not found" if not p.exists() else "not a file")
    if not zipfile.is_zipfile(p):
        raise InputFileError(source, "not an FRF file (.npz archive, as identify writes)")
    try:
        with np.load(p, allow_pickle=False) as data:
            arrays = {}
            for key in data.files:
                if key in FRF_KEYS:
                    arrays[key] = data[key]
    except ValueError as exc:                    # object arrays need pickle, which is never allowed here
        raise InputFileError(source, f"holds arrays that are not numbers ({exc})") from None
    except (OSError, zipfile.BadZipFile, EOFError) as exc:
        raise InputFileError(source, f"not a readable FRF archive ({exc})") from None
    return _checked(source, arrays)


def _checked(source: str, arrays: dict) -> dict:
    """The FRF arrays checked: every key's kind and shape, the lines, ``H`` finite somewhere and of a
    simulator's size."""
    for key, (required, ndim, kind) in FRF_KEYS.items():
        if key not in arrays:
            if required:
                raise InputFileError(source, f"no {key!r} array: not an FRF file (identify writes one)")
            continue
        a = arrays[key]
        numeric = np.issubdtype(a.dtype, np.number) and not np.issubdtype(a.dtype, np.timedelta64)
        if not numeric or (kind == "real" and np.iscomplexobj(a)):
            raise InputFileError(source, f"{key!r} must hold {kind} numbers, got dtype {a.dtype}")
        if a.ndim != ndim:
            raise InputFileError(source, f"{key!r} must have {ndim} axes, got shape {a.shape}")
        arrays[key] = a.astype(complex if kind == "complex" else float)
    f, H = arrays["frequency_hz"], arrays["H"]
    if f.size < 2:
        raise InputFileError(source, f"'frequency_hz' has {f.size} lines; an FRF needs two or more")
    if H.shape[0] != f.size or H.shape[1] != 6 or H.shape[2] not in (6, 8):
        raise InputFileError(source, f"'H' must have shape ({f.size}, 6, 6), got {H.shape}")
    if not np.all(np.isfinite(f)) or np.any(np.diff(f) <= 0) or f[0] < 0:
        raise InputFileError(source, "'frequency_hz' must be finite, non-negative and increasing")
    for key in ("coherence", "relative_error", "standard_error", "condition"):
        if key in arrays and arrays[key].shape[0] != f.size:
            raise InputFileError(source, f"{key!r} has {arrays[key].shape[0]} lines, 'frequency_hz' {f.size}")
    if "standard_error" in arrays and arrays["standard_error"].shape != H.shape:
        raise InputFileError(source, f"'standard_error' must have the shape of 'H' {H.shape}")
    finite = np.all(np.isfinite(H), axis=(1, 2))
    if np.count_nonzero(finite) < 2:
        raise InputFileError(source, "'H' has fewer than two finite lines: nothing was identified")
    scale = np.max(np.abs(H[finite]))
    if not scale > 0:
        raise InputFileError(source, "'H' is zero on every line: nothing was identified")
    if not np.isfinite(scale) or scale > 1e12:
        raise InputFileError(source, f"'H' reaches {scale:.3g}: not a response of a micro-vibration simulator")
    return arrays
