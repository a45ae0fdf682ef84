"""Writing outputs: atomically (a temporary file renamed into place), never over an input."""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from pathlib import Path

from ..errors import OutputError


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_output(path, mode="w"):
    """Open a temporary file beside ``path``; rename it into place only on success.

    On any failure, an interrupt included, the temporary file is removed and
    ``path`` is left as it was. A folder that cannot be made or written to
    raises :class:`OutputError` naming ``path``.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
    except OSError as exc:
        raise OutputError(f"{path}: cannot write here: {exc.strerror or exc}") from None
    os.chmod(tmp, 0o666 & ~_umask())        # mkstemp makes it private; outputs get the usual mode
    try:
        with os.fdopen(fd, mode) as fh:
            yield fh
        try:
            os.replace(tmp, path)
        except OSError as exc:
            raise OutputError(f"{path}: cannot write: {exc.strerror or exc}") from None
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def same_file(a, b) -> bool:
    """Whether two paths name one file: the same path, a symbolic link to it, or a hard link."""
    a, b = Path(a), Path(b)
    try:
        if a.exists() and b.exists():
            return os.path.samefile(a, b)
    except OSError:
        pass
    return a.resolve() == b.resolve()


def check_outputs(inputs: dict, outputs: dict) -> None:
    """Refuse, before any work, outputs that would overwrite an input or each other.

    ``inputs`` and ``outputs`` map a description (``"--drive"``,
    ``"sidecar of --out"``) to a path (or None, skipped). Each input's
    sidecar (``DRIVE.json`` beside ``DRIVE.csv``) is an input too: it holds
    the input's provenance. A path that is the same file as another, through
    a symbolic or hard link too, raises :class:`OutputError` naming both.
    """
    ins = [(name, Path(p)) for name, p in inputs.items() if p is not None]
    ins += [(f"the sidecar of {name}", path.with_suffix(".json")) for name, path in list(ins)
            if path.suffix != ".json"]
    outs = [(name, Path(p)) for name, p in outputs.items() if p is not None]
    for k, (name, path) in enumerate(outs):
        for other, other_path in ins + outs[:k]:
            if same_file(path, other_path):
                raise OutputError(f"{name} {path} is the same file as {other} {other_path}: "
                                  "choose another output name")


def write_bytes(path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_output(path, "wb") as fh:
        try:
            fh.write(data)
        except OSError as exc:
            raise OutputError(f"{path}: cannot write: {exc.strerror or exc}") from None


def write_text(path, text: str) -> None:
    """Write ``text`` to ``path`` as UTF-8, atomically."""
    write_bytes(path, text.encode())


def write_json(path, obj):
    """Write ``obj`` as indented JSON, atomically."""
    write_text(path, json.dumps(obj, indent=2) + "\n")
