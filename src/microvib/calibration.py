"""Calibration: fit a model's parameters to a machine's identified frequency response.

The data are an identified response ``H_m(f)`` from the drive to the
measured wrench (:mod:`microvib.identification`) and each element's
standard error ``s(f)``. The model of it is the rig's small-motion response
(:meth:`microvib.rig.VirtualRig.response`): the DAC's hold, the legs' gains,
the machine's ``drive_response`` (eqs. 43, 48, 68) and the measuring chain.
The parameters ``p`` are the machine's and the chain's that a real one
differs in from its design:

* the twelve joints, each ``[x, y, z]`` in ``{B}`` (the platform frame sits
  at the centre of the platform joints, as in a model file);
* each leg's actual over commanded force (``force_gain``), or with
  ``[actuators]`` each coil's force constant;
* the platform's mass, centroid and principal inertias, the legs' mass (one
  factor for both parts of all six), the legs' stiffness and damping;
* with a declared measuring chain, each channel's sensitivity and, where it
  declares a sensor resonance, the resonance's frequency and damping ratio.

They are found by regularised least squares (a maximum a posteriori fit):
with ``z = (p - p_0) / sigma`` the parameters in units of their prior
spread about the design (the tolerance of a machine as built),

    minimise  sum |(H(p, f) - H_m(f)) / s(f)|^2  +  |z|^2,   |z_k| <= BOUND,

by ``scipy.optimize.least_squares`` (trust-region reflective). The standard
error ``s`` has a floor of :data:`MODEL_FLOOR` of the row's largest entry, for
what the small-motion model and the H1 estimator cannot reproduce (leakage,
the images of the hold). The uncertainty of each parameter is the posterior
covariance ``(J^T J)^-1`` at the optimum, scaled by the reduced chi-square
where that is above one (the data are then less well fitted than their
noise says, and the uncertainties grow accordingly). Directions of ``z`` in
which the data give less information than the prior (eigenvalues of the
data's ``J_d^T J_d`` below one) are combinations of parameters that the
measurement cannot tell apart: their fitted values stay near the design's.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from .errors import MicrovibError
from .errors import ModelError
from .model import Simulator
from .modes import normal_modes

#: Fitted parameters stay within this many prior standard deviations of the design.
BOUND = 4.0
#: The standard error's floor, relative to the largest entry of the row (model and estimator bias).
MODEL_FLOOR = 2e-3
#: Without a band, lines below this many times the design's highest suspension mode are left out.
MODE_MARGIN = 3.0
#: Lines whose smallest multiple coherence is below this are left out of the fit.
MIN_COHERENCE = 0.5

#: Prior standard deviations used where a tolerance file does not give one (same keys and units as
#: :data:`microvib.config.TOLERANCE_KEYS`, plus ``platform_com`` [m] and the chain's resonance).
DEFAULT_PRIORS = {
    "joint_position": 0.5e-3, "platform_mass": 0.05, "platform_inertia": 0.05, "leg_mass": 0.05,
    "stiffness": 0.10, "damping": 5.0, "force_gain": 0.03, "sensitivity": 0.01, "platform_com": 2e-3,
    "natural_frequency": 0.10, "damping_ratio": 0.5,
}


@dataclass(frozen=True)
class Parameter:
    """One fitted parameter: its name as the model file says it, design value, prior spread and unit."""

    name: str
    design: float
    sigma: float
    unit: str


@dataclass(frozen=True)
class Calibration:
    """A fit's result.

    Attributes
    ----------
    rig : VirtualRig
        The calibrated machine (``rig.machine``) and measuring chain, noise and seed as the design's.
    parameters : list of Parameter
    fitted, uncertainty : ndarray (p,)
        Each parameter's fitted value and one standard deviation, units of :attr:`Parameter.unit`.
    misfit_design_pct, misfit_pct : float
        RMS of ``|H - H_m|`` over the fitted lines, relative to the RMS of ``|H_m|``, before and after.
    reduced_chi_square : float
        The data's weighted sum of squares per degree of freedom at the optimum.
    indistinguishable : list of (float, list of (str, float))
        Combinations the data cannot tell apart: the information the data give on each (relative to the
        prior's, < 1) and its largest components (parameter name, coefficient of the unit direction in ``z``).
    lines : int
        Frequency lines fitted.
    band_hz : (float, float)
    evaluations : int
    """

    rig: object
    parameters: list
    fitted: np.ndarray
    uncertainty: np.ndarray
    misfit_design_pct: float
    misfit_pct: float
    reduced_chi_square: float
    indistinguishable: list
    lines: int
    band_hz: tuple
    evaluations: int

    @property
    def model(self) -> Simulator:
        return self.rig.machine

    def table(self) -> str:
        """Each parameter's design, fitted value, change and uncertainty, one line each."""
        rows = [f"{'parameter':<28}{'design':>14}{'fitted':>14}{'change':>12}{'+-':>11}  unit"]
        for p, value, sd in zip(self.parameters, self.fitted, self.uncertainty):
            rows.append(f"{p.name:<28}{p.design:>14.6g}{value:>14.6g}{value - p.design:>12.3g}{sd:>11.2g}  {p.unit}")
        return "\n".join(rows)

    def measurement_table(self, declared: dict) -> dict:
        """The declared ``[measurement]`` table with the fitted sensitivities and resonance in it (a calibrated
        rig file's)."""
        table, rig = dict(declared), self.rig
        if any(p.name.startswith("measurement.sensitivity") for p in self.parameters):
            table["sensitivity"] = np.broadcast_to(rig.sensitivity_error, (rig.channels,)).tolist()
        if rig.natural_frequency is not None:
            table["natural_frequency"] = float(np.mean(rig.natural_frequency))
            table["damping_ratio"] = float(np.mean(rig.damping_ratio))
        return table

    def summary(self) -> dict:
        """The result as JSON-ready values (a calibrated model's sidecar)."""
        return {"parameters": [{"name": p.name, "unit": p.unit, "design": p.design, "fitted": float(v),
                                "change": float(v - p.design), "uncertainty": float(s), "prior_sigma": p.sigma}
                               for p, v, s in zip(self.parameters, self.fitted, self.uncertainty)],
                "misfit_design_pct": self.misfit_design_pct, "misfit_pct": self.misfit_pct,
                "reduced_chi_square": self.reduced_chi_square, "lines": self.lines, "band_hz": list(self.band_hz),
                "evaluations": self.evaluations,
                "indistinguishable": [{"information": float(info), "combination": [[n, float(c)] for n, c in combo]}
                                      for info, combo in self.indistinguishable]}


class _Parametrisation:
    """Maps ``z`` (prior units about the design) to a rig, and names each entry."""

    def __init__(self, design_rig, priors: dict):
        self.design = design_rig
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
        if self.sensitivity:            # a declared measuring chain: its channels' sensitivities
            params += [Parameter(f"measurement.sensitivity[{c + 1}]", float(chain.sensitivity_error[c]),
                                 tol["sensitivity"], "") for c in range(design_rig.channels)]
        self.resonance = chain.natural_frequency is not None
        if self.resonance:              # one resonance for all channels (the sensors are alike)
            fn, zeta = float(np.mean(chain.natural_frequency)), float(np.mean(chain.damping_ratio))
            params += [Parameter("measurement.natural_frequency", fn, tol["natural_frequency"] * fn, "Hz"),
                       Parameter("measurement.damping_ratio", zeta, tol["damping_ratio"] * zeta, "")]
        self.parameters = params
        self.p0 = np.array([p.design for p in params])
        self.sigma = np.array([p.sigma for p in params])
        self.lower = np.full(self.p0.size, -BOUND)
        self.upper = np.full(self.p0.size, BOUND)
        for k, p in enumerate(params):  # damping, a damping ratio and masses stay physical
            if p.name == "legs.damping":
                self.lower[k] = max(-BOUND, -p.design / p.sigma)
            elif p.name == "measurement.damping_ratio":
                self.lower[k] = max(-BOUND, (1e-3 - p.design) / p.sigma)

    def values(self, z) -> np.ndarray:
        return self.p0 + self.sigma * np.asarray(z, dtype=float)

    def rig(self, z):
        p = self.values(z)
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
        chain = {}
        m = self.mechanical
        if self.sensitivity:
            chain["sensitivity_error"] = p[m:m + self.design.channels]
            m += self.design.channels
        if self.resonance:
            chain["natural_frequency"], chain["damping_ratio"] = p[m], p[m + 1]
        return dataclasses.replace(self.design, machine=machine, **chain)


def calibrate(design_rig, frf, *, sample_rate: float, band: tuple[float, float] | None = None,
              excited: tuple[float, float] | None = None, priors: dict | None = None,
              progress=None) -> Calibration:
    """Fit ``design_rig`` (a :class:`~microvib.rig.VirtualRig`: the design and its measuring chain as declared)
    to an identified response.

    Parameters
    ----------
    design_rig : VirtualRig
        The design machine and chain; noise, seed and latency are kept as they are.
    frf : FrequencyResponse or dict
        ``frequency_hz``, ``H``, ``coherence``, ``standard_error`` (:func:`~microvib.identification.estimate_frf`).
    sample_rate : float
        The drive's and measurement's sample rate [Hz].
    band : (float, float), optional
        Lines fitted [Hz]; when omitted, every line above :data:`MODE_MARGIN` times the design's highest
        suspension mode. Only lines with coherence at least :data:`MIN_COHERENCE` are fitted.
    excited : (float, float), optional
        The band the excitation covered [Hz]: lines outside it, or within two lines of its edges (where the
        estimator's windowed blocks leak across the edge and bias H1 by up to 100 %), are left out.
    priors : dict, optional
        Prior spreads by tolerance key (:data:`DEFAULT_PRIORS`).
    progress : callable, optional
        ``progress(evaluations)`` now and then.
    """
    arrays = frf.as_arrays() if hasattr(frf, "as_arrays") else frf
    f = np.asarray(arrays["frequency_hz"], dtype=float)
    H = np.asarray(arrays["H"])
    coherence = np.asarray(arrays["coherence"])
    se = np.asarray(arrays["standard_error"])
    keep = np.all(np.isfinite(H), axis=(1, 2)) & (np.min(coherence, axis=1) >= MIN_COHERENCE) & (f > 0)
    if band is None:            # near the lightly damped suspension modes a block's leakage biases H1: above them
        highest = float(np.max(normal_modes(design_rig.machine).frequencies_hz))
        band = (MODE_MARGIN * highest, np.inf)
    keep &= (f >= band[0]) & (f <= band[1])
    if excited is not None:
        line = float(np.median(np.diff(f))) if f.size > 1 else 0.0
        keep &= (f >= excited[0] + 2 * line) & (f <= excited[1] - 2 * line)
    if np.count_nonzero(keep) < 3:
        raise MicrovibError("the identified response has fewer than 3 coherent lines in the band: identify over a "
                            "longer, stronger excitation")
    f, H, se = f[keep], H[keep], se[keep]
    row = np.abs(H).max(axis=2, keepdims=True)
    weight = 1.0 / np.sqrt(se**2 + (MODEL_FLOOR * row) ** 2)
    shape = _Parametrisation(design_rig, priors or {})
    calls = [0]

    def data_residual(z):
        calls[0] += 1
        if progress is not None and calls[0] % 20 == 0:
            progress(calls[0])
        try:
            model = shape.rig(z).response(f, sample_rate)
        except ModelError:      # a trial step outside what is a machine: a large residual, not a crash
            return np.full(2 * H.size, 1e6)
        r = ((model - H) * weight).ravel()
        return np.concatenate([r.real, r.imag])

    def residual(z):
        return np.concatenate([data_residual(z), z])

    z0 = np.clip(np.zeros(shape.p0.size), shape.lower + 0.05, shape.upper - 0.05)   # inside: trf's steps at a
    #                                                                           bound shrink to nothing
    solution = least_squares(residual, z0, bounds=(shape.lower, shape.upper), x_scale=1.0, diff_step=1e-4,
                             xtol=1e-10, ftol=1e-10, max_nfev=60)
    z = solution.x
    J = solution.jac
    n_data = 2 * H.size
    J_data = J[:n_data]
    chi2 = float(np.sum(data_residual(z) ** 2))
    reduced = chi2 / max(n_data - z.size, 1)
    information = J.T @ J
    covariance = np.linalg.pinv(information) * max(1.0, reduced)
    uncertainty = shape.sigma * np.sqrt(np.clip(np.diag(covariance), 0, None))
    eigenvalues, vectors = np.linalg.eigh(J_data.T @ J_data)
    names = [p.name for p in shape.parameters]
    weak = []
    for value, vector in zip(eigenvalues, vectors.T):
        if value >= 1.0:
            break
        order = np.argsort(-np.abs(vector))[:4]
        weak.append((float(value), [(names[k], float(vector[k])) for k in order if abs(vector[k]) > 0.2]))
    fitted_rig = shape.rig(z)

    def misfit(rig) -> float:
        return float(100 * np.sqrt(np.mean(np.abs(rig.response(f, sample_rate) - H) ** 2) / np.mean(np.abs(H) ** 2)))

    return Calibration(fitted_rig, shape.parameters, shape.values(z), uncertainty, misfit(design_rig),
                       misfit(fitted_rig), reduced, weak, int(f.size), (float(f[0]), float(f[-1])), calls[0])
