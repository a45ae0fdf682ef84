"""Amplifier commands for a planned drive: what the coils need to give the planned leg forces.

With voice coils (:mod:`microvib.mechanics.actuators`) a drive is six amplifier
commands. A plan gives the leg forces and the motion at its samples; the
command also needs the force's rate, which is taken from the quintic spline
through the planned forces (the same spline by which a simulation reads a
drive between samples), and the legs' extension rates, exact from the
planned pose and twist (eq. 6). The limits ``max_current`` and
``max_voltage`` are checked on the currents and voltages of these commands.
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import make_interp_spline

from ..mechanics import compiled
from ..mechanics.model import Simulator
from ..mechanics.simulation import Trajectory
from .limits import check_limit


def commands_for_plan(model: Simulator, trajectory: Trajectory):
    """``(commands, currents, voltages)``, each (n, 6), that make ``model``'s coils give the planned forces."""
    forces = trajectory.leg_forces
    force_rate = make_interp_spline(trajectory.time, forces, k=min(5, forces.shape[0] - 1), axis=0).derivative()(
        trajectory.time)
    _, leg_rate = compiled.leg_motion(model, trajectory.pose, trajectory.twist)
    commands, currents, voltages = model.actuators.commands_for(forces, force_rate, leg_rate)
    coils = model.actuators
    check_limit("current", coils.max_current, "A", trajectory.time, currents)
    check_limit("voltage", coils.max_voltage, "V", trajectory.time, voltages)
    return commands, currents, voltages


def force_commands(model: Simulator, forces) -> np.ndarray:
    """The drive of leg-force commands (n, 6) that gives the planned ``forces``: each over its leg's ``force_gain``.

    A calibrated model (``[drive] force_gain``) knows that leg ``i`` gives
    ``force_gain[i]`` times what it is commanded; its plans stay drives of
    leg forces, divided by that gain.
    """
    return np.asarray(forces, dtype=float) / model.force_gain
