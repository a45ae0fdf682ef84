"""Channels as other tools name them: a point, a direction and a unit, for UFF 58 and the Rattlesnake netCDF.

microvib's own files name their columns (``time, Fx..Mz``, ``f1..f6``, the plate's ``fx12..fz4``); the field's
exchange formats name a channel by the **point** it belongs to (a node number), its **direction** (the six
axes ``X+ Y+ Z+ RX+ RY+ RZ+``, their negatives, or none for a scalar) and its **unit**. This module is that
correspondence, both ways:

===============  =======  ====================  ====  =====================================
microvib column  node     direction             unit  what it is
===============  =======  ====================  ====  =====================================
``Fx Fy Fz``     1        ``X+ Y+ Z+``          N     the base wrench at the mount point O
``Mx My Mz``     1        ``RX+ RY+ RZ+``       N m   (the simulator's base frame)
``f1 .. f6``     101-106  none (along the leg)  N     a leg's force command (a drive)
``u1 .. u6``     101-106  none                  V     a leg's amplifier command (a drive)
``fx12 fx34``    201 203  ``X+``                N     the force plate's eight channels
``fy14 fy23``    201 202  ``Y+``                N     (sensor pairs, by their first sensor)
``fz1 .. fz4``   201-204  ``Z+``                N
``speed_rpm``    301      none                  rpm   a wheel's speed
``tacho``        302      none                  V     a once-per-revolution pulse train
===============  =======  ====================  ====  =====================================

Reading a file, a column is found by the channel's **name** where the file names it so (UFF's response
entity name or first ID line; netCDF's ``comment``), else by its **direction and unit** (the wrench; a
negative direction flips the sign), else, for drives, as the file's six excitation channels in node order.
Where that is ambiguous, a file ``NAME.channels.toml`` beside it says which channel each column is
(``[channels]`` with ``Fx = 3``, the channel's position in the file from 1, or ``Fx = "load cell X"``, its name;
``-3`` takes it with its sign flipped).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..errors import InputFileError

DIRECTIONS = ("X+", "Y+", "Z+", "RX+", "RY+", "RZ+")
#: The units a column may come in, normalised (what a file may spell them as -> microvib's).
UNIT_SPELLINGS = {
    "n": "N", "newton": "N", "newtons": "N",
    "n m": "N m", "nm": "N m", "n*m": "N m", "n.m": "N m", "n-m": "N m", "n·m": "N m", "newton meter": "N m",
    "newton metre": "N m", "n m.": "N m",
    "v": "V", "volt": "V", "volts": "V",
    "rpm": "rpm", "rev/min": "rpm", "1/min": "rpm",
    "s": "s", "sec": "s", "hz": "Hz",
}


@dataclass(frozen=True)
class Channel:
    """One channel of an exchange file: its ``name``, ``node``, ``direction`` (1 to 6 for ``X+`` to ``RZ+``,
    negative for their negatives, 0 for a scalar), normalised ``unit`` and whether it is a drive (an excitation)."""

    name: str
    node: int
    direction: int
    unit: str
    drive: bool = False

    @property
    def direction_text(self) -> str:
        """The direction as text, ``X+`` to ``RZ-``, or ``""`` for a scalar."""
        if self.direction == 0:
            return ""
        text = DIRECTIONS[abs(self.direction) - 1]
        return text if self.direction > 0 else text[:-1] + "-"


def normal_unit(text) -> str:
    """A unit as microvib spells it (``N``, ``N m``, ``V``, ``rpm``), or the text as given where it is not one."""
    key = " ".join(str(text).strip().lower().replace("^1", "").split())
    return UNIT_SPELLINGS.get(key, str(text).strip())


def direction_code(text) -> int:
    """A direction as its code: ``X+`` is 1, ``Y+`` 2, up to ``RZ-``, -6 (``+`` may be left out); ``""`` or
    ``"0"`` is 0 (a scalar); ValueError otherwise."""
    t = str(text).strip().upper()
    if t in ("", "0", "NONE", "SCALAR"):
        return 0
    sign = -1 if t.endswith("-") else 1
    t = t.rstrip("+-")
    names = [d[:-1] for d in DIRECTIONS]
    if t not in names:
        raise ValueError(f"not a direction: {text!r}")
    return sign * (names.index(t) + 1)


def column_channel(column: str) -> Channel:
    """The channel microvib writes a column as (the module's table)."""
    wrench = ("Fx", "Fy", "Fz", "Mx", "My", "Mz")
    if column in wrench:
        k = wrench.index(column)
        return Channel(column, 1, k + 1, "N" if k < 3 else "N m")
    if column[0] in "fu" and column[1:].isdigit() and len(column) == 2:
        return Channel(column, 100 + int(column[1:]), 0, "N" if column[0] == "f" else "V", drive=True)
    plate = {"fx12": (201, 1), "fx34": (203, 1), "fy14": (201, 2), "fy23": (202, 2),
             "fz1": (201, 3), "fz2": (202, 3), "fz3": (203, 3), "fz4": (204, 3)}
    if column in plate:
        node, direction = plate[column]
        return Channel(column, node, direction, "N")
    if column == "speed_rpm":
        return Channel(column, 301, 0, "rpm")
    if column == "tacho":
        return Channel(column, 302, 0, "V")
    raise KeyError(column)


def _mapping(path: Path) -> dict:
    side = path.with_name(path.name + ".channels.toml")
    if not side.is_file():
        return {}
    import tomllib
    try:
        table = tomllib.loads(side.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InputFileError(str(side), f"not a readable TOML file: {exc}") from None
    mapping = table.get("channels")
    if not isinstance(mapping, dict):
        raise InputFileError(str(side), "needs a [channels] table (a column = a channel's position from 1 or name)")
    return mapping


def match_columns(path, channels: list[Channel], columns, *, optional=()) -> list[tuple[int, float] | None]:
    """For each of ``columns``, the index of the file's channel that holds it and the sign to take it with (the
    module docstring); an :class:`~microvib.errors.InputFileError` naming the file and the column where none
    (``None`` for a column in ``optional``), or where the channel's unit is not the column's."""
    path, columns = Path(path), list(columns)
    mapping = _mapping(path)
    source = str(path)
    names = [c.name for c in channels]
    out = []
    drives = sorted((i for i, c in enumerate(channels) if c.drive), key=lambda i: channels[i].node)
    for column in columns:
        want = column_channel(column)
        index, sign = None, 1.0
        if column in mapping:
            given = mapping[column]
            if isinstance(given, bool) or not isinstance(given, (int, str)):
                raise InputFileError(source + ".channels.toml", f"{column} must be a channel's position from 1 or "
                                                                f"its name, got {given!r}")
            if isinstance(given, int):
                if not 1 <= abs(given) <= len(channels):
                    raise InputFileError(source + ".channels.toml", f"{column} = {given}: the file has "
                                                                    f"{len(channels)} channels")
                index, sign = abs(given) - 1, (1.0 if given > 0 else -1.0)
            elif given in names:
                index = names.index(given)
            else:
                raise InputFileError(source + ".channels.toml", f"{column} = {given!r}: no channel of that name")
        elif names.count(column) == 1:
            index = names.index(column)
            if want.direction and channels[index].direction == -want.direction:
                sign = -1.0                 # named so, but measured along the opposite direction
        elif want.direction != 0 and not want.drive:
            found = []
            for drives_too in (False, True):  # a force another program typed as an excitation, where no other is
                found = [i for i, c in enumerate(channels) if (drives_too or not c.drive)
                         and abs(c.direction) == want.direction and c.unit == want.unit]
                if want.node >= 200:        # a plate channel: the point as well
                    found = [i for i in found if channels[i].node == want.node]
                if found:
                    break
            if len(found) > 1:
                nodes = sorted({channels[i].node for i in found})
                raise InputFileError(source, f"{column}: {len(found)} channels have direction {want.direction_text} "
                                             f"and unit {want.unit} (nodes {nodes}); name one in "
                                             f"{path.name}.channels.toml")
            if found:
                index = found[0]
                sign = 1.0 if channels[index].direction > 0 else -1.0
            else:                           # the direction is there, in another unit: say so
                other = [i for i, c in enumerate(channels) if not c.drive and abs(c.direction) == want.direction
                         and (want.node < 200 or c.node == want.node)]
                if len(other) == 1:
                    index = other[0]
        elif want.drive and len(drives) == 6:
            index = drives[int(column[1:]) - 1]
        if index is None and column in optional:
            out.append(None)
            continue
        if index is None:
            where = (f"direction {want.direction_text} and unit {want.unit}" if want.direction else
                     "six drive channels" if want.drive else f"a channel named {column}")
            raise InputFileError(source, f"no channel for {column}: none named so, none with {where}; the file has "
                                         + ", ".join(f"{c.name or '?'} ({c.direction_text or 'scalar'}, {c.unit})"
                                                     for c in channels[:12])
                                         + (" ..." if len(channels) > 12 else "")
                                         + f"; name it in {path.name}.channels.toml")
        if channels[index].unit != want.unit:
            raise InputFileError(source, f"{column} is channel {index + 1} ({channels[index].name or 'unnamed'}), "
                                         f"in {channels[index].unit!r}; microvib reads {column} in {want.unit}")
        taken = [k for k, pick in enumerate(out) if pick is not None and pick[0] == index]
        if taken:
            raise InputFileError(source, f"{column} and {columns[taken[0]]} would both be channel {index + 1} "
                                         f"({channels[index].name or 'unnamed'}); name each in "
                                         f"{path.name}.channels.toml")
        out.append((index, sign))
    return out
