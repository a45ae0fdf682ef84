"""Force plate files (``[plate]``): a four-sensor plate's geometry, read with errors naming the key."""

from __future__ import annotations

import numpy as np

from ..errors import ModelError
from .toml_values import number, read_toml, refuse_unknown


#: key -> (unit, required) of a ``[plate]`` table.
PLATE_KEYS = {
    "sensor_offset_x": ("m", True), "sensor_offset_y": ("m", True), "sensor_depth": ("m", True),
    "mount_x": ("m", False), "mount_y": ("m", False), "yaw": ("deg", False),
}


def plate_from_dict(table: dict, section: str = "plate"):
    """A :class:`~microvib.machine.plate.ForcePlate` from a ``[plate]`` table (``yaw`` in degrees here)."""
    from ..machine.plate import ForcePlate

    if not isinstance(table, dict):
        raise ModelError(section, "must be a table")
    refuse_unknown(table, PLATE_KEYS, section)
    values = {}
    for key, (_, required) in PLATE_KEYS.items():
        if key in table:
            values[key] = number(section, key, table[key])
        elif required:
            raise ModelError(f"{section}.{key}", "missing required key")
    if "yaw" in values:
        values["yaw"] = float(np.deg2rad(values["yaw"]))
    try:
        return ForcePlate(**values)
    except ModelError as exc:
        raise ModelError(f"{section}.{exc.field}", exc.message) from None


def load_plate(path):
    """Read a plate file (TOML with a ``[plate]`` table); errors name the file and the key."""
    source = str(path)
    _, values = read_toml(path, "plate")
    try:
        for section in values:
            if section != "plate":
                raise ModelError(section, "unknown section; a plate file has one [plate] table")
        if "plate" not in values:
            raise ModelError("plate", "missing [plate] table")
        return plate_from_dict(values["plate"])
    except ModelError as exc:
        raise exc.with_source(source) from None
