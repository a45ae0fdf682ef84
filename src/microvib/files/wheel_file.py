"""Wheel files (``[wheel]`` and its harmonics): a reaction wheel's disturbance model, read with errors naming
the key."""

from __future__ import annotations

from importlib import resources

import numpy as np

from ..errors import ModelError
from .toml_values import array, number, read_toml, refuse_unknown


#: unit name -> factor to SI, per kind of channel
WHEEL_UNITS = {
    "force": {"kg m": 1.0, "g cm": 1e-5, "N/rpm^2": (60 / (2 * np.pi)) ** 2},
    "moment": {"kg m^2": 1.0, "g cm^2": 1e-7, "N m/rpm^2": (60 / (2 * np.pi)) ** 2},
}
_WHEEL_KEYS = {"name", "speed_rpm", "max_speed_rpm", "axis", "position", "seed", "run_up"}
_RUN_UP_KEYS = {"start_rpm", "end_rpm", "duration"}
_HARMONIC_KEYS = {"harmonic", "coefficient", "unit", "phase"}


def load_wheel(path, mount_point):
    """Read a wheel file (TOML) into a :class:`~microvib.disturbance.wheel.WheelModel`.

    Raises :class:`ModelError` naming the file and the key.
    """
    from ..disturbance.wheel import CHANNEL_NAMES, RPM, Harmonics, SpeedProfile, WheelModel

    source = str(path)
    _, values = read_toml(path, "wheel")
    try:
        for section in values:
            if section != "wheel" and section not in CHANNEL_NAMES:
                raise ModelError(section, "unknown section; expected [wheel] and [["
                                 + "]], [[".join(CHANNEL_NAMES) + "]]")
        wheel = values.get("wheel")
        if not isinstance(wheel, dict):
            raise ModelError("wheel", "missing [wheel] table")
        refuse_unknown(wheel, _WHEEL_KEYS, "wheel")
        vmax = number("wheel", "max_speed_rpm", wheel["max_speed_rpm"]) if "max_speed_rpm" in wheel else np.inf
        if "run_up" in wheel:
            if "speed_rpm" in wheel:
                raise ModelError("wheel.speed_rpm", "give speed_rpm or [wheel.run_up], not both")
            ru = wheel["run_up"]
            for key in ru:
                if key not in _RUN_UP_KEYS:
                    raise ModelError(f"wheel.run_up.{key}", "unknown key")
            for key in _RUN_UP_KEYS:
                if key not in ru:
                    raise ModelError(f"wheel.run_up.{key}", "missing required key")
            start = number("wheel.run_up", "start_rpm", ru["start_rpm"])
            end = number("wheel.run_up", "end_rpm", ru["end_rpm"])
            dur = number("wheel.run_up", "duration", ru["duration"])
            if dur <= 0:
                raise ModelError("wheel.run_up.duration", f"must be positive, got {dur!r}")
            speed = SpeedProfile(start * RPM, end * RPM, dur)
            top = max(abs(start), abs(end))
        elif "speed_rpm" in wheel:
            top = abs(number("wheel", "speed_rpm", wheel["speed_rpm"]))
            speed = SpeedProfile(wheel["speed_rpm"] * RPM, wheel["speed_rpm"] * RPM)
        else:
            raise ModelError("wheel.speed_rpm", "missing: give speed_rpm or a [wheel.run_up] table")
        if top > vmax:
            raise ModelError("wheel.speed_rpm", f"speed {top:g} rpm exceeds max_speed_rpm {vmax:g}")
        axis = array("wheel", "axis", wheel.get("axis", [0.0, 0.0, 1.0]), "[x, y, z]")
        position = array("wheel", "position", wheel.get("position", [0.0, 0.0, 0.0]), "[x, y, z]")
        if axis.shape != (3,) or np.linalg.norm(axis) == 0:
            raise ModelError("wheel.axis", "must be a non-zero [x, y, z]")
        if position.shape != (3,):
            raise ModelError("wheel.position", "must be [x, y, z]")
        seed = wheel.get("seed", 0)
        if isinstance(seed, bool) or not isinstance(seed, int):
            raise ModelError("wheel.seed", f"must be an integer, got {seed!r}")
        rng = np.random.default_rng(seed)
        channels = {}
        for name in CHANNEL_NAMES:
            rows = values.get(name, [])
            if not isinstance(rows, list):
                raise ModelError(name, f"must be an array of tables ([[{name}]])")
            kind = "moment" if name.endswith("moment") else "force"
            orders, coefs, phases = [], [], []
            for k, row in enumerate(rows):
                where = f"{name}[{k}]"
                for key in row:
                    if key not in _HARMONIC_KEYS:
                        raise ModelError(f"{where}.{key}", "unknown key; expected harmonic, coefficient, unit, phase")
                for key in ("harmonic", "coefficient", "unit"):
                    if key not in row:
                        raise ModelError(f"{where}.{key}", "missing required key")
                unit = row["unit"]
                if unit not in WHEEL_UNITS[kind]:
                    raise ModelError(f"{where}.unit", f"unknown unit {unit!r} for a {kind}; use one of "
                                                      + ", ".join(repr(u) for u in WHEEL_UNITS[kind]))
                h = number(where, "harmonic", row["harmonic"])
                c = number(where, "coefficient", row["coefficient"])
                if h <= 0:
                    raise ModelError(f"{where}.harmonic", f"must be positive, got {h!r}")
                if c < 0:
                    raise ModelError(f"{where}.coefficient", f"must not be negative, got {c!r}")
                orders.append(h)
                coefs.append(c * WHEEL_UNITS[kind][unit])
                phases.append(np.deg2rad(number(where, "phase", row["phase"])) if "phase" in row
                              else rng.uniform(0, 2 * np.pi))
            channels[name] = Harmonics(np.array(orders), np.array(coefs), np.array(phases))
    except ModelError as exc:
        raise exc.with_source(source) from None
    return WheelModel(channels, speed, axis, position, np.asarray(mount_point, dtype=float))


def default_wheel_path():
    """Path of the shipped example wheel (Ithaco E-wheel)."""
    return resources.files("microvib.data").joinpath("ithaco_e_wheel.toml")
