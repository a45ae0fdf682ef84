"""Frequency-domain planning of a tone table through the linear small-motion response."""

from __future__ import annotations

import numpy as np

from ..errors import MicrovibError
from ..mechanics.model import Simulator
from ..mechanics.simulation import Trajectory
from ..mechanics.small_motion import frequency_response, motion_response
from ..disturbance.targets import ToneTable
from .request import Plan, PlanRequest, StageProgress, ramped, raised_cosine_envelope


def plan_frequency_domain(model: Simulator, target: ToneTable, *, sample_rate: float = 20_000.0,
                          duration: float = 1.0, ramp: float = 0.1, progress: StageProgress | None = None) -> Plan:
    """Steady-state drive of a tone table from the linear frequency response.

    Each tone's leg-force phasor is ``G(f)^-1 W``; the drive is their sum
    under the ramp envelope. Valid for small motions; it ignores the ramps'
    transients and the velocity-product terms. The trajectory carries the
    linear steady-state motion under the same envelope (pose from
    :func:`motion_response`, its rate without the envelope's slope), so the
    drive's stroke and leg velocity can be checked against the limits.
    """
    if not isinstance(target, ToneTable):
        raise MicrovibError("frequency-domain planning needs a tone table target")
    request = PlanRequest(sample_rate, duration, ramp)
    request.check_target(target)
    t = request.time_grid()
    env = raised_cosine_envelope(t, t[-1], ramp)[:, None]
    G = frequency_response(model, target.frequencies)
    phasors = target.amplitudes * np.exp(1j * target.phases)              # W = Im(phasor e^{iwt})
    force_phasors = np.linalg.solve(G, phasors[..., None])[..., 0]
    pose_phasors = (motion_response(model, target.frequencies) @ force_phasors[..., None])[..., 0]
    omega = 2 * np.pi * target.frequencies

    def tones(p):
        return env * np.imag(np.exp(1j * omega[None, :, None] * t[:, None, None]) * p[None]).sum(axis=1)
    forces = tones(force_phasors)
    pose, pose_rate = tones(pose_phasors), tones(1j * omega[:, None] * pose_phasors)
    w_target = ramped(target, t[-1], ramp)(t)
    return Plan(Trajectory(t, pose, pose_rate, np.zeros_like(forces), forces, w_target), w_target,
                np.zeros_like(forces), "frf", sample_rate, t[-1], ramp, {})
