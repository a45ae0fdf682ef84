"""Reading input text files: UTF-8 with or without a byte-order mark, errors that name the file and line.

Shared by the model and wheel files (:mod:`microvib.files.model_file`) and the data files (:mod:`microvib.files`).
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from ..errors import InputFileError


def read_text(path) -> str:
    """The text of an input file, UTF-8 with or without a byte-order mark.

    Raises :class:`InputFileError` naming the file (and, for bytes that are
    not UTF-8, the line) instead of an ``OSError`` or ``UnicodeDecodeError``.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise InputFileError(str(path), "file not found") from None
    except IsADirectoryError:
        raise InputFileError(str(path), "is a folder, not a file") from None
    except OSError as exc:
        raise InputFileError(str(path), f"cannot read: {exc.strerror or exc}") from None
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputFileError(str(path), f"not UTF-8 text (byte {exc.start + 1} is 0x{data[exc.start]:02x}); "
                                        "save the file as UTF-8", line=data[:exc.start].count(b"\n") + 1) from None


def text_lines(path, start=0):
    """``(line number, text)`` of a UTF-8 text file (byte-order mark allowed) after its first ``start`` lines.

    Read lazily, line by line, so long files are never held in memory; a
    line that is not UTF-8 raises :class:`InputFileError` naming it.
    """
    try:
        with open(path, "rb") as fh:
            for number, raw in enumerate(fh, start=1):
                if number <= start:
                    continue
                if number == 1 and raw.startswith(b"\xef\xbb\xbf"):
                    raw = raw[3:]
                try:
                    text = raw.decode("utf-8")
                except UnicodeDecodeError as exc:
                    raise InputFileError(str(path), f"not UTF-8 text (byte 0x{raw[exc.start]:02x}); save the file "
                                                    "as UTF-8", line=number) from None
                if "\0" in text:
                    raise InputFileError(str(path), "not a text file (it holds NUL bytes)", line=number)
                yield number, text[:-2] + "\n" if text.endswith("\r\n") else text
    except OSError as exc:
        raise InputFileError(str(path), f"cannot read: {exc.strerror or exc}") from None


def csv_header(path, expected=None):
    """``(line number, cells)`` of a CSV file's header: its first line neither blank nor a ``#`` comment."""
    for number, text in text_lines(path):
        if text.strip() and not text.lstrip().startswith("#"):
            try:
                return number, next(csv.reader([text]))
            except csv.Error as exc:
                raise InputFileError(str(path), f"not a CSV header: {exc}", line=number) from None
    hint = f" (expected a header line {','.join(expected)})" if expected else ""
    raise InputFileError(str(path), "the file is empty" + hint)


def csv_rows(path, lines):
    """``(line number, cells)`` of the CSV rows that are neither blank nor ``#`` comments."""
    reader = csv.reader(lines)
    try:
        for cells in reader:
            if cells and not cells[0].lstrip().startswith("#") and any(c.strip() for c in cells):
                yield reader.line_num, cells
    except csv.Error as exc:
        raise InputFileError(str(path), f"not a CSV file: {exc}") from None


def read_rows(path, required, optional=()):
    """Header and float rows of a CSV file; errors name file, line and column."""
    path = Path(path)
    rows = list(csv_rows(path, read_text(path).splitlines()))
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
