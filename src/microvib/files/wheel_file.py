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
_WHEEL_KEYS = {"name", "speed_rpm", "max_speed_rpm", "axis", "position", "seed", "run_up", "measured_speed_rpm"}
_MODE_KEYS = {"kind", "frequency_hz", "damping", "gyroscopic", "gains", "transmission"}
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
            if section not in ("wheel", "mode", "floor") and section not in CHANNEL_NAMES:
                raise ModelError(section, "unknown section; expected [wheel], [["
                                 + "]], [[".join(CHANNEL_NAMES) + "]], [[mode]] and [floor]")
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
        speed_range = _measured_range(wheel, speed)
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
        modes = tuple(_mode(k, row) for k, row in enumerate(_rows(values, "mode")))
        floor = _floor(values["floor"]) if "floor" in values else None
    except ModelError as exc:
        raise exc.with_source(source) from None
    return WheelModel(channels, speed, axis, position, np.asarray(mount_point, dtype=float), modes, floor,
                      speed_range)


def _rows(values, name):
    rows = values.get(name, [])
    if not isinstance(rows, list):
        raise ModelError(name, f"must be an array of tables ([[{name}]])")
    return rows


def _measured_range(wheel, speed):
    """``measured_speed_rpm = [lo, hi]`` in rad/s, the profile's speeds checked inside it; None when absent."""
    from ..disturbance.wheel import RPM

    if "measured_speed_rpm" not in wheel:
        return None
    lo, hi = array("wheel", "measured_speed_rpm", wheel["measured_speed_rpm"], "[low, high]")
    if not 0 < lo <= hi:
        raise ModelError("wheel.measured_speed_rpm", f"must be [low, high] with 0 < low <= high, got {[lo, hi]}")
    for label, value in (("speed", speed.start), ("speed", speed.end)):
        rpm = abs(value) / RPM
        if not lo * (1 - 1e-9) <= rpm <= hi * (1 + 1e-9):
            raise ModelError("wheel.speed_rpm" if speed.duration <= 0 else "wheel.run_up",
                             f"{label} {rpm:g} rpm is outside the measured range {lo:g}-{hi:g} rpm of this "
                             "fitted wheel: its model holds only where it was measured")
    return (lo * RPM, hi * RPM)


def _mode(k, row):
    from ..disturbance.wheel import CHANNEL_NAMES
    from ..disturbance.wheel_modes import MODE_KINDS, TRANSMISSIONS, WheelMode

    where = f"mode[{k}]"
    refuse_unknown(row, _MODE_KEYS, where)
    for key in ("kind", "frequency_hz", "damping", "gains"):
        if key not in row:
            raise ModelError(f"{where}.{key}", "missing required key")
    if row["kind"] not in MODE_KINDS:
        raise ModelError(f"{where}.kind", f"must be one of {', '.join(MODE_KINDS)}, got {row['kind']!r}")
    f0, zeta = number(where, "frequency_hz", row["frequency_hz"]), number(where, "damping", row["damping"])
    a = number(where, "gyroscopic", row.get("gyroscopic", 0.0))
    if not f0 > 0 or not 0 < zeta < 1 or a < 0:
        raise ModelError(where, f"needs frequency_hz > 0, 0 < damping < 1, gyroscopic >= 0; got {f0!r}, {zeta!r}, "
                                f"{a!r}")
    gains = row["gains"]
    if not isinstance(gains, dict):
        raise ModelError(f"{where}.gains", "must be a table {channel = gain}")
    for c, g in gains.items():
        if c not in CHANNEL_NAMES:
            raise ModelError(f"{where}.gains.{c}", "unknown channel; use " + ", ".join(CHANNEL_NAMES))
        if number(f"{where}.gains", c, g) < 0:
            raise ModelError(f"{where}.gains.{c}", f"must not be negative, got {g!r}")
    # a mode written before transmissions were named passes its channels as the phenomenological amplification
    transmission = row.get("transmission", "resonant")
    if transmission not in TRANSMISSIONS:
        raise ModelError(f"{where}.transmission", f"must be one of {', '.join(TRANSMISSIONS)}, got {transmission!r}")
    if transmission == "rotor" and row["kind"] not in ("forward_whirl", "backward_whirl"):
        raise ModelError(f"{where}.transmission", "'rotor' is a whirl's transmission; a translation mode is 'mount'")
    return WheelMode(row["kind"], f0, zeta, {c: float(g) for c, g in gains.items()}, a, transmission)


def _floor(table):
    from ..disturbance.wheel import CHANNEL_NAMES
    from ..disturbance.wheel_modes import BroadbandFloor

    if not isinstance(table, dict) or "frequency_hz" not in table:
        raise ModelError("floor.frequency_hz", "missing required key")
    refuse_unknown(table, {"frequency_hz", *CHANNEL_NAMES}, "floor")
    f = array("floor", "frequency_hz", table["frequency_hz"], "[f1, f2, ...]")
    if f.ndim != 1 or f.size < 2 or np.any(np.diff(f) <= 0) or f[0] <= 0:
        raise ModelError("floor.frequency_hz", "must be two or more positive, increasing frequencies")
    asd = {}
    for c in CHANNEL_NAMES:
        if c in table:
            v = array("floor", c, table[c], "[asd1, asd2, ...]")
            if v.shape != f.shape or np.any(v <= 0):
                raise ModelError(f"floor.{c}", f"must hold {f.size} positive ASD values, one per frequency")
            asd[c] = v
    return BroadbandFloor(f, asd)


def wheel_toml(model, *, name: str, comments=()) -> str:
    """A wheel's model (:class:`~microvib.disturbance.wheel.WheelModel`) as wheel-file text that
    :func:`load_wheel` reads back: harmonics in SI units, modes, floor and measured speed range."""
    from ..disturbance.wheel import CHANNEL_NAMES, RPM

    def vec(v):
        return "[" + ", ".join(f"{float(x):.10g}" for x in v) + "]"

    out = [f"# {c}" for c in comments] + ["[wheel]", f"name = {name!r}".replace("'", '"'),
                                         f"speed_rpm = {abs(model.speed.end) / RPM:.10g}",
                                         f"axis = {vec(model.axis)}", f"position = {vec(model.position)}"]
    if model.speed_range is not None:
        out.append(f"measured_speed_rpm = {vec(np.asarray(model.speed_range) / RPM)}")
    for ch in CHANNEL_NAMES:
        hm = model.channels.get(ch)
        unit = "kg m^2" if ch.endswith("moment") else "kg m"
        for h, c, p in zip(hm.orders, hm.coefficients, hm.phases) if hm is not None else ():
            out += ["", f"[[{ch}]]", f"harmonic = {h:.10g}", f"coefficient = {c:.10g}", f'unit = "{unit}"',
                    f"phase = {np.rad2deg(p):.10g}"]
    for m in model.modes:
        gains = ", ".join(f"{c} = {g:.10g}" for c, g in m.gains.items())
        out += ["", "[[mode]]", f'kind = "{m.kind}"', f'transmission = "{m.transmission}"',
                f"frequency_hz = {m.frequency:.10g}", f"damping = {m.damping:.10g}",
                f"gyroscopic = {m.gyroscopic:.10g}", f"gains = {{ {gains} }}"]
    if model.floor is not None:
        out += ["", "[floor]", f"frequency_hz = {vec(model.floor.frequency)}"]
        out += [f"{c} = {vec(v)}" for c, v in model.floor.asd.items()]
    return "\n".join(out) + "\n"


def default_wheel_path():
    """Path of the shipped example wheel (Ithaco E-wheel)."""
    return resources.files("microvib.data").joinpath("ithaco_e_wheel.toml")


def demonstration_wheel_path():
    """Path of the shipped demonstration wheel with modes and floor (the truth that ``microvib wheel record`` measures
    by default)."""
    return resources.files("microvib.data").joinpath("demonstration_wheel.toml")
