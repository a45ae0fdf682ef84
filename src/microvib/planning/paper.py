"""The paper's planning method as printed (eqs. 61-72), kept as the baseline to beat.

docs/paper.md says what is wrong with it: the constant small-motion matrix
drops the velocity-product terms, and the double integration from rest drifts.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import cumulative_trapezoid

from ..mechanics.dynamics import inverse_dynamics_and_wrench, wrench_matrix
from ..mechanics.model import Simulator
from ..mechanics.simulation import Trajectory
from .request import Plan, PlanRequest, StageProgress, ramped


def plan_paper(model: Simulator, target, *, sample_rate: float = 20_000.0, duration: float = 1.0,
               ramp: float = 0.1, progress: StageProgress | None = None) -> Plan:
    """The paper's planning method, as printed (eqs. 61-72), kept as a baseline.

    The platform acceleration is the target through the constant
    small-motion matrix (eq. 70, ``Theta`` at the nominal pose); velocity and
    pose are its first and second time integrals from zero (eq. 71,
    trapezoidal rule, the angles taken as integrals of ``omega``); the leg
    forces follow from the dynamics (eq. 72). Velocity-product terms of the
    wrench are dropped and nothing keeps the integrals from drifting.
    """
    request = PlanRequest(sample_rate, duration, ramp)
    request.check_target(target)
    t = request.time_grid()
    w_target = ramped(target, t[-1], ramp)(t)
    accel = np.linalg.solve(wrench_matrix(model), w_target.T).T          # eq. (70)
    twist = cumulative_trapezoid(accel, t, axis=0, initial=0.0)          # eq. (71)
    pose = cumulative_trapezoid(twist, t, axis=0, initial=0.0)
    forces, wrench = inverse_dynamics_and_wrench(model, pose, twist, accel)         # eq. (72)
    diagnostics = {"final_pose": pose[-1].tolist(), "final_twist": twist[-1].tolist()}
    return Plan(Trajectory(t, pose, twist, accel, forces, wrench), w_target, np.zeros_like(w_target),
                "paper", sample_rate, t[-1], ramp, diagnostics)
