"""Model files: TOML in, :class:`~microvib.model.Simulator` out (the edge of the package).

Angles are in degrees here and nowhere else. Every error names the file and
the key (``[section] key``); unknown keys are refused with a suggestion.
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from .errors import InputFileError, ModelError
from .model import Simulator, hexapod_joints
from .textfile import read_text

DEFAULT_MODEL_NAME = "paper_simulator.toml"

#: section -> key -> (unit, required, kind); kind is "number", "vector3", "inertia" or "joints".
SCHEMA: dict[str, dict[str, tuple[str, bool, str]]] = {
    "geometry": {
        "platform_radius": ("m", False, "number"),
        "base_radius": ("m", False, "number"),
        "height": ("m", False, "number"),
        "platform_angle": ("deg", False, "number"),
        "base_angle": ("deg", False, "number"),
        "mount_offset": ("m", False, "number"),
        "base_joints": ("m", False, "joints"),
        "platform_joints": ("m", False, "joints"),
    },
    "platform": {
        "mass": ("kg", True, "number"),
        "com": ("m", True, "vector3"),
        "inertia": ("kg m^2", True, "inertia"),
    },
    "legs": {
        "upper_mass": ("kg", True, "number"),
        "upper_com": ("m", True, "number"),
        "upper_inertia": ("kg m^2", True, "number"),
        "lower_mass": ("kg", True, "number"),
        "lower_com": ("m", True, "number"),
        "lower_inertia": ("kg m^2", True, "number"),
        "stiffness": ("N/m", True, "number"),
        "damping": ("N s/m", False, "number"),
        "max_force": ("N", False, "number"),
        "max_stroke": ("m", False, "number"),
    },
    # optional: a drive of leg forces whose legs give force_gain times the command (a calibration's result)
    "drive": {
        "force_gain": ("", False, "per_leg"),
        "hold": ("", False, "string"),
        "delay": ("s", False, "number"),
    },
    # optional; when given, force_constant, resistance, inductance and amplifier are required
    "actuators": {
        "force_constant": ("N/A", False, "per_leg"),
        "resistance": ("ohm", False, "per_leg"),
        "inductance": ("H", False, "per_leg"),
        "amplifier": ("", False, "string"),
        "amplifier_gain": ("A/V or V/V", False, "per_leg"),
        "current_bandwidth": ("Hz", False, "number"),
        "max_current": ("A", False, "number"),
        "max_voltage": ("V", False, "number"),
    },
}

#: Simulator attribute -> the model file's key, for errors raised by :func:`microvib.model.validate`.
MODEL_FILE_KEYS = {
    "base_joints": "geometry.base_joints",
    "platform_joints": "geometry.platform_joints",
    "platform_origin": "geometry.height",
    "platform_com": "platform.com",
    "platform_inertia": "platform.inertia",
    "platform_mass": "platform.mass",
    "upper_mass": "legs.upper_mass",
    "lower_mass": "legs.lower_mass",
    "upper_com": "legs.upper_com",
    "lower_com": "legs.lower_com",
    "upper_inertia": "legs.upper_inertia",
    "lower_inertia": "legs.lower_inertia",
    "stiffness": "legs.stiffness",
    "damping": "legs.damping",
    "mount_offset": "geometry.mount_offset",
    "max_force": "legs.max_force",
    "max_stroke": "legs.max_stroke",
    "force_gain": "drive.force_gain",
}

_CIRCLE_KEYS = ("platform_radius", "base_radius", "height", "platform_angle", "base_angle")


@dataclass(frozen=True)
class LoadedModel:
    """A model with where it came from."""

    simulator: Simulator
    source: str          #: file path, or "built-in default"
    text: str            #: the file's text
    values: dict         #: the parsed TOML

    @property
    def sha256(self) -> str:
        """Hash of the model file's text, to tie outputs to the model."""
        return hashlib.sha256(self.text.encode()).hexdigest()


def default_model_text() -> str:
    """Text of the built-in default model (the paper's simulator)."""
    return resources.files("microvib.data").joinpath(DEFAULT_MODEL_NAME).read_text()


def load_model(path: str | Path | None = None) -> LoadedModel:
    """Read a model file (the built-in paper simulator when ``path`` is None).

    Raises
    ------
    ModelError
        Naming the file and the offending key.
    """
    return _load_model_and_rig(path)[0]


def _load_model_and_rig(path):
    """The model of a file and, for its ``[measurement]`` table (checked here), its rig (None without one)."""
    if path is None:
        source, text = "built-in default model", default_model_text()
    else:
        source = str(path)
        text = _read_toml_text(path, "model")
    try:
        values = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ModelError("", f"not valid TOML: {exc}", source) from None
    try:
        simulator = simulator_from_dict({k: v for k, v in values.items() if k != "measurement"})
        path = drive_path_from_table(values.get("drive", {}))
        rig = rig_from_table(simulator, values["measurement"], path) if "measurement" in values else None
    except ModelError as exc:
        raise exc.with_source(source) from None
    return LoadedModel(simulator, source, text, values), rig


def _read_toml_text(path, what: str) -> str:
    try:
        return read_text(path)
    except InputFileError as exc:
        message = f"{what} file not found" if exc.message == "file not found" else exc.message
        if exc.line is not None:
            message += f" (line {exc.line})"
        raise ModelError("", message, str(path)) from None


def _read_toml(path, what: str) -> tuple[str, dict]:
    """The text and parsed TOML of a ``what`` file (model, wheel, plate, rig, tolerance); errors name the file."""
    text = _read_toml_text(path, what)
    try:
        return text, tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ModelError("", f"not valid TOML: {exc}", str(path)) from None


def _number(section: str, key: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ModelError(f"{section}.{key}", f"must be a number, got {type(value).__name__} {value!r}")
    if not np.isfinite(value):
        raise ModelError(f"{section}.{key}", f"must be finite, got {value!r}")
    return float(value)


def _array(section: str, key: str, value, shape_text: str) -> np.ndarray:
    def flat(v):
        return [x for row in v for x in (row if isinstance(row, list) else [row])]
    if not isinstance(value, list) or any(isinstance(x, list) for row in value if isinstance(row, list)
                                          for x in row):
        raise ModelError(f"{section}.{key}", f"must be {shape_text}, got {value!r}")
    for x in flat(value):
        _number(section, key, x)
    try:
        return np.array(value, dtype=float)
    except ValueError:
        raise ModelError(f"{section}.{key}", f"must be {shape_text} (ragged rows), got {value!r}") from None


def _refuse_unknown(keys, allowed, section: str) -> None:
    """:class:`ModelError` for the first of ``keys`` not in ``allowed``, naming ``section.key`` with a suggestion."""
    for key in keys:
        if key not in allowed:
            hint = difflib.get_close_matches(key, list(allowed), n=1)
            raise ModelError(f"{section}.{key}", "unknown key" + (f" (did you mean {hint[0]!r}?)" if hint else ""))


def _check_keys(values: dict) -> None:
    for section, body in values.items():
        if section not in SCHEMA:
            hint = difflib.get_close_matches(section, SCHEMA, n=1)
            raise ModelError(section, "unknown section" + (f" (did you mean [{hint[0]}]?)" if hint else "")
                             + f"; sections are {', '.join('[' + s + ']' for s in SCHEMA)}")
        if not isinstance(body, dict):
            raise ModelError(section, "must be a table ([section] header)")
        _refuse_unknown(body, SCHEMA[section], section)
    for section, keys in SCHEMA.items():
        for key, (_, required, _) in keys.items():
            if required and key not in values.get(section, {}):
                raise ModelError(f"{section}.{key}", "missing required key")


def simulator_from_dict(values: dict) -> Simulator:
    """Build a :class:`Simulator` from parsed model-file values (degrees -> radians here)."""
    _check_keys(values)
    geo = values.get("geometry", {})
    explicit = [k for k in ("base_joints", "platform_joints") if k in geo]
    circle = [k for k in _CIRCLE_KEYS if k in geo]
    if explicit:
        if len(explicit) != 2:
            missing = ({"base_joints", "platform_joints"} - set(explicit)).pop()
            raise ModelError(f"geometry.{missing}", "missing: base_joints and platform_joints go together")
        if circle:
            raise ModelError(f"geometry.{circle[0]}", "cannot be combined with base_joints/platform_joints")
        base = _array("geometry", "base_joints", geo["base_joints"], "six [x, y, z] rows")
        top = _array("geometry", "platform_joints", geo["platform_joints"], "six [x, y, z] rows")
        for key, arr in (("base_joints", base), ("platform_joints", top)):
            if arr.shape != (6, 3):
                raise ModelError(f"geometry.{key}", f"must be six [x, y, z] rows, got shape {arr.shape}")
        # Explicit joints are all given in {B} at the nominal pose; {P} sits at
        # the centre of the platform joints, parallel to {B} (paper §3.1).
        origin = top.mean(axis=0)
        top = top - origin
    else:
        for key in _CIRCLE_KEYS:
            if key not in geo:
                raise ModelError(f"geometry.{key}", "missing required key (or give base_joints and platform_joints)")
        radius_p = _number("geometry", "platform_radius", geo["platform_radius"])
        radius_b = _number("geometry", "base_radius", geo["base_radius"])
        height = _number("geometry", "height", geo["height"])
        for key, value in (("platform_radius", radius_p), ("base_radius", radius_b), ("height", height)):
            if value <= 0:
                raise ModelError(f"geometry.{key}", f"must be positive, got {value!r}")
        angles = {}
        for key in ("platform_angle", "base_angle"):
            angles[key] = _number("geometry", key, geo[key])
            if not 0.0 <= angles[key] < 120.0:
                raise ModelError(f"geometry.{key}", f"must lie in [0, 120) degrees, got {angles[key]!r}")
        top = hexapod_joints(radius_p, np.deg2rad(angles["platform_angle"]))
        base = hexapod_joints(radius_b, np.deg2rad(angles["base_angle"]))
        origin = np.array([0.0, 0.0, height])

    plat, legs = values["platform"], values["legs"]
    com = _array("platform", "com", plat["com"], "[x, y, z]")
    if com.shape != (3,):
        raise ModelError("platform.com", f"must be [x, y, z], got {plat['com']!r}")
    inertia = _array("platform", "inertia", plat["inertia"], "three principal values or a 3x3 matrix")
    if inertia.shape == (3,):
        inertia = np.diag(inertia)
    elif inertia.shape != (3, 3):
        raise ModelError("platform.inertia",
                         f"must be three principal values or a 3x3 matrix, got shape {inertia.shape}")
    opt = {k: _number("legs", k, legs[k]) for k in ("max_force", "max_stroke") if k in legs}
    if "actuators" in values:
        opt["actuators"] = actuators_from_dict(values["actuators"])
    if "force_gain" in values.get("drive", {}):
        opt["force_gain"] = _per_channel("drive", "force_gain", values["drive"]["force_gain"], 6)
    try:
        return Simulator(
            base_joints=base,
            platform_joints=top,
            platform_origin=origin,
            platform_mass=_number("platform", "mass", plat["mass"]),
            platform_com=com,
            platform_inertia=inertia,
            upper_mass=_number("legs", "upper_mass", legs["upper_mass"]),
            upper_com=_number("legs", "upper_com", legs["upper_com"]),
            upper_inertia=_number("legs", "upper_inertia", legs["upper_inertia"]),
            lower_mass=_number("legs", "lower_mass", legs["lower_mass"]),
            lower_com=_number("legs", "lower_com", legs["lower_com"]),
            lower_inertia=_number("legs", "lower_inertia", legs["lower_inertia"]),
            stiffness=_number("legs", "stiffness", legs["stiffness"]),
            damping=_number("legs", "damping", legs.get("damping", 0.0)),
            mount_offset=_number("geometry", "mount_offset", geo.get("mount_offset", 0.0)),
            **opt,
        )
    except ModelError as exc:           # the model names its attribute; a file's user knows the key
        raise ModelError(MODEL_FILE_KEYS.get(exc.field, exc.field), exc.message) from None


def drive_path_from_table(table: dict):
    """The :class:`~microvib.drive_path.DrivePath` a ``[drive]`` table declares (``hold``, ``delay``); the
    default (a zero-order hold, no delay) for what it leaves out."""
    from .drive_path import DEFAULT_PATH, DrivePath

    if "hold" not in table and "delay" not in table:
        return DEFAULT_PATH
    hold = table.get("hold", DEFAULT_PATH.hold)
    if not isinstance(hold, str):
        raise ModelError("drive.hold", f"must be a string, 'zoh' or 'none', got {hold!r}")
    return DrivePath(hold, _number("drive", "delay", table.get("delay", 0.0)))


def declared_path(loaded: "LoadedModel"):
    """The drive path ``loaded``'s ``[drive]`` table declares, or None where it declares none."""
    table = loaded.values.get("drive", {})
    return drive_path_from_table(table) if ("hold" in table or "delay" in table) else None


def actuators_from_dict(table: dict):
    """:class:`~microvib.actuators.Actuators` from an ``[actuators]`` table (each per-leg key one value or six)."""
    from .actuators import Actuators

    for key in ("force_constant", "resistance", "inductance", "amplifier"):
        if key not in table:
            raise ModelError(f"actuators.{key}", "missing required key")
    amplifier = table["amplifier"]
    if not isinstance(amplifier, str):
        raise ModelError("actuators.amplifier", f"must be 'current' or 'voltage', got {amplifier!r}")
    options = {key: _per_channel("actuators", key, table[key], 6)
               for key in ("force_constant", "resistance", "inductance", "amplifier_gain") if key in table}
    options.update({key: _number("actuators", key, table[key])
                    for key in ("current_bandwidth", "max_current", "max_voltage") if key in table})
    return Actuators(amplifier=amplifier, **options)


def describe(loaded: LoadedModel) -> str:
    """The effective model as text, with units (``microvib config show``): a model file that loads back as the
    same model, each key's unit in a comment, the derived quantities in comments after it."""
    sim = loaded.simulator
    fmt = _toml_value
    lines = [f"# model: {loaded.source}", f"# sha256: {loaded.sha256}"]
    for section, keys in SCHEMA.items():
        given = loaded.values.get(section, {})
        body = []
        for key, (unit, _, _) in keys.items():
            if key in given:
                body.append(f"{key} = {fmt(given[key])}  # [{unit}]" if unit else f"{key} = {fmt(given[key])}")
            elif (section, key) in (("legs", "damping"), ("geometry", "mount_offset")):
                body.append(f"{key} = 0.0  # [{unit}] (default)")
        if body:
            lines += [f"[{section}]"] + body
    measurement = loaded.values.get("measurement")
    if measurement is not None:
        table = dict(measurement)
        plate = table.pop("plate", None)
        lines.append("[measurement]")
        lines += [f"{k} = {fmt(v)}" + (f"  # [{MEASUREMENT_KEYS[k]}]" if MEASUREMENT_KEYS.get(k) else "")
                  for k, v in table.items()]
        if plate is not None:
            lines += ["[measurement.plate]"] + [f"{k} = {fmt(v)}" for k, v in plate.items()]
    lines.append("# derived")
    lines.append(f"# nominal leg lengths [m]: {np.array2string(sim.nominal_leg_lengths, precision=6)}")
    lines.append(f"# moving mass [kg]: {sim.moving_mass:.6g}")
    with np.printoptions(precision=6, suppress=True):
        lines.append("# base joints B_i in {B} [m]:")
        lines += [f"#   leg {i + 1}: {row}" for i, row in enumerate(sim.base_joints)]
        lines.append("# platform joints P_i in {P} [m]:")
        lines += [f"#   leg {i + 1}: {row}" for i, row in enumerate(sim.platform_joints)]
    return "\n".join(lines)


# --- wheel files ------------------------------------------------------------

#: unit name -> factor to SI, per kind of channel
WHEEL_UNITS = {
    "force": {"kg m": 1.0, "g cm": 1e-5, "N/rpm^2": (60 / (2 * np.pi)) ** 2},
    "moment": {"kg m^2": 1.0, "g cm^2": 1e-7, "N m/rpm^2": (60 / (2 * np.pi)) ** 2},
}
_WHEEL_KEYS = {"name", "speed_rpm", "max_speed_rpm", "axis", "position", "seed", "run_up"}
_RUN_UP_KEYS = {"start_rpm", "end_rpm", "duration"}
_HARMONIC_KEYS = {"harmonic", "coefficient", "unit", "phase"}


def load_wheel(path, mount_point):
    """Read a wheel file (TOML) into a :class:`~microvib.wheel.WheelModel`.

    Raises :class:`ModelError` naming the file and the key.
    """
    from .wheel import CHANNEL_NAMES, RPM, Harmonics, SpeedProfile, WheelModel

    source = str(path)
    _, values = _read_toml(path, "wheel")
    try:
        for section in values:
            if section != "wheel" and section not in CHANNEL_NAMES:
                raise ModelError(section, "unknown section; expected [wheel] and [["
                                 + "]], [[".join(CHANNEL_NAMES) + "]]")
        wheel = values.get("wheel")
        if not isinstance(wheel, dict):
            raise ModelError("wheel", "missing [wheel] table")
        _refuse_unknown(wheel, _WHEEL_KEYS, "wheel")
        vmax = _number("wheel", "max_speed_rpm", wheel["max_speed_rpm"]) if "max_speed_rpm" in wheel else np.inf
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
            start = _number("wheel.run_up", "start_rpm", ru["start_rpm"])
            end = _number("wheel.run_up", "end_rpm", ru["end_rpm"])
            dur = _number("wheel.run_up", "duration", ru["duration"])
            if dur <= 0:
                raise ModelError("wheel.run_up.duration", f"must be positive, got {dur!r}")
            speed = SpeedProfile(start * RPM, end * RPM, dur)
            top = max(abs(start), abs(end))
        elif "speed_rpm" in wheel:
            top = abs(_number("wheel", "speed_rpm", wheel["speed_rpm"]))
            speed = SpeedProfile(wheel["speed_rpm"] * RPM, wheel["speed_rpm"] * RPM)
        else:
            raise ModelError("wheel.speed_rpm", "missing: give speed_rpm or a [wheel.run_up] table")
        if top > vmax:
            raise ModelError("wheel.speed_rpm", f"speed {top:g} rpm exceeds max_speed_rpm {vmax:g}")
        axis = _array("wheel", "axis", wheel.get("axis", [0.0, 0.0, 1.0]), "[x, y, z]")
        position = _array("wheel", "position", wheel.get("position", [0.0, 0.0, 0.0]), "[x, y, z]")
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
                h = _number(where, "harmonic", row["harmonic"])
                c = _number(where, "coefficient", row["coefficient"])
                if h <= 0:
                    raise ModelError(f"{where}.harmonic", f"must be positive, got {h!r}")
                if c < 0:
                    raise ModelError(f"{where}.coefficient", f"must not be negative, got {c!r}")
                orders.append(h)
                coefs.append(c * WHEEL_UNITS[kind][unit])
                phases.append(np.deg2rad(_number(where, "phase", row["phase"])) if "phase" in row
                              else rng.uniform(0, 2 * np.pi))
            channels[name] = Harmonics(np.array(orders), np.array(coefs), np.array(phases))
    except ModelError as exc:
        raise exc.with_source(source) from None
    return WheelModel(channels, speed, axis, position, np.asarray(mount_point, dtype=float))


def default_wheel_path():
    """Path of the shipped example wheel (Ithaco E-wheel)."""
    return resources.files("microvib.data").joinpath("ithaco_e_wheel.toml")


# --- force plate files --------------------------------------------------------

#: key -> (unit, required) of a ``[plate]`` table.
PLATE_KEYS = {
    "sensor_offset_x": ("m", True), "sensor_offset_y": ("m", True), "sensor_depth": ("m", True),
    "mount_x": ("m", False), "mount_y": ("m", False), "yaw": ("deg", False),
}


def plate_from_dict(table: dict, section: str = "plate"):
    """A :class:`~microvib.plate.ForcePlate` from a ``[plate]`` table (``yaw`` in degrees here)."""
    from .plate import ForcePlate

    if not isinstance(table, dict):
        raise ModelError(section, "must be a table")
    _refuse_unknown(table, PLATE_KEYS, section)
    values = {}
    for key, (_, required) in PLATE_KEYS.items():
        if key in table:
            values[key] = _number(section, key, table[key])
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
    _, values = _read_toml(path, "plate")
    try:
        for section in values:
            if section != "plate":
                raise ModelError(section, "unknown section; a plate file has one [plate] table")
        if "plate" not in values:
            raise ModelError("plate", "missing [plate] table")
        return plate_from_dict(values["plate"])
    except ModelError as exc:
        raise exc.with_source(source) from None


# --- rig files ----------------------------------------------------------------

#: key -> unit of a rig file's ``[measurement]`` table (``plate`` is a sub-table).
MEASUREMENT_KEYS = {
    "kind": "", "sensitivity": "relative", "cross_talk": "", "natural_frequency": "Hz", "damping_ratio": "",
    "noise_density": "N/sqrt(Hz), N m/sqrt(Hz)", "anti_alias_hz": "Hz", "anti_alias_order": "", "latency": "s",
    "oversampling": "", "seed": "", "plate": "", "mount_frequency": "Hz", "mount_damping_ratio": "",
    "output_matrix": "",
}


@dataclass(frozen=True)
class LoadedRig:
    """A rig file: the machine as built (a model), its transducer and measuring chain, and where it came from."""

    model: LoadedModel
    rig: object          #: :class:`microvib.rig.VirtualRig`


def load_rig(path) -> LoadedRig:
    """Read a rig file: a model file (the machine as built, ``[drive] force_gain`` its legs' actual over
    commanded forces, ``[drive] hold`` and ``delay`` its DAC's) with an optional ``[measurement]`` table.

    Without ``[measurement]`` the rig measures ideally (the wrench itself, no
    noise, no delay). Errors name the file and the key.
    """
    loaded, rig = _load_model_and_rig(path)
    if rig is None:                      # no [measurement]: the ideal transducer
        rig = rig_from_table(loaded.simulator, {}, drive_path_from_table(loaded.values.get("drive", {})))
    return LoadedRig(loaded, rig)


def model_rig(loaded: LoadedModel, table: dict | None = None):
    """The :class:`~microvib.rig.VirtualRig` of a model file as the loop models it: its machine, its
    ``[drive]`` path and the ``[measurement]`` chain it declares (or ``table``)."""
    chain = loaded.values.get("measurement", {}) if table is None else table
    return rig_from_table(loaded.simulator, chain, drive_path_from_table(loaded.values.get("drive", {})))


def rig_from_table(simulator: Simulator, table: dict, path=None):
    """The :class:`~microvib.rig.VirtualRig` of ``simulator`` measured as a ``[measurement]`` table says, its
    drive through ``path`` (a :class:`~microvib.drive_path.DrivePath`; the default hold when None)."""
    from .drive_path import DEFAULT_PATH
    from .rig import VirtualRig

    if not isinstance(table, dict):
        raise ModelError("measurement", "must be a table")
    _refuse_unknown(table, MEASUREMENT_KEYS, "measurement")
    kind = table.get("kind", "ideal")
    if kind not in ("ideal", "plate"):
        raise ModelError("measurement.kind", f"must be 'ideal' or 'plate', got {kind!r}")
    if (kind == "plate") != ("plate" in table):
        raise ModelError("measurement.plate", "kind = 'plate' goes with a [measurement.plate] table, and only it")
    plate = plate_from_dict(table["plate"], "measurement.plate") if kind == "plate" else None
    channels = 6 if plate is None else 8
    options = {}
    for key, name in (("sensitivity", "sensitivity_error"), ("natural_frequency", "natural_frequency"),
                      ("damping_ratio", "damping_ratio"), ("noise_density", "noise_density")):
        if key in table:
            options[name] = _per_channel("measurement", key, table[key], channels)
    if "cross_talk" in table:
        matrix = _array("measurement", "cross_talk", table["cross_talk"], f"a {channels}x{channels} matrix")
        if matrix.shape != (channels, channels):
            raise ModelError("measurement.cross_talk", f"must be a {channels}x{channels} matrix, got shape "
                                                       f"{matrix.shape}")
        options["cross_talk"] = matrix
    if "output_matrix" in table:
        matrix = _array("measurement", "output_matrix", table["output_matrix"], "a 6x6 matrix")
        if matrix.shape != (6, 6):
            raise ModelError("measurement.output_matrix", f"must be a 6x6 matrix, got shape {matrix.shape}")
        options["output_matrix"] = matrix
    for key in ("anti_alias_hz", "latency", "mount_frequency", "mount_damping_ratio"):
        if key in table:
            options[key] = _number("measurement", key, table[key])
    for key in ("anti_alias_order", "oversampling", "seed"):
        if key in table:
            value = table[key]
            if isinstance(value, bool) or not isinstance(value, int) or value < (0 if key == "seed" else 1):
                raise ModelError(f"measurement.{key}", f"must be a whole number, got {value!r}")
            options[key] = value
    rig = VirtualRig(simulator, plate, path=DEFAULT_PATH if path is None else path, **options)
    rig._chains(20_000.0)         # validates the chain's settings now, naming the key
    return rig


def _per_channel(section: str, key: str, value, channels: int) -> np.ndarray:
    """One number for every channel, or a list of ``channels`` numbers."""
    if isinstance(value, list):
        arr = _array(section, key, value, f"a number or {channels} numbers")
        if arr.shape != (channels,):
            raise ModelError(f"{section}.{key}", f"must be a number or {channels} numbers, got {len(value)}")
        return arr
    return np.full(channels, _number(section, key, value))


# --- drawing a machine as built -----------------------------------------------

#: key -> (unit, meaning) of a tolerance file's ``[tolerances]`` table. Relative tolerances are the half-width
#: of a uniform distribution about the design; ``joint_position`` moves each joint that far in a random direction.
TOLERANCE_KEYS = {
    "joint_position": ("m", "each of the 12 joints moved this far, in a random direction"),
    "platform_mass": ("relative", "uniform within +- this"),
    "platform_inertia": ("relative", "each principal value, uniform within +- this"),
    "leg_mass": ("relative", "upper and lower parts of each leg, uniform within +- this"),
    "stiffness": ("relative", "uniform within +- this"),
    "damping": ("N s/m", "uniform in [0, this], added to the design's"),
    "force_gain": ("relative", "each leg's actual over commanded force (with [actuators]: its force constant), "
                               "uniform within 1 +- this"),
    "sensitivity": ("relative", "each measured channel's gain error, uniform within +- this"),
    "cross_talk": ("relative", "each channel's pick-up of each other channel, uniform within +- this (drawn "
                               "into [measurement] cross_talk)"),
    "platform_com": ("m", "the platform's centroid moved this far, in a random direction"),
    "natural_frequency": ("relative", "the measuring chain's sensor resonance, uniform within +- this"),
    "damping_ratio": ("relative", "the sensor resonance's damping ratio, uniform within +- this"),
}


def read_tolerances(path) -> tuple[dict, dict]:
    """A tolerance file's ``[tolerances]`` as numbers (:data:`TOLERANCE_KEYS`), and the whole parsed file."""
    source = str(path)
    _, values = _read_toml(path, "tolerance")
    try:
        for section in values:
            if section not in ("tolerances", "measurement"):
                raise ModelError(section, "unknown section; a tolerance file has [tolerances] and [measurement]")
        tol = values.get("tolerances", {})
        _refuse_unknown(tol, TOLERANCE_KEYS, "tolerances")
        t = {k: _number("tolerances", k, v) for k, v in tol.items()}
        for key, value in t.items():
            if value < 0 or (TOLERANCE_KEYS[key][0] == "relative" and value >= 1.0):
                raise ModelError(f"tolerances.{key}", f"must be >= 0 (and below 1 if relative: the drawn value "
                                                      f"stays positive), got {value!r}")
    except ModelError as exc:
        raise exc.with_source(source) from None
    return t, values


def declared_chain(table: dict) -> dict:
    """What an acquisition declares of its chain: a ``[measurement]`` table without the channels' sensitivity
    errors, cross talk and output matrix (a calibration's to find, not to be told)."""
    return {k: v for k, v in table.items() if k not in ("sensitivity", "cross_talk", "output_matrix")}


def draw_rig_text(design: LoadedModel, tolerances_path, seed: int) -> str:
    """A rig file (TOML text) for a machine drawn at random from ``design`` and a tolerance file.

    The tolerance file has a ``[tolerances]`` table (:data:`TOLERANCE_KEYS`) and
    optionally a ``[measurement]`` table, copied into the rig with the drawn
    sensitivities. The design's legs share one mass and stiffness, so the
    drawn values are common to the six legs (their mean); the joint offsets,
    force gains and sensitivities are drawn one by one.
    """
    source = str(tolerances_path)
    t, values = read_tolerances(tolerances_path)
    sim = design.simulator
    rng = np.random.default_rng(seed)

    def spread(key, n=None):
        return rng.uniform(-1, 1, n) * t.get(key, 0.0)

    def moved(joints):
        d = rng.normal(size=joints.shape)
        return joints + t.get("joint_position", 0.0) * d / np.linalg.norm(d, axis=1, keepdims=True)

    base = moved(sim.base_joints)
    top = moved(sim.platform_joints + sim.platform_origin)
    principal, axes = np.linalg.eigh(sim.platform_inertia)          # scaled along its own principal axes
    for _ in range(1000):       # a rigid body's principal inertias keep the triangle inequality: draw until so
        drawn = principal * (1 + spread("platform_inertia", 3))
        if drawn[0] + drawn[1] >= drawn[2]:
            break
    else:
        raise ModelError("tolerances.platform_inertia", "no drawn inertia keeps the triangle inequality", source)
    inertia = axes @ np.diag(drawn) @ axes.T
    leg = 1 + spread("leg_mass")
    gains = 1 + spread("force_gain", 6)
    measurement = dict(values.get("measurement", {}))
    kind = measurement.get("kind", "ideal")
    channels = 8 if kind == "plate" else 6
    sensitivity = spread("sensitivity", channels)
    platform_mass = sim.platform_mass * (1 + spread("platform_mass"))
    stiffness = sim.stiffness * (1 + spread("stiffness"))
    damping = sim.damping + rng.uniform(0, 1) * t.get("damping", 0.0)
    given = measurement.get("sensitivity", 0.0)
    measurement["sensitivity"] = (np.broadcast_to(np.asarray(given, dtype=float), (channels,)) + sensitivity).tolist()
    # drawn last, and only when asked for, so that the draws above are those of files without these keys
    com = sim.platform_com
    if "platform_com" in t:
        d = rng.normal(size=3)
        com = com + t["platform_com"] * d / np.linalg.norm(d)
    if "cross_talk" in t:
        given = np.asarray(measurement.get("cross_talk", np.eye(channels)), dtype=float)
        drawn = rng.uniform(-1, 1, (channels, channels)) * t["cross_talk"]
        np.fill_diagonal(drawn, 0.0)
        measurement["cross_talk"] = (given + drawn).tolist()
    for key in ("natural_frequency", "damping_ratio"):
        if key in t:
            if key not in measurement:
                raise ModelError(f"tolerances.{key}", f"the [measurement] table declares no {key} to vary",
                                 source)
            measurement[key] = float(measurement[key]) * (1 + spread(key))
    coils = sim.actuators
    gain_of = ({"force_gain": gains} if coils is None        # a force drive: the legs' gains
               else {"actuators": dataclasses.replace(coils, force_constant=coils.force_constant * gains)})
    try:                                   # the drawn machine must itself be a valid model
        drawn_machine = sim.replace(
            base_joints=base, platform_joints=top - top.mean(axis=0), platform_origin=top.mean(axis=0),
            platform_mass=platform_mass, platform_com=com, platform_inertia=0.5 * (inertia + inertia.T),
            upper_mass=sim.upper_mass * leg,
            lower_mass=sim.lower_mass * leg, stiffness=stiffness, damping=damping, **gain_of)
    except ModelError as exc:
        raise ModelError("tolerances", f"the drawn machine is not a valid model ({exc}): tolerances too wide?",
                         source) from None
    return model_file_text(drawn_machine, f"A machine as built, drawn from {design.source} and {source} with seed "
                                          f"{seed}.", measurement)


def _toml_value(v) -> str:
    """A TOML value: numbers at full precision, lists, booleans, strings (escaped as JSON escapes them)."""
    import json
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    return repr(v) if isinstance(v, int) else repr(float(v))


def model_file_text(sim: Simulator, comment: str, measurement: dict | None = None, path=None) -> str:
    """A model file (TOML text) for ``sim``: joints explicit in ``{B}``, every value at full precision.

    ``measurement`` (a ``[measurement]`` table, with an optional ``plate``
    sub-table) makes it a rig file as well; ``path`` (a
    :class:`~microvib.drive_path.DrivePath`) is written as ``[drive] hold`` and ``delay``.
    ``load_model`` of the text gives ``sim`` (and the path) back.
    """
    fmt = _toml_value
    lines = [f"# {line}" for line in comment.splitlines()]
    lines += ["[geometry]", f"base_joints = {fmt(sim.base_joints.tolist())}",
              f"platform_joints = {fmt((sim.platform_joints + sim.platform_origin).tolist())}",
              f"mount_offset = {fmt(sim.mount_offset)}", "", "[platform]", f"mass = {fmt(sim.platform_mass)}",
              f"com = {fmt(sim.platform_com.tolist())}", f"inertia = {fmt(sim.platform_inertia.tolist())}", "",
              "[legs]"]
    lines += [f"{key} = {fmt(getattr(sim, key))}" for key in ("upper_mass", "upper_com", "upper_inertia", "lower_mass",
                                                              "lower_com", "lower_inertia", "stiffness", "damping")]
    lines += [f"{key} = {fmt(getattr(sim, key))}" for key in ("max_force", "max_stroke") if getattr(sim, key) is not None]
    drive = [f"force_gain = {fmt(sim.force_gain.tolist())}"] if np.any(sim.force_gain != 1.0) else []
    if path is not None:
        drive += [f"hold = {fmt(path.hold)}", f"delay = {fmt(path.delay)}"]
    if drive:
        lines += ["", "[drive]"] + drive
    coils = sim.actuators
    if coils is not None:
        lines += ["", "[actuators]", f"force_constant = {fmt(coils.force_constant.tolist())}",
                  f"resistance = {fmt(coils.resistance.tolist())}", f"inductance = {fmt(coils.inductance.tolist())}",
                  f"amplifier = {fmt(coils.amplifier)}", f"amplifier_gain = {fmt(coils.amplifier_gain.tolist())}"]
        lines += [f"{key} = {fmt(getattr(coils, key))}" for key in ("current_bandwidth", "max_current", "max_voltage")
                  if getattr(coils, key) is not None]
    if measurement is not None:
        measurement = dict(measurement)
        plate = measurement.pop("plate", None)
        lines += ["", "[measurement]"] + [f"{k} = {fmt(v)}" for k, v in measurement.items()]
        if plate is not None:
            lines += ["", "[measurement.plate]"] + [f"{k} = {fmt(v)}" for k, v in plate.items()]
    return "\n".join(lines) + "\n"
