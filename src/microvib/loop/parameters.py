"""The calibration's parameters: what a machine as built differs in from its design, in units of its prior.

:class:`Parametrisation` maps a vector ``z`` (each parameter's distance from the design in prior spreads, the
tolerance of a machine as built) to a :class:`~microvib.machine.rig.VirtualRig`, and names each entry as the
model file does. See :mod:`.calibration` for the list and the fit.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..machine.drive_path import DrivePath

#: Machines a parametrisation keeps (:meth:`Parametrisation.rig`), the least recently used dropped first: more
#: than a finite-difference Jacobian's mechanical columns, so that its base machine is still there for the chain's.
MACHINES_KEPT = 64
#: Fitted parameters stay within this many prior standard deviations of the design.
BOUND = 4.0
#: A channel's sensitivity may lie beyond its prior, where the data say so, up to this relative gain error: an
#: acquisition further off than that is broken, not miscalibrated (and an unbounded gain would take up what
#: the mechanics cannot explain).
SENSITIVITY_RANGE = 0.10

#: Prior standard deviations used where a tolerance file does not give one (same keys and units as
#: :data:`microvib.files.model_file.TOLERANCE_KEYS`, plus ``platform_com`` [m] and the chain's resonances, relative).
DEFAULT_PRIORS = {
    "joint_position": 0.5e-3, "platform_mass": 0.05, "platform_inertia": 0.05, "leg_mass": 0.05,
    "stiffness": 0.10, "damping": 5.0, "force_gain": 0.03, "sensitivity": 0.01, "platform_com": 2e-3,
    "natural_frequency": 0.10, "damping_ratio": 0.5, "mount_frequency": 0.3, "mount_damping_ratio": 1.0,
    "cross_talk": 0.005,
}


@dataclass(frozen=True)
class Parameter:
    """One fitted parameter: its name as the model file says it, design value, prior spread and unit.

    ``prior`` False: a nuisance parameter (the path's delay, a resonance the design did not declare) whose
    ``sigma`` only scales the fit; no prior pulls it and no bound holds it.
    """

    name: str
    design: float
    sigma: float
    unit: str
    prior: bool = True


class Parametrisation:
    """Maps ``z`` (prior units about the design) to a rig, and names each entry."""

    def __init__(self, design_rig, priors: dict, *, hold: str, delay: float, sample_rate: float,
                 mount: tuple[float, float] | None = None):
        self.design = design_rig
        self.hold = hold
        sim = design_rig.machine
        self.principal, self.axes = np.linalg.eigh(sim.platform_inertia)
        params = []
        tol = {**DEFAULT_PRIORS, **priors}
        for kind, joints in (("base_joints", sim.base_joints), ("platform_joints", sim.platform_joints
                                                                + sim.platform_origin)):
            for i in range(6):
                for a, axis in enumerate("xyz"):
                    params.append(Parameter(f"{kind}[{i + 1}].{axis}", float(joints[i, a]), tol["joint_position"],
                                            "m"))
        coils = sim.actuators
        if coils is None:
            params += [Parameter(f"force_gain[{i + 1}]", float(sim.force_gain[i]), tol["force_gain"], "")
                       for i in range(6)]
        else:
            params += [Parameter(f"force_constant[{i + 1}]", float(coils.force_constant[i]),
                                 tol["force_gain"] * float(coils.force_constant[i]), "N/A") for i in range(6)]
        params.append(Parameter("platform.mass", sim.platform_mass, tol["platform_mass"] * sim.platform_mass, "kg"))
        params += [Parameter(f"platform.com.{axis}", float(sim.platform_com[a]), tol["platform_com"], "m")
                   for a, axis in enumerate("xyz")]
        params += [Parameter(f"platform.inertia[{a + 1}]", float(v), tol["platform_inertia"] * float(v), "kg m^2")
                   for a, v in enumerate(self.principal)]
        params.append(Parameter("legs.mass_factor", 1.0, tol["leg_mass"], ""))
        params.append(Parameter("legs.stiffness", sim.stiffness, tol["stiffness"] * sim.stiffness, "N/m"))
        params.append(Parameter("legs.damping", sim.damping, tol["damping"], "N s/m"))
        self.mechanical = len(params)
        chain = design_rig._chains(20_000.0)[0]
        self.sensitivity = (design_rig.plate is not None or design_rig.anti_alias_hz is not None
                            or design_rig.natural_frequency is not None)
        if self.sensitivity:            # a declared measuring chain: the sensitivities and cross talk at the wrench
            # a channel's cross talk reaches the wrench through the plate's lever arms: between a force and a
            # moment the entry is per metre (or metres), its spread the cross talk over (or times) a lever arm
            # of the machine's size, the base joints' radius
            lever = float(np.mean(np.linalg.norm(sim.base_joints[:, :2], axis=1)))
            scale = np.array([1.0, 1.0, 1.0, lever, lever, lever])
            units = ("", "1/m", "m")
            O = design_rig._output
            params += [Parameter(f"measurement.output_matrix[{i + 1},{j + 1}]", float(O[i, j]),
                                 tol["sensitivity"] if i == j else tol["cross_talk"] * scale[i] / scale[j],
                                 units[0 if (i < 3) == (j < 3) else (1 if i < 3 else 2)])
                       for i in range(6) for j in range(6)]
            if design_rig.plate is not None:    # each sensor channel's own sensitivity, as such
                e = np.broadcast_to(np.asarray(design_rig.sensitivity_error, dtype=float), (8,))
                params += [Parameter(f"measurement.sensitivity[{k + 1}]", float(e[k]), tol["sensitivity"], "")
                           for k in range(8)]
        else:                           # no chain declared: still each channel's sensitivity, as such
            O = design_rig._output
            params += [Parameter(f"measurement.output_matrix[{i + 1},{i + 1}]", float(O[i, i]), tol["sensitivity"], "")
                       for i in range(6)]
        self.resonance = chain.natural_frequency is not None
        if self.resonance:              # one resonance for all channels (the sensors are alike)
            fn, zeta = float(np.mean(chain.natural_frequency)), float(np.mean(chain.damping_ratio))
            params += [Parameter("measurement.natural_frequency", fn, tol["natural_frequency"] * fn, "Hz"),
                       Parameter("measurement.damping_ratio", zeta, tol["damping_ratio"] * zeta, "")]
        declared_mount = design_rig.mount_frequency is not None
        self.mount = declared_mount or mount is not None
        if self.mount:                  # declared (with a prior), or found in the residual (without one)
            fm, zm = ((design_rig.mount_frequency, design_rig.mount_damping_ratio) if declared_mount else mount)
            params += [Parameter("measurement.mount_frequency", float(fm), tol["mount_frequency"] * fm, "Hz",
                                 prior=declared_mount),
                       Parameter("measurement.mount_damping_ratio", float(zm), tol["mount_damping_ratio"] * zm, "",
                                 prior=declared_mount)]
        params.append(Parameter("drive.delay", float(design_rig.path.delay), 1.0 / sample_rate, "s", prior=False))
        # a zero tolerance says the value is known: a spread of a billionth holds it at the design
        params = [dataclasses.replace(p, sigma=max(p.sigma, 1e-9 * max(abs(p.design), 1e-3))) if p.sigma <= 0 else p
                  for p in params]
        self.parameters = params
        #: each output-matrix entry's measured channel (its row of ``O``): the only rows of the residual it moves
        self.output_channels = {k: int(p.name.split("[")[1].split(",")[0]) - 1 for k, p in enumerate(params)
                                if p.name.startswith("measurement.output_matrix[")}
        self.p0 = np.array([p.design for p in params])
        self.sigma = np.array([p.sigma for p in params])
        self.prior = np.array([p.prior for p in params])
        self.lower = np.where(self.prior, -BOUND, -np.inf)
        self.upper = np.where(self.prior, BOUND, np.inf)
        for k, p in enumerate(params):  # damping, damping ratios and frequencies stay physical
            if p.name.startswith("measurement.sensitivity[") or (
                    p.name.startswith("measurement.output_matrix[") and p.name.endswith(f"[{p.name[-2]},{p.name[-2]}]")):
                # a sensitivity: its prior pulls, but its bound lies at SENSITIVITY_RANGE, past the prior's, where
                # the data say it lies further off (an acquisition's gains, bent into the mechanics, would bend it)
                reach = max(BOUND, SENSITIVITY_RANGE / p.sigma)
                self.lower[k], self.upper[k] = -reach, reach
            elif p.name == "legs.damping":
                self.lower[k] = max(-BOUND, -p.design / p.sigma)
            elif p.name.endswith("damping_ratio"):
                self.lower[k] = max(self.lower[k], (1e-3 - p.design) / p.sigma)
            elif p.name.endswith("frequency"):
                self.lower[k] = max(self.lower[k], (0.05 * p.design - p.design) / p.sigma)
        self.start = np.zeros(self.p0.size)
        self.start[-1] = (delay - self.p0[-1]) / self.sigma[-1]
        self._machines = {}

    def values(self, z) -> np.ndarray:
        return self.p0 + self.sigma * np.asarray(z, dtype=float)

    def rig(self, z):
        p = self.values(z)
        return self._rig(p, self._machine(p))

    def _machine(self, p):
        """The machine of the parameters ``p``: the same machine for the same mechanical parameters, so that what
        it computes once (:meth:`~microvib.mechanics.model.KeepsDerived.derived`) serves every chain tried on it."""
        key = p[:self.mechanical].tobytes()
        if key in self._machines:
            self._machines[key] = self._machines.pop(key)          # the most recently used last
            return self._machines[key]
        sim = self.design.machine
        joints = p[:36].reshape(12, 3)
        base, top = joints[:6], joints[6:]
        origin = top.mean(axis=0)
        n = 36
        gains = p[n:n + 6]
        n += 6
        mass, com, principal = p[n], p[n + 1:n + 4], p[n + 4:n + 7]
        factor, stiffness, damping = p[n + 7], p[n + 8], p[n + 9]
        largest = int(np.argmax(principal))   # a rigid body's: the largest at most the sum of the others
        principal = principal.copy()
        principal[largest] = min(principal[largest], principal.sum() - principal[largest])
        inertia = self.axes @ np.diag(principal) @ self.axes.T
        changes = {}
        if sim.actuators is None:
            changes["force_gain"] = gains
        else:
            changes["actuators"] = dataclasses.replace(sim.actuators, force_constant=gains)
        machine = sim.replace(base_joints=base, platform_joints=top - origin, platform_origin=origin,
                              platform_mass=mass, platform_com=com, platform_inertia=0.5 * (inertia + inertia.T),
                              upper_mass=sim.upper_mass * factor, lower_mass=sim.lower_mass * factor,
                              stiffness=stiffness, damping=damping, **changes)
        if len(self._machines) >= MACHINES_KEPT:
            self._machines.pop(next(iter(self._machines)))
        self._machines[key] = machine
        return machine

    def _rig(self, p, machine):
        chain = {}
        m = self.mechanical
        if self.sensitivity:
            chain["output_matrix"] = p[m:m + 36].reshape(6, 6)
            m += 36
            if self.design.plate is not None:
                chain["sensitivity_error"] = p[m:m + 8].copy()
                m += 8
        else:
            chain["output_matrix"] = np.diag(p[m:m + 6])
            m += 6
        if self.resonance:
            chain["natural_frequency"], chain["damping_ratio"] = p[m], p[m + 1]
            m += 2
        if self.mount:
            chain["mount_frequency"], chain["mount_damping_ratio"] = float(p[m]), float(p[m + 1])
        return dataclasses.replace(self.design, machine=machine, path=DrivePath(self.hold, float(p[-1])), **chain)
