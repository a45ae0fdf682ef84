"""Inverse and forward kinematics of the hexapod (paper §3.1, eqs. 1-23).

Conventions
-----------
* Pose ``q = [x, y, z, gamma, beta, alpha]``: the displacement of ``{P}`` from
  its nominal position, in ``{B}`` [m], and X-Y-Z fixed angles (roll about
  x, pitch about y, yaw about z) [rad]. ``R = Rz(alpha) Ry(beta) Rx(gamma)``
  (eq. 2, with the misprinted element (2,3) corrected).
* Twist ``nu = [v; omega]``: velocity of the origin of ``{P}`` and the
  platform's angular velocity, both in ``{B}``. For small angles ``omega``
  equals the angle rates, as the paper assumes; here the exact map
  ``omega = E(q) [gamma', beta', alpha']`` is used (:func:`angle_rate_matrix`).
* Every function takes a leading sample axis: ``pose`` of shape (n, 6)
  (a single (6,) pose is promoted to (1, 6)).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from .model import Simulator


def as_samples(array, width: int, name: str) -> np.ndarray:
    """Promote ``array`` to shape (n, width) float; raise naming ``name`` if it cannot be."""
    arr = np.asarray(array, dtype=float)
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != width:
        raise ValueError(f"trailing dimension of {name} must be {width}, got shape {np.shape(array)}")
    return arr


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a x b`` over the last axis, broadcasting; a lean ``np.cross`` for the hot paths."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrices, shape (..., 3, 3), with ``skew(a) @ b == a x b``."""
    v = np.asarray(v, dtype=float)
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


def rotation_matrix(angles: np.ndarray) -> np.ndarray:
    """``R = Rz(alpha) Ry(beta) Rx(gamma)`` from ``[gamma, beta, alpha]`` (eq. 2, corrected).

    Parameters
    ----------
    angles : ndarray, shape (n, 3)
        X-Y-Z fixed angles. [rad]

    Returns
    -------
    ndarray, shape (n, 3, 3)
        Rotation from ``{P}`` to ``{B}``.
    """
    g, b, a = angles[:, 0], angles[:, 1], angles[:, 2]
    cg, sg, cb, sb, ca, sa = np.cos(g), np.sin(g), np.cos(b), np.sin(b), np.cos(a), np.sin(a)
    R = np.empty((angles.shape[0], 3, 3))
    R[:, 0, 0] = ca * cb
    R[:, 0, 1] = ca * sb * sg - sa * cg
    R[:, 0, 2] = ca * sb * cg + sa * sg
    R[:, 1, 0] = sa * cb
    R[:, 1, 1] = sa * sb * sg + ca * cg
    R[:, 1, 2] = sa * sb * cg - ca * sg   # eq. (2) prints cos(alpha) for the first factor
    R[:, 2, 0] = -sb
    R[:, 2, 1] = cb * sg
    R[:, 2, 2] = cb * cg
    return R


def angle_rate_matrix(angles: np.ndarray) -> np.ndarray:
    """``E`` with ``omega = E [gamma', beta', alpha']`` for X-Y-Z fixed angles, shape (n, 3, 3).

    Columns: ``Rz Ry e_x``, ``Rz e_y``, ``e_z``. The paper takes ``E = I``
    (``omega = [gamma', beta', alpha']`` below eq. 3), exact only at zero angle.
    """
    b, a = angles[:, 1], angles[:, 2]
    cb, sb, ca, sa = np.cos(b), np.sin(b), np.cos(a), np.sin(a)
    E = np.zeros((angles.shape[0], 3, 3))
    E[:, 0, 0], E[:, 1, 0], E[:, 2, 0] = ca * cb, sa * cb, -sb
    E[:, 0, 1], E[:, 1, 1] = -sa, ca
    E[:, 2, 2] = 1.0
    return E


def angle_rate_matrix_derivative(angles: np.ndarray, angle_rates: np.ndarray) -> np.ndarray:
    """Time derivative of :func:`angle_rate_matrix` along ``angle_rates``, shape (n, 3, 3)."""
    b, a = angles[:, 1], angles[:, 2]
    db, da = angle_rates[:, 1], angle_rates[:, 2]
    cb, sb, ca, sa = np.cos(b), np.sin(b), np.cos(a), np.sin(a)
    dE = np.zeros((angles.shape[0], 3, 3))
    dE[:, 0, 0] = -sa * cb * da - ca * sb * db
    dE[:, 1, 0] = ca * cb * da - sa * sb * db
    dE[:, 2, 0] = -cb * db
    dE[:, 0, 1] = -ca * da
    dE[:, 1, 1] = -sa * da
    return dE


def twist_from_pose_rates(pose, pose_rate, pose_accel=None):
    """Twist ``[v; omega]`` (and its rate) from pose derivatives.

    Parameters
    ----------
    pose, pose_rate : array_like, shape (n, 6)
        ``q`` and ``dq/dt``. [m, rad], [m/s, rad/s]
    pose_accel : array_like, shape (n, 6), optional
        ``d2q/dt2``. [m/s^2, rad/s^2]

    Returns
    -------
    twist : ndarray, shape (n, 6)
    twist_rate : ndarray, shape (n, 6)
        Only when ``pose_accel`` is given.
    """
    pose = as_samples(pose, 6, "pose")
    rate = as_samples(pose_rate, 6, "pose_rate")
    E = angle_rate_matrix(pose[:, 3:])
    twist = np.concatenate([rate[:, :3], np.einsum("nij,nj->ni", E, rate[:, 3:])], axis=1)
    if pose_accel is None:
        return twist
    acc = as_samples(pose_accel, 6, "pose_accel")
    dE = angle_rate_matrix_derivative(pose[:, 3:], rate[:, 3:])
    omega_dot = np.einsum("nij,nj->ni", E, acc[:, 3:]) + np.einsum("nij,nj->ni", dE, rate[:, 3:])
    return twist, np.concatenate([acc[:, :3], omega_dot], axis=1)


def pose_rate_from_twist(pose, twist) -> np.ndarray:
    """``dq/dt`` from the twist (inverse of :func:`twist_from_pose_rates`), shape (n, 6).

    ``E [gamma', beta', alpha'] = omega`` solved in closed form (:func:`angle_rate_matrix`'s first row and
    column): ``gamma' = (cos a wx + sin a wy) / cos b``, ``beta' = -sin a wx + cos a wy``,
    ``alpha' = wz + gamma' sin b``, as the compiled kernels do."""
    pose = as_samples(pose, 6, "pose")
    twist = as_samples(twist, 6, "twist")
    b, a = pose[:, 4], pose[:, 5]
    cb, sb, ca, sa = np.cos(b), np.sin(b), np.cos(a), np.sin(a)
    wx, wy, wz = twist[:, 3], twist[:, 4], twist[:, 5]
    gamma_rate = (ca * wx + sa * wy) / cb
    return np.concatenate([twist[:, :3], np.stack([gamma_rate, -sa * wx + ca * wy, wz + gamma_rate * sb],
                                                   axis=1)], axis=1)


@dataclass(frozen=True)
class PlatformKinematics:
    """Platform pose quantities in ``{B}``, leading sample axis ``n``."""

    rotation: np.ndarray        #: (n, 3, 3) ``R`` from {P} to {B}
    origin: np.ndarray          #: (n, 3) origin of {P} [m]
    joint_offsets: np.ndarray   #: (n, 6, 3) ``R p_i`` (joint minus origin) [m]
    joints: np.ndarray          #: (n, 6, 3) platform joints ``P_i`` [m]
    leg_vectors: np.ndarray     #: (n, 6, 3) ``l_i = P_i - B_i`` (eq. 1) [m]
    leg_lengths: np.ndarray     #: (n, 6) eq. (5) [m]
    leg_axes: np.ndarray        #: (n, 6, 3) unit vectors ``l_ni``


def platform_kinematics(model: "Simulator", pose) -> PlatformKinematics:
    """Joint positions and leg vectors at ``pose`` (eqs. 1, 5)."""
    pose = as_samples(pose, 6, "pose")
    R = rotation_matrix(pose[:, 3:])
    origin = model.platform_origin + pose[:, :3]
    offsets = np.einsum("nij,kj->nki", R, model.platform_joints)
    joints = origin[:, None, :] + offsets
    legs = joints - model.base_joints                       # eq. (1)
    lengths = np.linalg.norm(legs, axis=-1)                 # eq. (5)
    return PlatformKinematics(R, origin, offsets, joints, legs, lengths, legs / lengths[..., None])


def leg_jacobian(model: "Simulator", pose) -> np.ndarray:
    """Leg Jacobian ``J`` (eq. 9): leg length rates from the twist, shape (n, 6, 6).

    Row ``i`` is ``[l_ni^T, (R p_i x l_ni)^T]``, so ``dL/dt = J @ [v; omega]``
    with ``v`` the velocity of the origin of {P} and ``omega`` in {B}.
    """
    kin = platform_kinematics(model, pose)
    return np.concatenate([kin.leg_axes, cross(kin.joint_offsets, kin.leg_axes)], axis=-1)


def joint_jacobians(kin: PlatformKinematics) -> np.ndarray:
    """``^{pi}J_q = [E3, -skew(R p_i)]`` (eq. 4): joint velocities from the twist, shape (n, 6, 3, 6)."""
    n = kin.origin.shape[0]
    out = np.zeros((n, 6, 3, 6))
    out[..., :3] = np.eye(3)
    out[..., 3:] = -skew(kin.joint_offsets)
    return out


@dataclass(frozen=True)
class LegKinematics:
    """Velocities and accelerations of the legs (eqs. 3-21), leading sample axis ``n``.

    All vectors are in {B}; leg index is the second axis.
    """

    platform: PlatformKinematics
    joint_velocity: np.ndarray        #: (n, 6, 3) eq. (3) [m/s]
    joint_acceleration: np.ndarray    #: (n, 6, 3) eq. (13) [m/s^2]
    length_rate: np.ndarray           #: (n, 6) eq. (6) [m/s]
    angular_velocity: np.ndarray      #: (n, 6, 3) eq. (11) [rad/s]
    angular_acceleration: np.ndarray  #: (n, 6, 3) eq. (12) [rad/s^2]
    axis_rate: np.ndarray             #: (n, 6, 3) d l_ni/dt [1/s]
    axis_accel: np.ndarray            #: (n, 6, 3) d2 l_ni/dt2 [1/s^2]
    upper_com: np.ndarray             #: (n, 6, 3) upper part centroid [m]
    upper_com_velocity: np.ndarray    #: (n, 6, 3) eq. (16) [m/s]
    upper_com_acceleration: np.ndarray  #: (n, 6, 3) eq. (19) [m/s^2]
    lower_com: np.ndarray             #: (n, 6, 3) lower part centroid [m]
    lower_com_velocity: np.ndarray    #: (n, 6, 3) eq. (20) [m/s]
    lower_com_acceleration: np.ndarray  #: (n, 6, 3) eq. (21) [m/s^2]


def leg_kinematics(model: "Simulator", pose, twist, twist_rate=None) -> LegKinematics:
    """Leg velocities and accelerations from the platform motion.

    Parameters
    ----------
    model : Simulator
    pose : array_like, shape (n, 6)
        [m, rad]
    twist : array_like, shape (n, 6)
        ``[v; omega]`` in {B}. [m/s, rad/s]
    twist_rate : array_like, shape (n, 6), optional
        ``d/dt [v; omega]``; zero when omitted (then the accelerations hold
        only the velocity-product terms). [m/s^2, rad/s^2]

    Notes
    -----
    The leg's angular velocity is taken perpendicular to its axis (eq. 11).
    A real universal joint lets the leg spin slightly about its own axis
    when it swings both ways; with the zero axial inertia assumed here that
    spin carries no momentum, so the dynamics do not depend on it.

    The centroid accelerations are written through the axis acceleration
    ``d2n/dt2 = eps x n - |omega_a|^2 n`` rather than the printed eqs. (19)
    and (21), which are the same quantity expanded (and hard to read in the
    source).
    """
    kin = platform_kinematics(model, pose)
    n = kin.origin.shape[0]
    twist = as_samples(twist, 6, "twist")
    twist_rate = np.zeros((n, 6)) if twist_rate is None else as_samples(twist_rate, 6, "twist_rate")
    v, w = twist[:, None, :3], twist[:, None, 3:]
    dv, dw = twist_rate[:, None, :3], twist_rate[:, None, 3:]
    r = kin.joint_offsets
    u, length = kin.leg_axes, kin.leg_lengths[..., None]

    vp = v + cross(w, r)                                          # eq. (3)
    ap = dv + cross(dw, r) + cross(w, cross(w, r))          # eq. (13)
    ldot = np.einsum("nki,nki->nk", u, vp)                           # eq. (6)
    omega = cross(u, vp) / length                                 # eq. (11)
    eps = cross(u, ap) / length - 2.0 * ldot[..., None] * omega / length   # eq. (12)
    udot = cross(omega, u)
    uddot = cross(eps, u) - np.einsum("nki,nki->nk", omega, omega)[..., None] * u

    ru, rl = model.upper_com, model.lower_com
    upper = kin.joints - ru * u
    upper_v = vp - ru * udot                                         # eq. (16)
    upper_a = ap - ru * uddot                                        # eq. (19)
    lower = model.base_joints + rl * u
    lower_v = rl * udot                                              # eq. (20)
    lower_a = rl * uddot                                             # eq. (21)
    return LegKinematics(kin, vp, ap, ldot, omega, eps, udot, uddot,
                         upper, upper_v, upper_a, lower, lower_v, lower_a)


def forward_kinematics(model: "Simulator", leg_lengths, *, initial_pose=None,
                       tol: float = 1e-13, max_iter: int = 50) -> np.ndarray:
    """Pose from six leg lengths (Newton's method on eq. 5), shape (n, 6).

    Parameters
    ----------
    leg_lengths : array_like, shape (n, 6)
        [m]
    initial_pose : array_like, shape (n, 6), optional
        Starting guess; the nominal pose when omitted. The assembly mode
        found is the one nearest the guess.
    tol : float
        Convergence tolerance on the leg lengths. [m]

    Raises
    ------
    ValueError
        If Newton's method does not converge (lengths out of reach or a
        singular pose).
    """
    target = as_samples(leg_lengths, 6, "leg_lengths")
    pose = np.zeros_like(target) if initial_pose is None else as_samples(initial_pose, 6, "initial_pose").copy()
    for _ in range(max_iter):
        kin = platform_kinematics(model, pose)
        residual = kin.leg_lengths - target
        if np.max(np.abs(residual)) < tol:
            return pose
        # d l / d q = J(q) T(q), T maps pose rates to the twist.
        jac = leg_jacobian(model, pose)
        E = angle_rate_matrix(pose[:, 3:])
        dl_dq = np.concatenate([jac[..., :3], jac[..., 3:] @ E], axis=-1)
        try:
            pose = pose - np.linalg.solve(dl_dq, residual[..., None])[..., 0]
        except np.linalg.LinAlgError:
            break
        if not np.all(np.isfinite(pose)):
            break
    raise ValueError(f"forward kinematics did not converge: leg length residual "
                     f"{np.max(np.abs(residual)):.3g} m (lengths out of reach or a singular pose)")
