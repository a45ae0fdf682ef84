"""TOML values of microvib's files: read with errors that name the file and the key, written at full precision.

Shared by every TOML file kind (:mod:`.model_file`, :mod:`.rig_file`, :mod:`.wheel_file`, :mod:`.plate_file`).
"""

from __future__ import annotations

import difflib
import tomllib

import numpy as np

from ..errors import InputFileError, ModelError
from .textfile import read_text


def read_toml_text(path, what: str) -> str:
    try:
        return read_text(path)
    except InputFileError as exc:
        message = f"{what} file not found" if exc.message == "file not found" else exc.message
        if exc.line is not None:
            message += f" (line {exc.line})"
        raise ModelError("", message, str(path)) from None


def read_toml(path, what: str) -> tuple[str, dict]:
    """The text and parsed TOML of a ``what`` file (model, wheel, plate, rig, tolerance); errors name the file."""
    text = read_toml_text(path, what)
    try:
        return text, tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ModelError("", f"not valid TOML: {exc}", str(path)) from None


def number(section: str, key: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ModelError(f"{section}.{key}", f"must be a number, got {type(value).__name__} {value!r}")
    if not np.isfinite(value):
        raise ModelError(f"{section}.{key}", f"must be finite, got {value!r}")
    return float(value)


def array(section: str, key: str, value, shape_text: str) -> np.ndarray:
    def flat(v):
        return [x for row in v for x in (row if isinstance(row, list) else [row])]
    if not isinstance(value, list) or any(isinstance(x, list) for row in value if isinstance(row, list)
                                          for x in row):
        raise ModelError(f"{section}.{key}", f"must be {shape_text}, got {value!r}")
    for x in flat(value):
        number(section, key, x)
    try:
        return np.array(value, dtype=float)
    except ValueError:
        raise ModelError(f"{section}.{key}", f"must be {shape_text} (ragged rows), got {value!r}") from None


def refuse_unknown(keys, allowed, section: str) -> None:
    """:class:`ModelError` for the first of ``keys`` not in ``allowed``, naming ``section.key`` with a suggestion."""
    for key in keys:
        if key not in allowed:
            hint = difflib.get_close_matches(key, list(allowed), n=1)
            raise ModelError(f"{section}.{key}", "unknown key" + (f" (did you mean {hint[0]!r}?)" if hint else ""))


def per_channel(section: str, key: str, value, channels: int) -> np.ndarray:
    """One number for every channel, or a list of ``channels`` numbers."""
    if isinstance(value, list):
        arr = array(section, key, value, f"a number or {channels} numbers")
        if arr.shape != (channels,):
            raise ModelError(f"{section}.{key}", f"must be a number or {channels} numbers, got {len(value)}")
        return arr
    return np.full(channels, number(section, key, value))


def toml_value(v) -> str:
    """A TOML value: numbers at full precision, lists, booleans, strings (escaped as JSON escapes them)."""
    import json
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    return repr(v) if isinstance(v, int) else repr(float(v))
