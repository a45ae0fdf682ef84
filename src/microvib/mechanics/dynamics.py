"""Rigid-body dynamics of the simulator (paper §3.2-3.3, eqs. 24-60).

Thirteen moving bodies: the platform and, per leg, a lower part (swinging
about the base joint) and an upper part (sliding along the leg axis). No
gravity (the membranes carry the static load, §3.2). All quantities are in
{B}; the generalized velocity is the twist ``nu = [v; omega]`` of
:mod:`microvib.mechanics.kinematics` and every function carries a leading sample axis.

Equation of motion (eq. 48, in twist coordinates)::

    M(q) dnu/dt + b(q, nu) = J(q)^T F

with ``b`` holding the Coriolis/centrifugal, spring and damping terms and
``F`` the six actuator forces (positive when they extend the leg).

Sign of the base wrench: :func:`base_wrench` returns the wrench that the
simulator exerts ON its mounting surface, ``[Fx, Fy, Fz, Mx, My, Mz]``,
moments about the mount point ``O``. It is minus the rate of change of the
total momentum of the moving bodies (no external load but the mount), so
accelerating the platform upward pushes the mount down (``Fz < 0``). The
paper's ``F_m, M_m`` (eqs. 59-60) are the forces of the base on the legs,
the opposite sign.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import compiled
from .kinematics import (PlatformKinematics, as_samples, cross, joint_jacobians,
                         leg_jacobian, leg_kinematics, platform_kinematics, skew)
from .model import Simulator


def _dot(a, b):
    return np.einsum("...i,...i->...", a, b)


def _platform_inertia_in_base(model: Simulator, kin: PlatformKinematics) -> np.ndarray:
    """Platform inertia about its centroid in {B} axes, ``R I R^T``, shape (n, 3, 3)."""
    return kin.rotation @ model.platform_inertia @ np.swapaxes(kin.rotation, 1, 2)


def _leg_centroid_jacobians(model: Simulator, kin: PlatformKinematics):
    """``E3 - n n^T`` and the maps from joint velocity to upper and lower centroid velocity.

    Returns three arrays of shape (n, 6, 3, 3): the transverse projector,
    ``^{rci}J_pi`` (eq. 17) and ``^{tci}J_pi`` (eq. 20).
    """
    u, length = kin.leg_axes, kin.leg_lengths[..., None, None]
    transverse = np.eye(3) - u[..., :, None] * u[..., None, :]               # E3 - n n^T
    j_upper = np.eye(3) - model.upper_com / length * transverse              # eq. (17)
    j_lower = model.lower_com / length * transverse                          # eq. (20)
    return transverse, j_upper, j_lower


def _platform_terms(model: Simulator, kin: PlatformKinematics, twist, twist_rate):
    """Centroid offset ``R c``, centroid acceleration (eq. 23, corrected), inertia in {B} and ``dH_c/dt``."""
    w, dw = twist[:, 3:], twist_rate[:, 3:]
    rc = kin.rotation @ model.platform_com                                   # R c
    a_c = twist_rate[:, :3] + cross(dw, rc) + cross(w, cross(w, rc))  # eq. (23) as docs/paper.md corrects it
    inertia = _platform_inertia_in_base(model, kin)
    iw = np.einsum("nij,nj->ni", inertia, w)
    dH = np.einsum("nij,nj->ni", inertia, dw) + cross(w, iw)              # Euler, eq. (44)
    return rc, a_c, inertia, dH


def ujoint_moment_axes(model: Simulator, leg_axes: np.ndarray) -> np.ndarray:
    """Axis ``h_i`` about which each universal joint transmits moment, shape (n, 6, 3).

    The joint has a base-fixed first axis ``a1`` and a leg-fixed second axis
    ``a2``, perpendicular to ``a1`` and to the leg; it cannot turn about
    ``h = a1 x a2``. The paper takes ``h`` along the leg, which it is at the
    nominal pose when ``a1`` is perpendicular to the leg.
    """
    a1 = np.broadcast_to(model.ujoint_axes, leg_axes.shape)
    a2 = cross(leg_axes, a1)
    a2 /= np.linalg.norm(a2, axis=-1, keepdims=True)
    return cross(a1, a2)


@dataclass(frozen=True)
class JointLoads:
    """Result of the Newton-Euler inverse dynamics, leading sample axis ``n``.

    Attributes
    ----------
    leg_forces : (n, 6)
        Actuator forces ``f_i``, positive extending the leg. [N]
    spherical_forces : (n, 6, 3)
        Force of the platform on each leg at ``P_i`` (the paper's ``f_pi``, eq. 55). [N]
    ujoint_forces : (n, 6, 3)
        Force of the base on each leg at ``B_i`` (the paper's ``f_ui``, eq. 58). [N]
    ujoint_moments : (n, 6)
        Constraint moment of the base on each leg about ``ujoint_axes`` (``M_ui``, eq. 52). [N m]
    ujoint_axes : (n, 6, 3)
        The axes ``h_i``.
    """

    leg_forces: np.ndarray
    spherical_forces: np.ndarray
    ujoint_forces: np.ndarray
    ujoint_moments: np.ndarray
    ujoint_axes: np.ndarray


def newton_euler(model: Simulator, pose, twist, twist_rate) -> JointLoads:
    """Actuator forces and joint loads for a given platform motion (eqs. 50-58).

    Per leg, Euler's equation about the base joint (eq. 51) gives the
    universal-joint moment ``M_ui`` (eq. 52) and the transverse part of the
    spherical-joint force (eq. 56); Newton's equation of the upper part along
    the leg (eq. 54) gives its axial part in terms of ``f_i``; the
    platform's Newton-Euler equations (eq. 44) then fix the six ``f_i``
    (the ``J^-T`` of eq. 50). Every velocity-product term is kept: this is
    the full nonlinear inverse dynamics, not the small-motion limit.
    """
    pose = as_samples(pose, 6, "pose")
    n = pose.shape[0]
    twist = as_samples(twist, 6, "twist")
    twist_rate = as_samples(twist_rate, 6, "twist_rate")
    if twist.shape[0] != n or twist_rate.shape[0] != n:
        raise ValueError(f"pose, twist and twist_rate must have the same number of samples, got "
                         f"{n}, {twist.shape[0]}, {twist_rate.shape[0]}")
    lk = leg_kinematics(model, pose, twist, twist_rate)
    kin = lk.platform
    u, length = kin.leg_axes, kin.leg_lengths
    mu, ml, ru, rl = model.upper_mass, model.lower_mass, model.upper_com, model.lower_com

    # Euler's equation of the whole leg about B_i (eq. 51): rate of angular momentum about B_i.
    dH_leg = (mu * (length - ru)[..., None] * cross(u, lk.upper_com_acceleration)
              + ml * rl * cross(u, lk.lower_com_acceleration)
              + model.leg_inertia_sum * lk.angular_acceleration)
    h = ujoint_moment_axes(model, u)
    moment_u = _dot(u, dH_leg) / _dot(u, h)                                  # eq. (52)
    transverse = cross(dH_leg - moment_u[..., None] * h, u) / length[..., None]   # D_i, eq. (56)
    # Upper part along the leg (eq. 54): f_i + u.f_p - k dl - c dl/dt = m_u u.a_rc, f_p = -g here.
    stretch = length - model.nominal_leg_lengths
    axial_known = (mu * _dot(u, lk.upper_com_acceleration) + model.stiffness * stretch
                   + model.damping * lk.length_rate)
    # Platform (eq. 44), the legs push on it with -g_i, g_i = transverse + (axial_known - f_i) u.
    rc, a_c, _, dH_p = _platform_terms(model, kin, twist, twist_rate)
    m = model.platform_mass
    known = transverse + axial_known[..., None] * u
    rhs = np.concatenate([m * a_c + known.sum(axis=1),
                          dH_p + cross(rc, m * a_c) + cross(kin.joint_offsets, known).sum(axis=1)],
                         axis=1)
    jac = np.concatenate([u, cross(kin.joint_offsets, u)], axis=-1)
    forces = np.linalg.solve(np.swapaxes(jac, 1, 2), rhs[..., None])[..., 0]   # eq. (50): J^T F = rhs
    on_leg_at_p = known - forces[..., None] * u
    on_leg_at_b = mu * lk.upper_com_acceleration + ml * lk.lower_com_acceleration - on_leg_at_p  # eq. (57)
    # Report f_pi as the paper does: force of the platform on the leg (eq. 55).
    return JointLoads(forces, on_leg_at_p, on_leg_at_b, moment_u, h)


def inverse_dynamics(model: Simulator, pose, twist, twist_rate) -> np.ndarray:
    """Actuator forces ``F(q, nu, dnu/dt)`` (eq. 50, full nonlinear form), shape (n, 6). [N]"""
    return newton_euler(model, pose, twist, twist_rate).leg_forces


def mount_wrench(model: Simulator, loads: JointLoads) -> np.ndarray:
    """Wrench on the mount about the mount point from the joint loads (eqs. 59-60), shape (n, 6).

    The sum over legs of minus the universal-joint force and moment.
    """
    arm = model.base_joints - model.mount_point
    force = -loads.ujoint_forces.sum(axis=1)                                          # eq. (59)
    moment = -(cross(arm, loads.ujoint_forces)
               + loads.ujoint_moments[..., None] * loads.ujoint_axes).sum(axis=1)      # eq. (60)
    return np.concatenate([force, moment], axis=1)


def base_wrench(model: Simulator, pose, twist, twist_rate) -> np.ndarray:
    """Wrench of the simulator on its mount, about the mount point (eqs. 59-60), shape (n, 6).

    ``[Fx, Fy, Fz, Mx, My, Mz]`` [N, N m]. Sign: see the module docstring.
    """
    return mount_wrench(model, newton_euler(model, pose, twist, twist_rate))


def inverse_dynamics_and_wrench(model: Simulator, pose, twist, twist_rate):
    """Leg forces (n, 6) [N] and base wrench (n, 6) [N, N m] from one Newton-Euler pass.

    The fast path: the same equations as :func:`newton_euler` and
    :func:`mount_wrench`, compiled per sample (:mod:`microvib.mechanics.compiled`).
    """
    pose = as_samples(pose, 6, "pose")
    twist = as_samples(twist, 6, "twist")
    twist_rate = as_samples(twist_rate, 6, "twist_rate")
    if not pose.shape == twist.shape == twist_rate.shape:
        raise ValueError(f"pose, twist and twist_rate must have the same number of samples, got "
                         f"{pose.shape[0]}, {twist.shape[0]}, {twist_rate.shape[0]}")
    return compiled.inverse_dynamics_and_wrench(model, pose, twist, twist_rate)


def _leg_mass_matrices(model: Simulator, kin: PlatformKinematics) -> np.ndarray:
    """``M_leg`` of eq. (32), corrected as docs/paper.md explains, shape (n, 6, 3, 3)."""
    transverse, j_upper, j_lower = _leg_centroid_jacobians(model, kin)
    length = kin.leg_lengths[..., None, None]
    return (model.upper_mass * np.swapaxes(j_upper, -1, -2) @ j_upper
            + model.lower_mass * np.swapaxes(j_lower, -1, -2) @ j_lower
            + model.leg_inertia_sum / length**2 * transverse)


def mass_matrix(model: Simulator, pose) -> np.ndarray:
    """Mass matrix ``M(q)`` in twist coordinates (eq. 48), shape (n, 6, 6). [kg, kg m, kg m^2]

    The platform block is written about the origin of {P} with the inertia
    about the centroid, so the centroid offset enters through ``m skew(R c)``
    and the parallel-axis term ``-m skew(R c)^2``; eq. (48) prints the
    offset blocks with the same sign, which is not symmetric.
    """
    kin = platform_kinematics(model, pose)
    n = kin.origin.shape[0]
    m = model.platform_mass
    rc = kin.rotation @ model.platform_com
    S = skew(rc)
    inertia = _platform_inertia_in_base(model, kin)
    M = np.zeros((n, 6, 6))
    M[:, :3, :3] = m * np.eye(3)
    M[:, :3, 3:] = -m * S
    M[:, 3:, :3] = m * S
    M[:, 3:, 3:] = inertia - m * S @ S
    Jp = joint_jacobians(kin)                                                # eq. (4)
    M += np.einsum("nkai,nkab,nkbj->nij", Jp, _leg_mass_matrices(model, kin), Jp)
    return M


def stiffness_matrix(model: Simulator) -> np.ndarray:
    """``K = k J^T J`` at the nominal pose (eq. 43), shape (6, 6)."""
    J = model.nominal_leg_jacobian
    return model.stiffness * J.T @ J


def damping_matrix(model: Simulator) -> np.ndarray:
    """``C = c J^T J`` at the nominal pose (eq. 43), shape (6, 6)."""
    J = model.nominal_leg_jacobian
    return model.damping * J.T @ J


def forward_dynamics(model: Simulator, pose, twist, leg_forces) -> np.ndarray:
    """Twist rate from actuator forces (eq. 48 solved for ``dnu/dt``), shape (n, 6).

    Uses ``J^T F_0 = b(q, nu)`` with ``F_0`` the inverse dynamics at zero
    acceleration, so ``M dnu/dt = J^T (F - F_0)``.
    """
    pose = as_samples(pose, 6, "pose")
    twist = as_samples(twist, 6, "twist")
    forces = as_samples(leg_forces, 6, "leg_forces")
    bias = inverse_dynamics(model, pose, twist, np.zeros_like(twist))
    J = leg_jacobian(model, pose)
    rhs = np.einsum("nji,nj->ni", J, forces - bias)
    return np.linalg.solve(mass_matrix(model, pose), rhs[..., None])[..., 0]


def kinetic_energy(model: Simulator, pose, twist) -> np.ndarray:
    """``T = 1/2 nu^T M nu``, shape (n,). [J]"""
    twist = as_samples(twist, 6, "twist")
    return 0.5 * np.einsum("ni,nij,nj->n", twist, mass_matrix(model, pose), twist)


def potential_energy(model: Simulator, pose) -> np.ndarray:
    """Membrane strain energy ``1/2 k sum (l_i - l_i0)^2`` (eq. 37), shape (n,). [J]"""
    stretch = platform_kinematics(model, pose).leg_lengths - model.nominal_leg_lengths
    return 0.5 * model.stiffness * np.sum(stretch**2, axis=1)


def momentum(model: Simulator, pose, twist) -> np.ndarray:
    """Total momentum of the 13 moving bodies, shape (n, 6).

    ``[P; H_O]``: linear momentum [kg m/s] and angular momentum about the
    mount point ``O`` [kg m^2/s], summed body by body from the centroid
    velocities and angular velocities.
    """
    pose = as_samples(pose, 6, "pose")
    twist = as_samples(twist, 6, "twist")
    lk = leg_kinematics(model, pose, twist)
    kin = lk.platform
    O = model.mount_point
    m = model.platform_mass
    rc = kin.rotation @ model.platform_com
    v_c = twist[:, :3] + cross(twist[:, 3:], rc)
    inertia = _platform_inertia_in_base(model, kin)
    linear = m * v_c
    angular = cross(kin.origin + rc - O, m * v_c) + np.einsum("nij,nj->ni", inertia, twist[:, 3:])
    mu, ml = model.upper_mass, model.lower_mass
    linear = linear + (mu * lk.upper_com_velocity + ml * lk.lower_com_velocity).sum(axis=1)
    angular = angular + (cross(lk.upper_com - O, mu * lk.upper_com_velocity)
                         + cross(lk.lower_com - O, ml * lk.lower_com_velocity)
                         + model.leg_inertia_sum * lk.angular_velocity).sum(axis=1)
    return np.concatenate([linear, angular], axis=1)


def momentum_matrix(model: Simulator, pose) -> np.ndarray:
    """``A(q)`` with ``[P; H_O] = A(q) nu``, shape (n, 6, 6).

    Since the base wrench is minus the momentum rate,
    ``base_wrench = -A(q) dnu/dt - (dA/dt) nu``; at the nominal pose the
    constant ``-A(0)`` is the map from platform acceleration to base wrench
    (the paper's ``Theta`` of eq. 68, up to the sign of the wrench).
    """
    kin = platform_kinematics(model, pose)
    n = kin.origin.shape[0]
    O = model.mount_point
    m = model.platform_mass
    rc = kin.rotation @ model.platform_com
    S = skew(rc)
    D = skew(kin.origin + rc - O)
    inertia = _platform_inertia_in_base(model, kin)
    A = np.zeros((n, 6, 6))
    # platform: v_c = v - skew(R c) omega
    A[:, :3, :3] = m * np.eye(3)
    A[:, :3, 3:] = -m * S
    A[:, 3:, :3] = m * D
    A[:, 3:, 3:] = -m * D @ S + inertia
    # legs: centroid velocities and leg angular velocity are linear in the joint velocity v_p (eqs. 11, 17, 20)
    u, length = kin.leg_axes, kin.leg_lengths[..., None, None]
    _, j_upper, j_lower = _leg_centroid_jacobians(model, kin)
    mu, ml = model.upper_mass, model.lower_mass
    upper = kin.joints - model.upper_com * u
    lower = model.base_joints + model.lower_com * u
    linear = mu * j_upper + ml * j_lower
    angular = (mu * skew(upper - O) @ j_upper + ml * skew(lower - O) @ j_lower
               + model.leg_inertia_sum / length * skew(u))
    Jp = joint_jacobians(kin)
    A[:, :3] += np.einsum("nkab,nkbj->naj", linear, Jp)
    A[:, 3:] += np.einsum("nkab,nkbj->naj", angular, Jp)
    return A


def wrench_matrix(model: Simulator) -> np.ndarray:
    """Small-motion map from twist rate to base wrench at the nominal pose, ``-A(0)``, shape (6, 6).

    The paper's ``Theta = [Theta_T; Theta_R]`` (eq. 68) is this matrix with
    the opposite sign, its wrench being the base's force on the legs.
    """
    return -momentum_matrix(model, np.zeros(6))[0]
