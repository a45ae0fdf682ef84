"""Compiled per-sample kernels of the hot paths (numba).

Same physics as :mod:`microvib.mechanics.dynamics` and :mod:`microvib.mechanics.kinematics`,
whose docstrings carry the paper's equation numbers and the departures from
the printed forms; here each formula is written once per sample, with
3-vectors as tuples, so that a whole trajectory runs as one fused loop on
every core instead of a few hundred numpy temporaries. Tests check every
kernel against the vectorised numpy path and against finite differences of
the momentum (``tests/test_compiled.py``).

Kernels
-------
* :func:`inverse_dynamics_and_wrench`: leg forces and base wrench from
  ``(q, nu, dnu/dt)`` (Newton-Euler, eqs. 50-60).
* :func:`twist_from_momentum`: ``nu = A(q)^-1 h`` and ``dq/dt`` (the exact
  planner's inner step).
* :func:`twist_rate_for_wrench`: ``dnu/dt`` so that the base wrench at
  ``(q, nu)`` equals a given wrench, then the leg forces and the wrench.
* :func:`twist_rate_for_forces`: forward dynamics, ``dnu/dt`` from leg forces.
* :func:`leg_motion`: leg stroke and length rate (eqs. 1, 5, 6).

The first call compiles (a few seconds, cached on disk afterwards).
"""

from __future__ import annotations

import numpy as np

from .fixed_step import _fixed_step_loop
from .kernels import BLOCK, _cumulative_integral, _id_wrench_loop, _leg_motion_loop, _newton_euler, _state_derivative, _twist_from_momentum_loop, _twist_rate_for_forces_loop, _twist_rate_for_wrench_loop  # noqa: F401  (BLOCK: the drivers' block)
from .model import Simulator


# --- public wrappers ------------------------------------------------------------

def model_arrays(model: Simulator):
    """The model packed for the kernels: ``geo`` (24, 3) and ``par`` (14,), see :func:`_newton_euler`."""
    geo = np.vstack([model.base_joints, model.platform_joints, model.ujoint_axes, model.platform_origin,
                     model.mount_point, model.platform_com, model.platform_inertia]).astype(float)
    par = np.concatenate([[model.platform_mass, model.upper_mass, model.lower_mass, model.upper_com,
                           model.lower_com, model.leg_inertia_sum, model.stiffness, model.damping],
                          model.nominal_leg_lengths]).astype(float)
    return np.ascontiguousarray(geo), par


def _samples(*arrays):
    out = [np.ascontiguousarray(np.atleast_2d(np.asarray(a, dtype=float))) for a in arrays]
    n = out[0].shape[0]
    for a in out:
        if a.ndim != 2 or a.shape != (n, 6):
            raise ValueError(f"expected arrays of shape (n, 6) with the same n, got {[x.shape for x in out]}")
    return out


def inverse_dynamics_and_wrench(model: Simulator, pose, twist, twist_rate):
    """Leg forces (n, 6) [N] and base wrench (n, 6) [N, N m]; compiled :func:`dynamics.inverse_dynamics_and_wrench`."""
    pose, twist, twist_rate = _samples(pose, twist, twist_rate)
    forces, wrench = np.empty_like(pose), np.empty_like(pose)
    _id_wrench_loop(*model_arrays(model), pose, twist, twist_rate, forces, wrench)
    return forces, wrench


def twist_from_momentum(model: Simulator, pose, momentum):
    """Twist ``A(q)^-1 h`` and pose rate ``dq/dt``, each (n, 6)."""
    pose, momentum = _samples(pose, momentum)
    twist, rate = np.empty_like(pose), np.empty_like(pose)
    _twist_from_momentum_loop(*model_arrays(model), pose, momentum, twist, rate)
    return twist, rate


def twist_rate_for_wrench(model: Simulator, pose, twist, wrench):
    """``dnu/dt`` that makes the base wrench equal ``wrench``, the leg forces and the wrench reached."""
    pose, twist, wrench = _samples(pose, twist, wrench)
    twist_rate, forces, reached = np.empty_like(pose), np.empty_like(pose), np.empty_like(pose)
    _twist_rate_for_wrench_loop(*model_arrays(model), pose, twist, wrench, twist_rate, forces, reached)
    return twist_rate, forces, reached


def twist_rate_for_forces(model: Simulator, pose, twist, leg_forces):
    """Forward dynamics ``dnu/dt`` from leg forces (compiled :func:`dynamics.forward_dynamics`), (n, 6)."""
    pose, twist, leg_forces = _samples(pose, twist, leg_forces)
    twist_rate = np.empty_like(pose)
    _twist_rate_for_forces_loop(*model_arrays(model), pose, twist, leg_forces, twist_rate)
    return twist_rate


def state_derivative(model_packed, y, forces) -> np.ndarray:
    """``d/dt [q, nu]`` (12,) at state ``y`` (12,) under leg forces (6,); ``model_packed`` from :func:`model_arrays`."""
    out = np.empty(12)
    _state_derivative(model_packed[0], model_packed[1], y, forces, out)
    return out


class FixedStepState:
    """What the fixed-step integrator carries from one block of a run to the next (see :func:`_fixed_step_loop`)."""

    def __init__(self):
        self.Phi, self.W = np.zeros((6, 6)), np.zeros((6, 6))
        self.perm, self.q_built = np.zeros(6, dtype=np.int64), np.zeros(6)
        self.guess, self.built = np.zeros(6), np.zeros(1, dtype=np.int64)
        self.current = np.zeros(6)           #: coil currents [A], for command drives
        self.end_stop = np.zeros(2)          #: (stroke [m], stiffness [N/m]) of the legs' end stops; 0: none
        self.contact = np.zeros(1, dtype=np.int64)   #: steps begun with a leg on its end stop, so far


def coil_arrays(actuators) -> tuple[int, np.ndarray]:
    """``(coil_mode, coil)`` of :func:`_fixed_step_loop` for :class:`microvib.mechanics.actuators.Actuators` (or None)."""
    coil = np.zeros((6, 5))
    if actuators is None:
        return 0, coil
    coil[:, 0], coil[:, 1], coil[:, 2] = actuators.force_constant, actuators.resistance, actuators.inductance
    coil[:, 3] = actuators.amplifier_gain
    if actuators.amplifier == "voltage":
        return 2, coil
    if actuators.current_bandwidth is None:
        raise ValueError("an ideal current amplifier has no electrical state: drive the legs with K G u")
    coil[:, 4] = 2 * np.pi * actuators.current_bandwidth
    return 1, coil


def integrate_fixed_step(model: Simulator, y0, forces_at_half_steps, step: float, substeps: int,
                         refactor: float = 1e-5, carry: FixedStepState | None = None, held: bool = False,
                         actuators=None):
    """States ``[q, nu]`` (n, 12), twist rates and base wrenches (n, 6) every ``substeps`` steps of RK4 from ``y0``.

    ``forces_at_half_steps`` (2 (n - 1) substeps + 1, 6) are the leg forces at
    ``t0 + j step / 2``, or with ``actuators`` (a current amplifier with a
    bandwidth, or a voltage amplifier) the amplifier commands; ``refactor``
    is the pose change after which the mass matrix is rebuilt; ``carry``
    continues the integrator's own state from an earlier block (and is
    updated). With ``actuators`` a fourth array, the coil currents (n, 6), is
    returned too. See :func:`_fixed_step_loop`.
    """
    table = np.ascontiguousarray(forces_at_half_steps, dtype=float)
    n = (table.shape[0] - 1) // (2 * substeps) + 1
    out, out_rate, out_wrench, out_current = np.empty((n, 12)), np.empty((n, 6)), np.empty((n, 6)), np.empty((n, 6))
    geo, par = model_arrays(model)
    c = FixedStepState() if carry is None else carry
    mode, coil = coil_arrays(actuators)
    _fixed_step_loop(geo, par, np.asarray(y0, dtype=float), table, float(step), int(substeps), float(refactor),
                     bool(held), out, out_rate, out_wrench, c.Phi, c.perm, c.q_built, c.W, c.guess, c.built,
                     mode, coil, c.current, out_current, c.end_stop, c.contact)
    return (out, out_rate, out_wrench) if actuators is None else (out, out_rate, out_wrench, out_current)


def leg_motion(model: Simulator, pose, twist):
    """Leg stroke (length change from nominal) [m] and length rate [m/s], each (n, 6)."""
    pose, twist = _samples(pose, twist)
    stroke, rate = np.empty_like(pose), np.empty_like(pose)
    _leg_motion_loop(*model_arrays(model), pose, twist, stroke, rate)
    return stroke, rate


def cumulative_integral(rate, first: int, dt: float, start, weights) -> np.ndarray:
    """Running integral of uniformly sampled ``rate`` (m, c) from sample ``first``, shape (m - first, c).

    ``weights`` (6, 6): row ``p`` holds the six-point weights for an interval
    whose left sample is the ``p``-th of the six (``planning.quadrature.interval_weights``).
    """
    rate = np.ascontiguousarray(rate, dtype=float)
    out = np.empty((rate.shape[0] - first, rate.shape[1]))
    _cumulative_integral(rate, int(first), float(dt), np.ascontiguousarray(start, dtype=float),
                         np.ascontiguousarray(weights, dtype=float), out)
    return out
