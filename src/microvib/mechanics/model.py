"""The simulator model: geometry and mass properties, in SI units.

Frames (paper §3.1; docs/paper.md gives the convention that reproduces Table 3):

* ``{B}``, the base frame, origin at the centre of the base joint circle, z up.
* ``{P}``, the platform frame, fixed to the platform, origin at the centre of
  the platform joint circle; at the nominal pose it is parallel to ``{B}`` and
  ``height`` above it.
* The mount point ``O`` (the paper's ``O_g``) lies ``mount_offset`` below the
  origin of ``{B}``; base-wrench moments are taken about it.

Leg ``i`` (``i = 0..5`` in code, 1..6 in text) joins base joint ``B_i`` to
platform joint ``P_i``. Each leg is two rigid parts: the *lower* part
(envelope and magnet) swings about the universal joint at ``B_i``; the *upper*
part (rod and coil) slides along the leg axis and rotates with it. Both are
axisymmetric about the leg axis with zero axial inertia, as the paper assumes.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from ..errors import ModelError
from .kinematics import leg_jacobian

N_LEGS = 6

#: Largest condition number of the nominal leg Jacobian accepted as a model.
MAX_JACOBIAN_CONDITION = 1.0e4

#: The largest motion the model is used for: translations up to this fraction of the shortest nominal leg,
#: rotations up to :data:`MAX_ROTATION` rad. Micro-vibration is micrometres and microradians; a plan or a
#: simulation that goes beyond this has been given a target or drive far too large, and stops with an error.
MAX_TRANSLATION_FRACTION = 0.25
MAX_ROTATION = 0.5


def hexapod_joints(radius: float, pair_angle: float) -> np.ndarray:
    """Joint positions on a circle, three pairs centred on 0°, 120° and 240°.

    Numbering of docs/paper.md: leg 1 at ``+pair_angle/2``, leg 2 at
    ``120° - pair_angle/2``, leg 3 at ``120° + pair_angle/2``, ..., leg 6 at
    ``360° - pair_angle/2``; the pair (6, 1) straddles the +x axis.

    Parameters
    ----------
    radius : float
        Circle radius. [m]
    pair_angle : float
        Angle between the two joints of a pair. [rad]

    Returns
    -------
    ndarray, shape (6, 3)
        Joint positions in the circle's plane (z = 0). [m]
    """
    half = 0.5 * pair_angle
    centres = np.deg2rad([0.0, 120.0, 120.0, 240.0, 240.0, 360.0])
    signs = np.array([1.0, -1.0, 1.0, -1.0, 1.0, -1.0])
    azimuth = centres + signs * half
    return np.column_stack([radius * np.cos(azimuth), radius * np.sin(azimuth),
                            np.zeros(N_LEGS)])


#: Values :meth:`KeepsDerived.derived` keeps per value, the oldest dropped first.
DERIVED_KEPT = 32


class KeepsDerived:
    """What a frozen value computes of itself, kept with it: :meth:`derived`. Safe because the value never
    changes (frozen fields, read-only arrays) and a changed copy (``dataclasses.replace``) keeps nothing."""

    def derived(self, key, compute):
        """``compute()``, once per value (kept under ``key``, the oldest of :data:`DERIVED_KEPT` dropped first).
        A fit that evaluates the same machine under many chains (a Jacobian's chain columns) pays for it once."""
        memo = self.__dict__.get("_derived")
        if memo is None:
            memo = {}
            object.__setattr__(self, "_derived", memo)
        if key not in memo:
            if len(memo) >= DERIVED_KEPT:
                memo.pop(next(iter(memo)))
            memo[key] = compute()
        return memo[key]

    def __getstate__(self):
        """Pickled without what :meth:`derived` kept (a worker computes it again where it needs it)."""
        return {k: v for k, v in self.__dict__.items() if k != "_derived"}


@dataclass(frozen=True)
class Simulator(KeepsDerived):
    """A micro-vibration simulator (Gough-Stewart platform), SI units.

    Attributes
    ----------
    base_joints : ndarray, shape (6, 3)
        Base (universal) joint positions ``B_i`` in ``{B}``. [m]
    platform_joints : ndarray, shape (6, 3)
        Platform (spherical) joint positions ``P_i`` in ``{P}``. [m]
    platform_origin : ndarray, shape (3,)
        Origin of ``{P}`` in ``{B}`` at the nominal pose. [m]
    mount_offset : float
        Mount point below the origin of ``{B}``. [m]
    platform_mass : float
        [kg]
    platform_com : ndarray, shape (3,)
        Platform centroid in ``{P}``. [m]
    platform_inertia : ndarray, shape (3, 3)
        Platform inertia about its centroid, axes of ``{P}``. [kg m^2]
    upper_mass, lower_mass : float
        Masses of the upper (rod, coil) and lower (envelope, magnet) leg
        parts. [kg]
    upper_com : float
        Distance of the upper part's centroid from the platform joint. [m]
    lower_com : float
        Distance of the lower part's centroid from the base joint. [m]
    upper_inertia, lower_inertia : float
        Transverse inertias of the parts about their own centroids (the
        paper's ``I_r`` and ``I_t``). [kg m^2]
    stiffness : float
        Axial membrane stiffness ``k`` of each leg. [N/m]
    damping : float
        Axial damping ``c`` of each leg. [N s/m]
    max_force, max_stroke : float or None
        Optional actuator limits: peak leg force [N] and peak change of leg
        length from nominal [m].
    ujoint_axes : ndarray, shape (6, 3)
        First (base-fixed) axis of each universal joint, unit vectors in
        ``{B}``. Default: horizontal and perpendicular to the nominal leg.
    actuators : Actuators or None
        Voice coils and amplifiers: with them a drive is six amplifier
        commands [V]; without, six leg forces [N].
    force_gain : ndarray, shape (6,)
        For a drive of leg forces: each leg's actual over commanded force
        (a calibration's result; ones by default). A planned drive is the
        planned force over it, a simulation applies it to the drive. With
        ``actuators`` it must be ones: the coils' force constants carry it.
    """

    base_joints: np.ndarray
    platform_joints: np.ndarray
    platform_origin: np.ndarray
    platform_mass: float
    platform_com: np.ndarray
    platform_inertia: np.ndarray
    upper_mass: float
    upper_com: float
    upper_inertia: float
    lower_mass: float
    lower_com: float
    lower_inertia: float
    stiffness: float
    damping: float = 0.0
    mount_offset: float = 0.0
    max_force: float | None = None
    max_stroke: float | None = None
    #: A coil's largest RMS force over a play (its heating) [N], or None.
    max_rms_force: float | None = None
    ujoint_axes: np.ndarray = field(default=None)  # type: ignore[assignment]
    #: The voice coils and amplifiers (:class:`microvib.mechanics.actuators.Actuators`), or None: drives are leg forces.
    actuators: object = None
    force_gain: np.ndarray = field(default=None)  # type: ignore[assignment]

    def __post_init__(self):
        gain = np.ones(N_LEGS) if self.force_gain is None else np.array(
            np.broadcast_to(np.asarray(self.force_gain, dtype=float), (N_LEGS,)))
        gain.setflags(write=False)
        object.__setattr__(self, "force_gain", gain)
        for name in ("base_joints", "platform_joints", "platform_origin",
                     "platform_com", "platform_inertia"):
            arr = np.array(getattr(self, name), dtype=float)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        if self.ujoint_axes is None:
            legs = self.nominal_leg_vectors
            axes = np.cross(np.array([0.0, 0.0, 1.0]), legs)
            norms = np.linalg.norm(axes, axis=1)
            # A vertical leg has no horizontal normal: fall back to x.
            axes[norms < 1e-12] = [1.0, 0.0, 0.0]
            axes /= np.linalg.norm(axes, axis=1, keepdims=True)
            axes.setflags(write=False)
            object.__setattr__(self, "ujoint_axes", axes)
        validate(self)

    # --- derived geometry -------------------------------------------------
    @property
    def mount_point(self) -> np.ndarray:
        """Mount point ``O`` in ``{B}``, shape (3,). [m]"""
        return np.array([0.0, 0.0, -self.mount_offset])

    @property
    def nominal_leg_vectors(self) -> np.ndarray:
        """``P_i - B_i`` at the nominal pose, shape (6, 3). [m]"""
        return self.platform_origin + self.platform_joints - self.base_joints

    @property
    def nominal_leg_lengths(self) -> np.ndarray:
        """Leg lengths at the nominal pose, shape (6,). [m]"""
        return np.linalg.norm(self.nominal_leg_vectors, axis=1)

    @property
    def nominal_leg_jacobian(self) -> np.ndarray:
        """The leg Jacobian at the nominal pose (eq. 7), shape (6, 6), read-only: computed once per machine
        (:meth:`~KeepsDerived.derived`), for the validation, the stiffness and damping matrices and the
        small-motion model alike."""
        def compute():
            J = leg_jacobian(self, np.zeros(6))[0]
            J.setflags(write=False)
            return J
        return self.derived("nominal_leg_jacobian", compute)

    @property
    def max_translation(self) -> float:
        """Largest platform translation the model is used for (:data:`MAX_TRANSLATION_FRACTION`). [m]"""
        return MAX_TRANSLATION_FRACTION * float(np.min(self.nominal_leg_lengths))

    @property
    def leg_inertia_sum(self) -> float:
        """``I_r + I_t``, the leg's transverse inertia about the parts' centroids. [kg m^2]"""
        return self.upper_inertia + self.lower_inertia

    @property
    def moving_mass(self) -> float:
        """Mass of all 13 moving bodies. [kg]"""
        return self.platform_mass + N_LEGS * (self.upper_mass + self.lower_mass)

    def replace(self, **changes) -> "Simulator":
        """A copy with some fields changed (validated again)."""
        if "base_joints" in changes or "platform_joints" in changes or "platform_origin" in changes:
            changes.setdefault("ujoint_axes", None)
        return dataclasses.replace(self, **changes)


def principal_inertia_check(inertia: np.ndarray, field_name: str) -> None:
    """Raise :class:`ModelError` unless ``inertia`` is a physical inertia tensor."""
    if inertia.shape != (3, 3):
        raise ModelError(field_name, f"must be 3 principal values or a 3x3 matrix, got shape {inertia.shape}")
    if not np.allclose(inertia, inertia.T, rtol=1e-9, atol=1e-15):
        raise ModelError(field_name, "inertia matrix must be symmetric")
    principal = np.linalg.eigvalsh(inertia)
    if principal[0] <= 0.0:
        raise ModelError(field_name, f"inertia must be positive definite; principal values {principal.tolist()} kg m^2")
    a, b, c = principal
    if a + b < c * (1.0 - 1e-9):
        raise ModelError(field_name, f"principal inertias {principal.tolist()} kg m^2 violate the triangle "
                                     f"inequality ({a:.4g} + {b:.4g} < {c:.4g}): no rigid body has them")


#: field -> (smallest, largest, unit) a micro-vibration simulator can have. Values outside are refused as
#: typing errors (1e300 for 1e3): they would give a model whose numbers overflow, not a machine. The
#: ranges are wide, about three decades beyond any simulator or wheel test stand on either side.
PLAUSIBLE = {
    "platform_mass": (1e-3, 1e4, "kg"),
    "upper_mass": (1e-5, 1e3, "kg"),
    "lower_mass": (1e-5, 1e3, "kg"),
    "upper_inertia": (0.0, 1e3, "kg m^2"),
    "lower_inertia": (0.0, 1e3, "kg m^2"),
    "upper_com": (0.0, 100.0, "m"),
    "lower_com": (0.0, 100.0, "m"),
    "stiffness": (1e-3, 1e10, "N/m"),
    "damping": (0.0, 1e8, "N s/m"),
    "mount_offset": (0.0, 100.0, "m"),
    "max_force": (1e-9, 1e8, "N"),
    "max_stroke": (1e-12, 10.0, "m"),
    "max_rms_force": (1e-9, 1e8, "N"),
}
#: Largest joint coordinate [m] and largest principal inertia of the platform [kg m^2].
PLAUSIBLE_COORDINATE = 100.0
PLAUSIBLE_PLATFORM_INERTIA = 1e5


def _check_plausible(model: Simulator) -> None:
    for name, (low, high, unit) in PLAUSIBLE.items():
        value = getattr(model, name)
        if value is not None and not low <= value <= high:
            raise ModelError(name, f"{value!r} {unit} is outside the range [{low:g}, {high:g}] {unit} "
                                              "of any micro-vibration simulator")
    for name in ("base_joints", "platform_joints", "platform_origin", "platform_com"):
        largest = float(np.max(np.abs(getattr(model, name))))
        if largest > PLAUSIBLE_COORDINATE:
            raise ModelError(name, f"a coordinate of {largest:g} m is beyond {PLAUSIBLE_COORDINATE:g} m")
    largest = float(np.max(np.abs(model.platform_inertia)))
    if largest > PLAUSIBLE_PLATFORM_INERTIA:
        raise ModelError("platform_inertia", f"{largest:g} kg m^2 is beyond {PLAUSIBLE_PLATFORM_INERTIA:g} kg m^2")


def validate(model: Simulator) -> None:
    """Check a model for physical consistency; raise :class:`ModelError` naming the field.

    The field is the :class:`Simulator` attribute (``stiffness``), or
    ``geometry`` for the joint layout as a whole; :mod:`microvib.files.model_file`
    names the model file's key instead (``legs.stiffness``).
    """
    for name in ("base_joints", "platform_joints"):
        arr = getattr(model, name)
        if arr.shape != (N_LEGS, 3):
            raise ModelError(name, f"must be six [x, y, z] rows, got shape {arr.shape}")
    for name in ("base_joints", "platform_joints", "platform_origin", "platform_com", "platform_inertia"):
        if not np.all(np.isfinite(getattr(model, name))):
            raise ModelError(name, "must be finite numbers")
    for name in ("platform_mass", "upper_mass", "lower_mass", "stiffness"):
        value = getattr(model, name)
        if not np.isfinite(value) or value <= 0.0:
            raise ModelError(name, f"must be positive, got {value!r}")
    for name in ("upper_com", "lower_com", "upper_inertia", "lower_inertia", "damping", "mount_offset"):
        value = getattr(model, name)
        if not np.isfinite(value) or value < 0.0:
            raise ModelError(name, f"must be zero or positive, got {value!r}")
    for name in ("max_force", "max_stroke", "max_rms_force"):
        value = getattr(model, name)
        if value is not None and (not np.isfinite(value) or value <= 0.0):
            raise ModelError(name, f"must be positive, got {value!r}")
    gain = model.force_gain
    if not np.all(np.isfinite(gain)) or np.any(np.abs(gain - 1.0) > 0.5):
        raise ModelError("force_gain", f"each leg's actual over commanded force must lie within 50 % of 1, got "
                                       f"{gain.tolist()}")
    if model.actuators is not None and np.any(gain != 1.0):
        raise ModelError("force_gain", "applies to drives of leg forces; with [actuators] the coils' force "
                                       "constants carry each leg's gain")
    _check_plausible(model)
    principal_inertia_check(model.platform_inertia, "platform_inertia")

    for name, joints in (("base_joints", model.base_joints), ("platform_joints", model.platform_joints)):
        gaps = np.linalg.norm(joints[:, None, :] - joints[None, :, :], axis=-1)
        gaps[np.diag_indices(N_LEGS)] = np.inf
        i, j = np.unravel_index(np.argmin(gaps), gaps.shape)
        if gaps[i, j] < 1e-6:
            raise ModelError(name, f"joints of legs {i + 1} and {j + 1} coincide "
                                                 f"(distance {gaps[i, j]:.3g} m)")
    lengths = model.nominal_leg_lengths
    shortest = int(np.argmin(lengths))
    if lengths[shortest] < 1e-6:
        raise ModelError("geometry", f"leg {shortest + 1} has zero length at the nominal pose")
    for name, value in (("upper_com", model.upper_com), ("lower_com", model.lower_com)):
        if value > lengths[shortest]:
            raise ModelError(name, f"centroid distance {value:.6g} m lies beyond the length of leg "
                                              f"{shortest + 1} ({lengths[shortest]:.6g} m)")
    cond = np.linalg.cond(model.nominal_leg_jacobian)
    if not np.isfinite(cond) or cond > MAX_JACOBIAN_CONDITION:
        raise ModelError("geometry", f"the nominal geometry is singular or badly conditioned: the leg "
                                     f"Jacobian's condition number is {cond:.3g} (limit "
                                     f"{MAX_JACOBIAN_CONDITION:.0e})")
    axes = np.asarray(model.ujoint_axes, dtype=float)
    along = np.abs(np.einsum("ij,ij->i", axes, model.nominal_leg_vectors / lengths[:, None]))
    worst = int(np.argmax(along))
    if along[worst] > 0.5:
        raise ModelError("geometry", f"the universal joint axis of leg {worst + 1} is nearly along the leg")
