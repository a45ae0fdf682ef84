"""Model files: TOML in, :class:`~microvib.mechanics.model.Simulator` out (the edge of the package).

Angles are in degrees here and nowhere else. Every error names the file and
the key (``[section] key``); unknown keys are refused with a suggestion.
"""

from __future__ import annotations

import difflib
import hashlib
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from ..errors import ModelError
from ..mechanics.model import Simulator, hexapod_joints
from .measurement_table import MEASUREMENT_KEYS, rig_from_table
from .toml_values import array, number, per_channel, read_toml_text, refuse_unknown, toml_value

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
        "max_rms_force": ("N", False, "number"),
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
        "max_rms_current": ("A", False, "number"),
    },
}

#: Simulator attribute -> the model file's key, for errors raised by :func:`microvib.mechanics.model.validate`.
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
    "max_rms_force": "legs.max_rms_force",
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


def load_model_text(text: str, source: str) -> LoadedModel:
    """:func:`load_model` of a model file's ``text``, told as ``source`` in errors."""
    return _load_model_and_rig(None, text, source)[0]


def _load_model_and_rig(path, text: str | None = None, source: str | None = None):
    """The model of a file (or of ``text``, told as ``source``) and, for its ``[measurement]`` table (checked
    here), its rig (None without one)."""
    if text is not None:
        source = source or "model text"
    elif path is None:
        source, text = "built-in default model", default_model_text()
    else:
        source = str(path)
        text = read_toml_text(path, "model")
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


def _check_keys(values: dict) -> None:
    for section, body in values.items():
        if section not in SCHEMA:
            known = [*SCHEMA, "measurement"]       # [measurement] is read beside the machine's sections
            hint = difflib.get_close_matches(section, known, n=1)
            raise ModelError(section, "unknown section" + (f" (did you mean [{hint[0]}]?)" if hint else "")
                             + f"; sections are {', '.join('[' + s + ']' for s in known)}")
        if not isinstance(body, dict):
            raise ModelError(section, "must be a table ([section] header)")
        refuse_unknown(body, SCHEMA[section], section)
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
        base = array("geometry", "base_joints", geo["base_joints"], "six [x, y, z] rows")
        top = array("geometry", "platform_joints", geo["platform_joints"], "six [x, y, z] rows")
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
        radius_p = number("geometry", "platform_radius", geo["platform_radius"])
        radius_b = number("geometry", "base_radius", geo["base_radius"])
        height = number("geometry", "height", geo["height"])
        for key, value in (("platform_radius", radius_p), ("base_radius", radius_b), ("height", height)):
            if value <= 0:
                raise ModelError(f"geometry.{key}", f"must be positive, got {value!r}")
        angles = {}
        for key in ("platform_angle", "base_angle"):
            angles[key] = number("geometry", key, geo[key])
            if not 0.0 <= angles[key] < 120.0:
                raise ModelError(f"geometry.{key}", f"must lie in [0, 120) degrees, got {angles[key]!r}")
        top = hexapod_joints(radius_p, np.deg2rad(angles["platform_angle"]))
        base = hexapod_joints(radius_b, np.deg2rad(angles["base_angle"]))
        origin = np.array([0.0, 0.0, height])

    plat, legs = values["platform"], values["legs"]
    com = array("platform", "com", plat["com"], "[x, y, z]")
    if com.shape != (3,):
        raise ModelError("platform.com", f"must be [x, y, z], got {plat['com']!r}")
    inertia = array("platform", "inertia", plat["inertia"], "three principal values or a 3x3 matrix")
    if inertia.shape == (3,):
        inertia = np.diag(inertia)
    elif inertia.shape != (3, 3):
        raise ModelError("platform.inertia",
                         f"must be three principal values or a 3x3 matrix, got shape {inertia.shape}")
    opt = {k: number("legs", k, legs[k]) for k in ("max_force", "max_stroke", "max_rms_force") if k in legs}
    if "actuators" in values:
        opt["actuators"] = actuators_from_dict(values["actuators"])
    if "force_gain" in values.get("drive", {}):
        opt["force_gain"] = per_channel("drive", "force_gain", values["drive"]["force_gain"], 6)
    try:
        return Simulator(
            base_joints=base,
            platform_joints=top,
            platform_origin=origin,
            platform_mass=number("platform", "mass", plat["mass"]),
            platform_com=com,
            platform_inertia=inertia,
            upper_mass=number("legs", "upper_mass", legs["upper_mass"]),
            upper_com=number("legs", "upper_com", legs["upper_com"]),
            upper_inertia=number("legs", "upper_inertia", legs["upper_inertia"]),
            lower_mass=number("legs", "lower_mass", legs["lower_mass"]),
            lower_com=number("legs", "lower_com", legs["lower_com"]),
            lower_inertia=number("legs", "lower_inertia", legs["lower_inertia"]),
            stiffness=number("legs", "stiffness", legs["stiffness"]),
            damping=number("legs", "damping", legs.get("damping", 0.0)),
            mount_offset=number("geometry", "mount_offset", geo.get("mount_offset", 0.0)),
            **opt,
        )
    except ModelError as exc:           # the model names its attribute; a file's user knows the key
        raise ModelError(MODEL_FILE_KEYS.get(exc.field, exc.field), exc.message) from None


def drive_path_from_table(table: dict):
    """The :class:`~microvib.machine.drive_path.DrivePath` a ``[drive]`` table declares (``hold``, ``delay``); the
    default (a zero-order hold, no delay) for what it leaves out."""
    from ..machine.drive_path import DEFAULT_PATH, DrivePath

    if "hold" not in table and "delay" not in table:
        return DEFAULT_PATH
    hold = table.get("hold", DEFAULT_PATH.hold)
    if not isinstance(hold, str):
        raise ModelError("drive.hold", f"must be a string, 'zoh' or 'none', got {hold!r}")
    return DrivePath(hold, number("drive", "delay", table.get("delay", 0.0)))


def declared_path(loaded: "LoadedModel"):
    """The drive path ``loaded``'s ``[drive]`` table declares, or None where it declares none."""
    table = loaded.values.get("drive", {})
    return drive_path_from_table(table) if ("hold" in table or "delay" in table) else None


def actuators_from_dict(table: dict):
    """:class:`~microvib.mechanics.actuators.Actuators` from an ``[actuators]`` table (each per-leg key one value or six)."""
    from ..mechanics.actuators import Actuators

    for key in ("force_constant", "resistance", "inductance", "amplifier"):
        if key not in table:
            raise ModelError(f"actuators.{key}", "missing required key")
    amplifier = table["amplifier"]
    if not isinstance(amplifier, str):
        raise ModelError("actuators.amplifier", f"must be 'current' or 'voltage', got {amplifier!r}")
    options = {key: per_channel("actuators", key, table[key], 6)
               for key in ("force_constant", "resistance", "inductance", "amplifier_gain") if key in table}
    options.update({key: number("actuators", key, table[key])
                    for key in ("current_bandwidth", "max_current", "max_voltage", "max_rms_current") if key in table})
    return Actuators(amplifier=amplifier, **options)


def describe(loaded: LoadedModel) -> str:
    """The effective model as text, with units (``microvib config show``): a model file that loads back as the
    same model, each key's unit in a comment, the derived quantities in comments after it."""
    sim = loaded.simulator
    fmt = toml_value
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


def model_file_text(sim: Simulator, comment: str, measurement: dict | None = None, path=None) -> str:
    """A model file (TOML text) for ``sim``: joints explicit in ``{B}``, every value at full precision.

    ``measurement`` (a ``[measurement]`` table, with an optional ``plate``
    sub-table) makes it a rig file as well; ``path`` (a
    :class:`~microvib.machine.drive_path.DrivePath`) is written as ``[drive] hold`` and ``delay``.
    ``load_model`` of the text gives ``sim`` (and the path) back.
    """
    fmt = toml_value
    lines = [f"# {line}" for line in comment.splitlines()]
    lines += ["[geometry]", f"base_joints = {fmt(sim.base_joints.tolist())}",
              f"platform_joints = {fmt((sim.platform_joints + sim.platform_origin).tolist())}",
              f"mount_offset = {fmt(sim.mount_offset)}", "", "[platform]", f"mass = {fmt(sim.platform_mass)}",
              f"com = {fmt(sim.platform_com.tolist())}", f"inertia = {fmt(sim.platform_inertia.tolist())}", "",
              "[legs]"]
    lines += [f"{key} = {fmt(getattr(sim, key))}" for key in ("upper_mass", "upper_com", "upper_inertia", "lower_mass",
                                                              "lower_com", "lower_inertia", "stiffness", "damping")]
    lines += [f"{key} = {fmt(getattr(sim, key))}" for key in ("max_force", "max_stroke", "max_rms_force")
              if getattr(sim, key) is not None]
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
        lines += [f"{key} = {fmt(getattr(coils, key))}" for key in ("current_bandwidth", "max_current", "max_voltage",
                                                                    "max_rms_current")
                  if getattr(coils, key) is not None]
    if measurement is not None:
        measurement = dict(measurement)
        plate = measurement.pop("plate", None)
        lines += ["", "[measurement]"] + [f"{k} = {fmt(v)}" for k, v in measurement.items()]
        if plate is not None:
            lines += ["", "[measurement.plate]"] + [f"{k} = {fmt(v)}" for k, v in plate.items()]
    return "\n".join(lines) + "\n"
