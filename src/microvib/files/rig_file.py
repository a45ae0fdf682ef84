"""Rig files and tolerance files: a machine as built (a model file with ``[measurement]``), and machines drawn
at random from a design and its tolerances (``rig draw``)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..errors import ModelError
from .measurement_table import rig_from_table
from .model_file import LoadedModel, _load_model_and_rig, drive_path_from_table, model_file_text
from .toml_values import number, read_toml, refuse_unknown


@dataclass(frozen=True)
class LoadedRig:
    """A rig file: the machine as built (a model), its transducer and measuring chain, and where it came from."""

    model: LoadedModel
    rig: object          #: :class:`microvib.machine.rig.VirtualRig`

    def design(self, config=None):
        """The design that belongs to this rig, as the loop models it: the model file ``config`` (the built-in
        model when None) with the chain this rig file declares, less its sensitivities and cross talk (a
        calibration's to find), or ``config``'s own declared chain where it has one."""
        from .model_file import load_model
        loaded = load_model(config)
        if loaded.values.get("measurement"):
            return model_rig(loaded)
        return model_rig(loaded, declared_chain(self.model.values.get("measurement", {})))


def load_rig(path) -> LoadedRig:
    """Read a rig file: a model file (the machine as built, ``[drive] force_gain`` its legs' actual over
    commanded forces, ``[drive] hold`` and ``delay`` its DAC's) with an optional ``[measurement]`` table.

    Without ``[measurement]`` the rig measures ideally (the wrench itself, no
    noise, no delay). Errors name the file and the key.
    """
    return _rig_of(*_load_model_and_rig(path))


def load_rig_text(text: str, source: str) -> LoadedRig:
    """:func:`load_rig` of a rig file's ``text`` (what ``rig draw`` would write), told as ``source``."""
    return _rig_of(*_load_model_and_rig(None, text, source))


def _rig_of(loaded, rig) -> LoadedRig:
    if rig is None:                      # no [measurement]: the ideal transducer
        rig = rig_from_table(loaded.simulator, {}, drive_path_from_table(loaded.values.get("drive", {})))
    return LoadedRig(loaded, rig)


def model_rig(loaded: LoadedModel, table: dict | None = None):
    """The :class:`~microvib.machine.rig.VirtualRig` of a model file as the loop models it: its machine, its
    ``[drive]`` path and the ``[measurement]`` chain it declares (or ``table``)."""
    chain = loaded.values.get("measurement", {}) if table is None else table
    return rig_from_table(loaded.simulator, chain, drive_path_from_table(loaded.values.get("drive", {})))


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
    _, values = read_toml(path, "tolerance")
    try:
        for section in values:
            if section not in ("tolerances", "measurement"):
                raise ModelError(section, "unknown section; a tolerance file has [tolerances] and [measurement]")
        tol = values.get("tolerances", {})
        refuse_unknown(tol, TOLERANCE_KEYS, "tolerances")
        t = {k: number("tolerances", k, v) for k, v in tol.items()}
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


@dataclass(frozen=True)
class DrawnRig:
    """A machine drawn from a design and tolerances: its rig file's text and what was drawn.

    ``drawn`` holds one number per tolerance the file sets (:data:`DRAWN`), how far this machine is off in
    it, for a study to rank the tolerances by."""

    text: str
    drawn: dict


#: tolerance key -> (the drawn figure's name, what it is): one number per machine for each tolerance.
DRAWN = {
    "joint_position": ("leg_length_error_rms_m", "RMS over the legs of the nominal leg length's change [m]"),
    "platform_mass": ("platform_mass_rel", "relative change of the platform's mass"),
    "platform_inertia": ("platform_inertia_rel_rms", "RMS relative change of the principal inertias"),
    "leg_mass": ("leg_mass_rel", "relative change of the legs' masses"),
    "stiffness": ("stiffness_rel", "relative change of the membranes' stiffness"),
    "damping": ("damping_added_n_s_per_m", "damping added [N s/m]"),
    "force_gain": ("force_gain_rel_rms", "RMS over the legs of the force gain's (force constant's) error"),
    "sensitivity": ("sensitivity_rel_rms", "RMS over the channels of the sensitivity error"),
    "cross_talk": ("cross_talk_rms", "RMS of the drawn cross talk"),
    "platform_com": ("platform_com_shift_z_m", "the centroid's shift along z [m]"),
    "natural_frequency": ("natural_frequency_rel", "relative change of the sensor resonance"),
    "damping_ratio": ("damping_ratio_rel", "relative change of the sensor resonance's damping"),
}


def draw_rig_text(design: LoadedModel, tolerances_path, seed: int) -> str:
    """A rig file (TOML text) for a machine drawn at random from ``design`` and a tolerance file
    (:func:`draw_rig`'s text)."""
    return draw_rig(design, tolerances_path, seed).text


def draw_rig(design: LoadedModel, tolerances_path, seed: int) -> DrawnRig:
    """A machine drawn at random from ``design`` and a tolerance file: its rig file and what was drawn.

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
    inertia_rel = drawn / principal - 1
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
        talk = rng.uniform(-1, 1, (channels, channels)) * t["cross_talk"]
        np.fill_diagonal(talk, 0.0)
        measurement["cross_talk"] = (given + talk).tolist()
    for key in ("natural_frequency", "damping_ratio"):
        if key in t:
            if key not in measurement:
                raise ModelError(f"tolerances.{key}", f"the [measurement] table declares no {key} to vary",
                                 source)
            measurement[key] = float(measurement[key]) * (1 + spread(key))
    if measurement:     # each machine its own noise (drawn last: the other draws stay those of earlier files)
        measurement["seed"] = int(rng.integers(2**31 - 1))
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
    text = model_file_text(drawn_machine, f"A machine as built, drawn from {design.source} and {source} with seed "
                                          f"{seed}.", measurement)
    rms = lambda a: float(np.sqrt(np.mean(np.square(a))))  # noqa: E731
    figures = {"joint_position": rms(drawn_machine.nominal_leg_lengths - sim.nominal_leg_lengths),
               "platform_mass": platform_mass / sim.platform_mass - 1, "platform_inertia": rms(inertia_rel),
               "leg_mass": leg - 1, "stiffness": stiffness / sim.stiffness - 1, "damping": damping - sim.damping,
               "force_gain": rms(gains - 1), "sensitivity": rms(sensitivity),
               "cross_talk": rms(talk) if "cross_talk" in t else 0.0,
               "platform_com": float(com[2] - sim.platform_com[2])}
    for key in ("natural_frequency", "damping_ratio"):
        if key in t:
            figures[key] = measurement[key] / float(values["measurement"][key]) - 1
    return DrawnRig(text, {DRAWN[k][0]: float(figures[k]) for k in DRAWN if k in t})
