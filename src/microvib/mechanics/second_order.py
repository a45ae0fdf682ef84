"""What the linear machine leaves out, to second order: the residual that drives its correction.

The machine is ``y' = f(y, u)``, ``w = g(y, u)`` (state ``y = [q, nu, i]``: pose, twist and, where they are
states, the coils' currents; the base wrench ``w``), and :func:`~microvib.mechanics.small_motion.state_space` is
its linearisation ``y' = A y + B u``, ``w = C y + D u`` about the nominal pose at rest. Write the motion as
``y = y1 + y2 + ...``, ``y1`` the linear system's response to the drive and ``y2`` second order in it. Then, to
third order in the motion,

    y2' = A y2 + r(t),    r = f(y1, u) - A y1 - B u,
    w   = C y1 + D u  +  C y2 + e(t),    e = g(y1, u) - C y1 - D u,

so ``y2`` is the same linear system driven by the residual ``(r, e)`` of the linear motion itself: both are
quadratic in ``y1`` (the change of the Jacobian and the mass matrix with the pose, the velocity terms, the
angle rates' change with the angles) and what is left is third order: the linear motion's error ``|x| / L`` times
the correction's own relative size.

The residual is read off one inverse-dynamics pass per sample (eqs. 43, 48 and 68 in their nonlinear form,
:func:`~microvib.mechanics.compiled.inverse_dynamics_and_wrench`) rather than the forward dynamics' seven: the
legs' forces ``F_id`` and base wrench ``w_id`` that make the platform move with the linear motion's own
acceleration ``a1 = nu1'`` give

    r_nu = M^-1 J^T (F - F_id),     r_q = dq/dt(q1, nu1) - nu1,    r_i = -(K / L) (l'(q1, nu1) - J nu1),
    e    = w_id - (C y1 + D u) + Theta M^-1 J^T (F - F_id),

because the forward dynamics' acceleration differs from ``a1`` by ``Phi(q1)^-1 (F - F_id)``, which to second
order is the nominal ``M^-1 J^T (F - F_id)`` (``F - F_id`` is itself second order), and the wrench by ``Theta``
times that (eq. 68). ``r_i`` is a voltage amplifier's back-EMF on the legs' true rates ``l'``; a current loop's
own equation is linear. :class:`Residual` gives ``[r_q, F - F_id, r_i, e_0]`` (``e_0 = w_id - C y1 - D u``)
and the matrices that take it into the linear system's states and wrench.
"""

from __future__ import annotations

import numpy as np

from . import compiled
from .kinematics import pose_rate_from_twist
from .model import Simulator
from .small_motion import force_input, leg_force_map, state_space


class Residual:
    """The second-order residual of ``model``'s linear motion (module docstring), its matrices made once.

    ``inputs``: ``(B_r, D_r)``, the states' rates (n, m) and the wrench (6, m) per unit of the residual's
    ``m = n + 6`` columns ``[r_q, F - F_id, r_i, e_0]`` (``n = 12 + c`` states, ``c`` the current states).
    """

    def __init__(self, model: Simulator):
        self.model = model
        self.A, self.B, self.C, self.D = state_space(model)
        self.Fu, self.Fi = leg_force_map(model)
        n = self.A.shape[0]
        B_F, D_F = force_input(model)
        B_r, D_r = np.zeros((n, n + 6)), np.zeros((6, n + 6))
        B_r[:6, :6] = np.eye(6)                             # r_q
        B_r[:, 6:12], D_r[:, 6:12] = B_F, D_F               # F - F_id
        B_r[12:, 12:n] = np.eye(n - 12)                     # r_i
        D_r[:, n:] = np.eye(6)                              # e_0
        self.inputs = B_r, D_r

    def __call__(self, states, drive) -> np.ndarray:
        """The residual (k, n + 6) at ``states`` (k, n) of the linear system under ``drive`` (k, 6) there."""
        y = np.asarray(states, dtype=float)
        u = np.asarray(drive, dtype=float)
        model, n = self.model, y.shape[1]
        pose, twist, current = y[:, :6], y[:, 6:12], y[:, 12:]
        rate = y @ self.A.T + u @ self.B.T
        forces = u @ self.Fu.T + current @ self.Fi.T
        forces_id, wrench_id = compiled.inverse_dynamics_and_wrench(model, pose, twist, rate[:, 6:12])
        out = np.zeros((y.shape[0], n + 6))
        out[:, :6] = pose_rate_from_twist(pose, twist) - twist
        out[:, 6:12] = forces - forces_id
        coils = model.actuators
        if n > 12 and coils.amplifier == "voltage":         # the back-EMF on the legs' true rates
            linear_rates = twist @ model.nominal_leg_jacobian.T
            out[:, 12:n] = -(coils.force_constant / coils.inductance) * (compiled.leg_motion(model, pose, twist)[1]
                                                                          - linear_rates)
        out[:, n:] = wrench_id - (y @ self.C.T + u @ self.D.T)
        return out
