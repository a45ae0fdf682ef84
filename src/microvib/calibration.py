"""Calibration: fit a model's parameters, its drive path and its chain to what a machine measured.

The data
--------
* an identified response ``H_m(f)`` from the drive to the measured wrench
  (:mod:`microvib.identification`) with each element's standard error
  ``s(f)``, on the lines above :data:`MODE_MARGIN` times the design's highest
  suspension mode (below, its blocks smear the modes);
* optionally played records: each one's low band in time
  (:class:`~microvib.records.LowBandRecord`, the suspension modes from the
  record's own transient) and tone plays' phasors
  (:class:`~microvib.records.TonePhasors`).

The model of it is the rig's small-motion response
(:meth:`microvib.rig.VirtualRig.response`): the drive path's hold and delay
(:mod:`microvib.drive_path`), the legs' gains, the machine's
``drive_response`` (eqs. 43, 48, 68) and the measuring chain. The
parameters ``p``:

* the twelve joints, each ``[x, y, z]`` in ``{B}``;
* each leg's actual over commanded force (``force_gain``), or with
  ``[actuators]`` each coil's force constant;
* the platform's mass, centroid and principal inertias, the legs' mass (one
  factor for both parts of all six), the legs' stiffness and damping;
* with a declared measuring chain, the matrix that the acquisition makes of
  the wrench (its channels' sensitivities and cross talk, as they add up at
  the wrench: ``y = O w``, 36 entries about the identity) and, where it
  declares a sensor resonance or a mount resonance, their frequency and
  damping ratio;
* the drive path's delay, a nuisance parameter without a prior (no machine
  tolerance says where it is), and its hold, chosen between ``"zoh"`` and
  ``"none"`` by the misfit.

A delay of tens of samples is far outside a local fit's reach (a phase of
``2 pi f tau`` that wraps many times over the band). It is found first by a
coarse search (:func:`coarse_delay`): the delay that best aligns the
measured response with the design's, line by line, found on a grid of
steps below a tenth of the highest line's period.

The fit is regularised least squares (a maximum a posteriori fit): with
``z = (p - p_0) / sigma`` the parameters in units of their prior spread about
the design (the tolerance of a machine as built),

    minimise  sum |(H(p, f) - H_m(f)) / s(f)|^2  +  sum_records |r|^2  +  |z|^2,   |z_k| <= BOUND,

by ``scipy.optimize.least_squares`` (trust-region reflective). The standard
error ``s`` has a floor of :data:`MODEL_FLOOR` of the row's largest entry and
a record's noise one of :data:`RECORD_FLOOR` of its channel's RMS, for what
the small-motion model and the estimator cannot reproduce (leakage, images
of the hold, the motion's own nonlinearity). The uncertainty of each
parameter is the posterior covariance ``(J^T J)^-1``, scaled by the reduced
chi-square where that is above one. Directions of ``z`` in which the data
give less information than the prior (eigenvalues of the data's ``J_d^T
J_d`` below one) are combinations the measurement cannot tell apart.

Trust
-----
A fit that absorbs into the mechanics what it does not model shows it in
two ways: a reduced chi-square far above one, and parameters pushed against
their bounds though the machine is within its tolerances. A calibration is
*credible* when its reduced chi-square is at most
:data:`MAX_REDUCED_CHI_SQUARE` and no parameter with a prior ends on its
bound; parameters beyond :data:`SUSPECT_SIGMA` prior spreads are named.
What the residual ``H_m / H`` shows beyond that (a resonance, a delay, a
gain trend the model lacks) is named by :func:`residual_structure`; a
resonance is then fitted as a mount resonance where the chain declares
none, and kept where it explains the data.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from .drive_path import HOLDS, DrivePath
from .errors import MicrovibError, ModelError
from .model import Simulator
from .modes import normal_modes

#: Fitted parameters stay within this many prior standard deviations of the design.
BOUND = 4.0
#: Parameters at or beyond this many prior standard deviations are named as suspect.
SUSPECT_SIGMA = 3.0
#: A credible fit's reduced chi-square is at most this.
MAX_REDUCED_CHI_SQUARE = 10.0
#: The standard error's floor, relative to the largest entry of the row (model and estimator bias).
MODEL_FLOOR = 2e-3
#: A record's noise floor, relative to its channel's RMS (the small-motion model's own error on a record).
RECORD_FLOOR = 2e-3
#: Without a band, lines below this many times the design's highest suspension mode are left out.
MODE_MARGIN = 3.0
#: Lines whose smallest multiple coherence is below this are left out of the fit.
MIN_COHERENCE = 0.5
#: Another hold than the design's is chosen only when its chi-square is below the design's over this.
HOLD_MARGIN = 1.02
#: The coarse delay search covers +- this [s] (and at most 0.45 over the line spacing).
MAX_COARSE_DELAY = 0.05

#: Prior standard deviations used where a tolerance file does not give one (same keys and units as
#: :data:`microvib.config.TOLERANCE_KEYS`, plus ``platform_com`` [m] and the chain's resonances, relative).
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


@dataclass(frozen=True)
class Calibration:
    """A fit's result.

    Attributes
    ----------
    rig : VirtualRig
        The calibrated machine (``rig.machine``), drive path (``rig.path``) and measuring chain; noise and
        seed as the design's.
    parameters : list of Parameter
    fitted, uncertainty : ndarray (p,)
        Each parameter's fitted value and one standard deviation, units of :attr:`Parameter.unit`.
    misfit_design_pct, misfit_pct : float
        RMS of ``|H - H_m|`` over the fitted lines, relative to the RMS of ``|H_m|``, before (the design, its
        declared path) and after.
    reduced_chi_square : float
        The data's weighted sum of squares per degree of freedom at the optimum.
    indistinguishable : list of (float, list of (str, float))
        Combinations the data cannot tell apart: the information the data give on each (relative to the
        prior's, < 1) and its largest components (parameter name, coefficient of the unit direction in ``z``).
    lines : int
        Frequency lines fitted.
    band_hz : (float, float)
    evaluations : int
    hold_chi_square : dict
        The reduced chi-square each hold tried reached (the lower chose the path's hold).
    findings : list of str
        What the residual shows that the model lacks, and what was done about it.
    suspect : list of str
        Parameters at or beyond :data:`SUSPECT_SIGMA` prior spreads of the design.
    on_bound : list of str
        Parameters held at their bound (:data:`BOUND` spreads).
    credible : bool
    reasons : list of str
        Why not, when not credible.
    record_samples : int
        Samples of played records in the fit.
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
    hold_chi_square: dict = field(default_factory=dict)
    findings: list = field(default_factory=list)
    suspect: list = field(default_factory=list)
    on_bound: list = field(default_factory=list)
    credible: bool = True
    reasons: list = field(default_factory=list)
    record_samples: int = 0
    _shape: object = field(default=None, repr=False, compare=False)
    _z: np.ndarray = field(default=None, repr=False, compare=False)
    _covariance: np.ndarray = field(default=None, repr=False, compare=False)

    @property
    def model(self) -> Simulator:
        return self.rig.machine

    @property
    def path(self) -> DrivePath:
        return self.rig.path

    def table(self) -> str:
        """Each parameter's design, fitted value, change, uncertainty and distance from the design in prior
        spreads, one line each; suspect ones marked."""
        rows = [f"{'parameter':<30}{'design':>14}{'fitted':>14}{'change':>12}{'+-':>11}{'sigmas':>8}  unit"]
        for p, value, sd in zip(self.parameters, self.fitted, self.uncertainty):
            sigmas = f"{(value - p.design) / p.sigma:8.2f}" if p.prior else f"{'-':>8}"
            mark = "  <- on its bound" if p.name in self.on_bound else ("  <- suspect" if p.name in self.suspect
                                                                       else "")
            rows.append(f"{p.name:<30}{p.design:>14.6g}{value:>14.6g}{value - p.design:>12.3g}{sd:>11.2g}"
                        f"{sigmas}  {p.unit}{mark}")
        return "\n".join(rows)

    def verdict(self) -> str:
        """One paragraph: the fit's chi-square, its path, what it found, and whether it can be trusted."""
        text = [f"reduced chi-square {self.reduced_chi_square:.3g} (credible up to {MAX_REDUCED_CHI_SQUARE:g}); "
                f"drive path: {self.path.describe()}"
                + (" (" + ", ".join(f"{h}: chi-square {c:.3g}" for h, c in self.hold_chi_square.items()) + ")"
                   if len(self.hold_chi_square) > 1 else "")]
        if self.suspect:
            text.append(f"{len(self.suspect)} parameters at or beyond {SUSPECT_SIGMA:g} prior spreads: "
                        + ", ".join(self.suspect[:8]) + (" ..." if len(self.suspect) > 8 else ""))
        text += self.findings
        text.append("the calibration is credible" if self.credible else
                    "the calibration is NOT credible: " + "; ".join(self.reasons))
        return "\n".join(text)

    def measurement_table(self, declared: dict) -> dict:
        """The declared ``[measurement]`` table with the fitted sensitivities and resonances in it (a calibrated
        rig file's)."""
        table, rig = dict(declared), self.rig
        if any(p.name.startswith("measurement.output_matrix") for p in self.parameters):
            table["output_matrix"] = rig._output.tolist()
        if rig.natural_frequency is not None:
            table["natural_frequency"] = float(np.mean(rig.natural_frequency))
            table["damping_ratio"] = float(np.mean(rig.damping_ratio))
        if rig.mount_frequency is not None:
            table["mount_frequency"] = float(rig.mount_frequency)
            table["mount_damping_ratio"] = float(rig.mount_damping_ratio)
        return table

    def response_spread(self, frequencies, sample_rate: float, draws: int = 24, seed: int = 0) -> np.ndarray:
        """How far the machine's response may lie from the calibrated one, relative, per frequency (f,).

        The largest ``||H_draw - H|| / ||H||`` (spectral norms) over ``draws`` parameter sets drawn from the
        posterior (a Gaussian of the fit's covariance about the optimum, seeded): the relative error of the
        model's response that the data allow.
        """
        f = np.atleast_1d(np.asarray(frequencies, dtype=float))
        H = self.rig.response(f, sample_rate)
        if self._shape is None or self._covariance is None:
            return np.zeros(f.size)
        rng = np.random.default_rng(seed)
        try:
            factor = np.linalg.cholesky(self._covariance + 1e-12 * np.eye(self._z.size))
        except np.linalg.LinAlgError:
            w, V = np.linalg.eigh(self._covariance)
            factor = V * np.sqrt(np.clip(w, 0, None))
        norm = np.linalg.norm(H, ord=2, axis=(1, 2))
        worst = np.zeros(f.size)
        for _ in range(draws):
            z = self._z + factor @ rng.standard_normal(self._z.size)
            try:
                drawn = self._shape.rig(z).response(f, sample_rate)
            except ModelError:
                continue
            worst = np.maximum(worst, np.linalg.norm(drawn - H, ord=2, axis=(1, 2)) / norm)
        return worst

    def summary(self) -> dict:
        """The result as JSON-ready values (a calibrated model's sidecar)."""
        return {"parameters": [{"name": p.name, "unit": p.unit, "design": p.design, "fitted": float(v),
                                "change": float(v - p.design), "uncertainty": float(s),
                                "prior_sigma": p.sigma if p.prior else None,
                                "sigmas_from_design": float((v - p.design) / p.sigma) if p.prior else None}
                               for p, v, s in zip(self.parameters, self.fitted, self.uncertainty)],
                "misfit_design_pct": self.misfit_design_pct, "misfit_pct": self.misfit_pct,
                "reduced_chi_square": self.reduced_chi_square, "lines": self.lines, "band_hz": list(self.band_hz),
                "record_samples": self.record_samples, "evaluations": self.evaluations,
                "path": {"hold": self.path.hold, "delay_s": self.path.delay},
                "hold_chi_square": dict(self.hold_chi_square), "findings": list(self.findings),
                "suspect": list(self.suspect), "on_bound": list(self.on_bound), "credible": self.credible,
                "reasons": list(self.reasons),
                "indistinguishable": [{"information": float(info), "combination": [[n, float(c)] for n, c in combo]}
                                      for info, combo in self.indistinguishable]}


class _Parametrisation:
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
        self.p0 = np.array([p.design for p in params])
        self.sigma = np.array([p.sigma for p in params])
        self.prior = np.array([p.prior for p in params])
        self.lower = np.where(self.prior, -BOUND, -np.inf)
        self.upper = np.where(self.prior, BOUND, np.inf)
        for k, p in enumerate(params):  # damping, damping ratios and frequencies stay physical
            if p.name == "legs.damping":
                self.lower[k] = max(-BOUND, -p.design / p.sigma)
            elif p.name.endswith("damping_ratio"):
                self.lower[k] = max(self.lower[k], (1e-3 - p.design) / p.sigma)
            elif p.name.endswith("frequency"):
                self.lower[k] = max(self.lower[k], (0.05 * p.design - p.design) / p.sigma)
        self.start = np.zeros(self.p0.size)
        self.start[-1] = (delay - self.p0[-1]) / self.sigma[-1]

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
            chain["output_matrix"] = p[m:m + 36].reshape(6, 6)
            m += 36
        if self.resonance:
            chain["natural_frequency"], chain["damping_ratio"] = p[m], p[m + 1]
            m += 2
        if self.mount:
            chain["mount_frequency"], chain["mount_damping_ratio"] = float(p[m]), float(p[m + 1])
        return dataclasses.replace(self.design, machine=machine, path=DrivePath(self.hold, float(p[-1])), **chain)


def _selected_lines(design_rig, frf, band, excited):
    """The identified response's lines the fit uses: finite, coherent, in the band and the excited band."""
    arrays = frf.as_arrays() if hasattr(frf, "as_arrays") else frf
    f = np.asarray(arrays["frequency_hz"], dtype=float)
    H = np.asarray(arrays["H"])
    coherence = np.asarray(arrays["coherence"])
    se = np.asarray(arrays["standard_error"])
    keep = np.all(np.isfinite(H), axis=(1, 2)) & (np.min(coherence, axis=1) >= MIN_COHERENCE) & (f > 0)
    keep &= np.all(np.isfinite(se), axis=(1, 2))
    if band is None:            # near the lightly damped suspension modes a block's leakage biases H1: above them
        highest = float(np.max(normal_modes(design_rig.machine).frequencies_hz))
        band = (MODE_MARGIN * highest, np.inf)
    keep &= (f >= band[0]) & (f <= band[1])
    if excited is not None:
        line = float(np.median(np.diff(f))) if f.size > 1 else 0.0
        keep &= (f >= excited[0] + 2 * line) & (f <= excited[1] - 2 * line)
    return f[keep], H[keep], se[keep]


def coarse_delay(f, H_measured, H_model, weight, max_delay: float = MAX_COARSE_DELAY) -> float:
    """The delay [s] that best aligns a measured response with a model's, line by line.

    Per line the complex ratio ``r(f)`` of the measured to the model (least squares over the 36 elements,
    weighted); the delay maximises ``|sum_f c(f) r(f) exp(i 2 pi f tau)|`` (``c`` the line's weight), a
    search over a grid of steps of a tenth of the highest line's period within ``+-max_delay`` (and 0.45
    over the line spacing, past which the lines alias), refined by a parabola through the best three.
    """
    w2 = weight**2
    num = np.sum(np.conj(H_model) * H_measured * w2, axis=(1, 2))
    den = np.sum(np.abs(H_model) ** 2 * w2, axis=(1, 2))
    good = den > 0
    f, r, c = f[good], num[good] / den[good], den[good]
    if f.size < 2:
        return 0.0
    spacing = float(np.min(np.diff(np.sort(f)))) if f.size > 1 else 1.0
    reach = min(max_delay, 0.45 / max(spacing, 1e-9))
    step = 0.1 / float(np.max(f))
    grid = np.arange(-reach, reach + step, step)
    score = np.abs(np.exp(2j * np.pi * np.outer(grid, f)) @ (c * r))
    k = int(np.argmax(score))
    if 0 < k < grid.size - 1:
        a, b, d = score[k - 1], score[k], score[k + 1]
        denom = a - 2 * b + d
        if denom < 0:
            return float(grid[k] + 0.5 * step * (a - d) / denom)
    return float(grid[k])


def residual_structure(f, H_measured, H_model, weight) -> dict:
    """What the residual ``H_m / H`` shows that the model lacks: a resonance, a delay, a gain trend.

    The per-line ratio ``r(f)`` (as :func:`coarse_delay`'s) should be 1 within the noise. It is tested for
    a second-order transmission ``g w_m^2 / (w_m^2 - w^2 + 2 i zeta w_m w)`` (a mount or sensor resonance,
    searched over frequency and damping ratio), a linear phase (a delay) and a linear trend of ``|r|``;
    each is reported where it explains most of the residual beyond the noise.

    Returns
    -------
    dict
        ``resonance``: (frequency [Hz], damping ratio) or None; ``delay_s``; ``gain_trend`` (relative
        change of ``|r|`` over the band); ``noise`` (the ratio's scatter from line to line); ``messages``.
    """
    w2 = weight**2
    num = np.sum(np.conj(H_model) * H_measured * w2, axis=(1, 2))
    den = np.sum(np.abs(H_model) ** 2 * w2, axis=(1, 2))
    r = num / den
    out = {"resonance": None, "delay_s": 0.0, "gain_trend": 0.0, "noise": 0.0, "messages": []}
    if f.size < 8:
        return out
    noise = float(np.median(np.abs(np.diff(r)))) / np.sqrt(2) + 1e-12    # line-to-line scatter
    out["noise"] = noise
    deviation = r - np.mean(r)
    excess = float(np.sqrt(np.mean(np.abs(r - 1) ** 2)))
    if excess < 4 * noise:
        return out
    # a resonance: the best second-order transmission (with a complex gain) over a grid
    best = None
    base = float(np.sum(np.abs(deviation) ** 2))
    for fm in np.geomspace(max(f.min() * 0.5, 1.0), f.max() * 2.0, 80):
        for zeta in (0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.4):
            w, wm = 2 * np.pi * f, 2 * np.pi * fm
            T = wm**2 / (wm**2 - w**2 + 2j * zeta * wm * w)
            design = np.stack([T, np.ones_like(T)], axis=1)
            coef, *_ = np.linalg.lstsq(design, r, rcond=None)
            left = float(np.sum(np.abs(r - design @ coef) ** 2))
            if best is None or left < best[0]:
                best = (left, fm, zeta, coef)
    left, fm, zeta, coef = best
    if left < 0.2 * base and abs(coef[0]) > 0.2 * abs(coef[1] + coef[0]) and f.min() <= fm * 1.2 \
            and fm <= f.max() * 1.5:
        out["resonance"] = (float(fm), float(zeta))
        out["messages"].append(f"the residual shows a resonance near {fm:.4g} Hz (damping ratio ~{zeta:g}) that the "
                               "model lacks: a mount or transducer resonance; declare it in [measurement] "
                               "(mount_frequency, mount_damping_ratio)")
    slope = np.polyfit(f, np.unwrap(np.angle(r)), 1)[0]
    delay = -slope / (2 * np.pi)
    if abs(slope) * float(np.ptp(f)) > max(10 * noise, 0.01):
        out["delay_s"] = float(delay)
        out["messages"].append(f"the residual's phase falls linearly: a delay of {1e3 * delay:.3g} ms the model "
                               "lacks")
    trend = np.polyfit(f, np.abs(r), 1)[0] * float(np.ptp(f))
    if abs(trend) > max(10 * noise, 0.01) and out["resonance"] is None:
        out["gain_trend"] = float(trend)
        out["messages"].append(f"the residual's magnitude changes by {100 * trend:+.3g} % over "
                               f"{f.min():.4g}-{f.max():.4g} Hz: a gain trend the model lacks (a filter in the "
                               "drive or the acquisition?)")
    return out


def calibrate(design_rig, frf=None, *, sample_rate: float, band: tuple[float, float] | None = None,
              excited: tuple[float, float] | None = None, priors: dict | None = None, progress=None,
              records=(), phasors=(), holds=None, fit_path: bool = True, max_iterations: int = 60,
              warm_start=None) -> Calibration:
    """Fit ``design_rig`` (a :class:`~microvib.rig.VirtualRig`: the design, its path and its chain as declared)
    to what the machine measured.

    Parameters
    ----------
    design_rig : VirtualRig
        The design machine, path and chain; noise, seed and latency are kept as they are.
    frf : FrequencyResponse or dict, optional
        ``frequency_hz``, ``H``, ``coherence``, ``standard_error`` (:func:`~microvib.identification.estimate_frf`).
    sample_rate : float
        The drive's and measurement's sample rate [Hz].
    band : (float, float), optional
        Lines of ``frf`` fitted [Hz]; when omitted, every line above :data:`MODE_MARGIN` times the design's
        highest suspension mode. Only lines with coherence at least :data:`MIN_COHERENCE` are fitted.
    excited : (float, float), optional
        The band the excitation covered [Hz]: lines outside it, or within two lines of its edges (where the
        estimator's windowed blocks leak across the edge and bias H1 by up to 100 %), are left out.
    priors : dict, optional
        Prior spreads by tolerance key (:data:`DEFAULT_PRIORS`).
    progress : callable, optional
        ``progress(evaluations)`` now and then.
    records : sequence of LowBandRecord
        Played records' low bands (:func:`~microvib.records.low_band_record`).
    phasors : sequence of TonePhasors
        Tone plays (:func:`~microvib.records.tone_phasors`).
    holds : sequence of str, optional
        The holds to try (:data:`~microvib.drive_path.HOLDS`); the design's own when ``fit_path`` is False.
    fit_path : bool
        Fit the delay (from a coarse search) and choose the hold; False keeps the design's path.
    max_iterations : int
        Function evaluations of the final fit, at most (the Jacobian's are not counted).
    warm_start : Calibration, optional
        An earlier fit of the same design to start from (its path, resonances and parameters).
    """
    if frf is None and not records and not phasors:
        raise MicrovibError("nothing to calibrate to: give an identified response or played records")
    if frf is not None:
        f, H, se = _selected_lines(design_rig, frf, band, excited)
        if f.size < 3 and not records and not phasors:
            raise MicrovibError("the identified response has fewer than 3 coherent lines in the band: identify "
                                "over a longer, stronger excitation")
    else:
        f, H, se = np.zeros(0), np.zeros((0, 6, 6), complex), np.zeros((0, 6, 6))
    row = np.abs(H).max(axis=2, keepdims=True) if f.size else np.zeros((0, 6, 1))
    weight = 1.0 / np.sqrt(se**2 + (MODEL_FLOOR * row) ** 2)
    records, phasors = list(records), list(phasors)
    floors = [np.sqrt(rec.sigma**2 + (RECORD_FLOOR * np.sqrt(np.mean(rec.measured**2, axis=0))) ** 2)
              for rec in records]
    records = [dataclasses.replace(rec, sigma=s) for rec, s in zip(records, floors)]
    calls = [0]

    def data_residual(shape, z, with_records=True):
        calls[0] += 1
        if progress is not None and calls[0] % 20 == 0:
            progress(calls[0])
        try:
            rig = shape.rig(z)
            parts = []
            if f.size:
                r = ((rig.response(f, sample_rate) - H) * weight).ravel()
                parts += [r.real, r.imag]
            if with_records or not f.size:
                parts += [rec.residual(rig) for rec in records] + [ph.residual(rig) for ph in phasors]
            out = np.concatenate(parts)
        except ModelError:      # a trial step outside what is a machine: a large residual, not a crash
            return None
        return out if np.all(np.isfinite(out)) else None

    n_records = sum(rec.measured.size for rec in records) + sum(2 * ph.measured.size for ph in phasors)
    n_frf = 2 * H.size

    def size(with_records):
        return n_frf + (n_records if with_records or not f.size else 0)

    def fit(shape, z0, iterations, with_records=True):
        n = size(with_records)

        def residual(z):
            data = data_residual(shape, z, with_records)
            if data is None:
                data = np.full(n, 1e6)
            return np.concatenate([data, z[shape.prior]])
        z0 = np.clip(z0, shape.lower + 0.05, shape.upper - 0.05)   # inside: trf's steps at a bound shrink to nothing
        return least_squares(residual, z0, bounds=(shape.lower, shape.upper), x_scale=1.0, diff_step=1e-4,
                             xtol=1e-10, ftol=1e-10, max_nfev=iterations)

    def chi_square(shape, z, with_records=True):
        data = data_residual(shape, z, with_records)
        return np.inf if data is None else float(np.sum(data**2)) / max(size(with_records) - z.size, 1)

    priors = priors or {}
    design_path = design_rig.path
    if warm_start is not None:
        holds = [warm_start.path.hold] if holds is None else holds
    elif holds is None:
        holds = list(HOLDS) if fit_path else [design_path.hold]
    mount = None
    if warm_start is not None and warm_start._shape is not None and warm_start._shape.mount \
            and design_rig.mount_frequency is None:
        mount = (warm_start.rig.mount_frequency, warm_start.rig.mount_damping_ratio)

    def shape_for(hold, mount=None, delay=None):
        if delay is None:
            delay = design_path.delay
            if warm_start is not None:
                delay = warm_start.path.delay
            elif fit_path and f.size:
                plain = dataclasses.replace(design_rig, path=DrivePath(hold, 0.0)).response(f, sample_rate)
                delay = coarse_delay(f, H, plain, weight)
        return _Parametrisation(design_rig, priors, hold=hold, delay=delay, sample_rate=sample_rate, mount=mount)

    def start_of(shape, previous=None, z=None):
        """``shape``'s start: its own, with the values of an earlier fit (``previous`` at ``z``, or the warm
        start) where they name the same parameters."""
        z0 = shape.start.copy()
        if previous is None and warm_start is not None and warm_start._z is not None:
            previous, z = warm_start._shape, warm_start._z
        if previous is not None:
            values = dict(zip((p.name for p in previous.parameters), previous.values(z)))
            for k, p in enumerate(shape.parameters):
                if p.name in values:
                    z0[k] = (values[p.name] - shape.p0[k]) / shape.sigma[k]
        return z0

    # 1. the hold: each tried with a short fit to the identified response (the records say little of it)
    quick = bool(f.size) and (len(holds) > 1 or bool(records) or bool(phasors))
    tried = {}
    for hold in holds:
        shape = shape_for(hold, mount)
        if quick:
            solution = fit(shape, start_of(shape), 12, with_records=False)
            tried[hold] = (chi_square(shape, solution.x, False), shape, solution)
        else:
            tried[hold] = (None, shape, None)
    hold = min(tried, key=lambda h: tried[h][0] if tried[h][0] is not None else 0.0)
    if design_path.hold in tried and tried[design_path.hold][0] is not None \
            and tried[design_path.hold][0] <= HOLD_MARGIN * tried[hold][0]:
        hold = design_path.hold             # the design's own hold, unless another fits clearly better
    _, shape, solution = tried[hold]
    z0 = start_of(shape) if solution is None else solution.x
    findings = []
    # 2. a structure the model lacks: a resonance becomes a mount resonance where it explains the data
    if f.size and solution is not None and not shape.mount:
        structure = residual_structure(f, H, shape.rig(solution.x).response(f, sample_rate), weight)
        if structure["resonance"] is not None:
            trial_shape = shape_for(hold, structure["resonance"], delay=float(shape.values(solution.x)[-1]))
            trial = fit(trial_shape, start_of(trial_shape, shape, solution.x), 12, with_records=False)
            if chi_square(trial_shape, trial.x, False) < 0.7 * chi_square(shape, solution.x, False):
                fm = trial_shape.values(trial.x)[-3]
                findings.append(structure["messages"][0] + f"; fitted as a mount resonance at {fm:.4g} Hz")
                shape, z0 = trial_shape, trial.x
    # 3. the whole fit, records and phasors included: from the short fits' path and chain, and where there are
    # records from the design's mechanics (above the modes a resonance of the chain can mimic a stiffness, which
    # the short fit's mechanics then carry; the records' modes pin it)
    starts = [np.asarray(z0, dtype=float)]
    if (records or phasors) and warm_start is None:
        from_design = starts[0].copy()
        from_design[:shape.mechanical] = shape.start[:shape.mechanical]
        starts.insert(0, from_design)
    solution = fit(shape, starts[0], max_iterations)
    for other in starts[1:]:           # a fit that explains the data badly: the other start, the better kept
        if chi_square(shape, solution.x) <= 0.5 * MAX_REDUCED_CHI_SQUARE:
            break
        again = fit(shape, other, max_iterations)
        if chi_square(shape, again.x) < chi_square(shape, solution.x):
            solution = again
    if f.size:
        structure = residual_structure(f, H, shape.rig(solution.x).response(f, sample_rate), weight)
        findings += [m for m in structure["messages"] if not (findings and "resonance" in m)]
    n_data = size(True)
    z = solution.x
    J = solution.jac
    data = data_residual(shape, z)
    reduced = float(np.sum(data**2)) / max(n_data - z.size, 1)
    information = J.T @ J
    covariance = np.linalg.pinv(information) * max(1.0, reduced)
    uncertainty = shape.sigma * np.sqrt(np.clip(np.diag(covariance), 0, None))
    J_data = J[:n_data]
    eigenvalues, vectors = np.linalg.eigh(J_data.T @ J_data)
    names = [p.name for p in shape.parameters]
    weak = []
    for value, vector in zip(eigenvalues, vectors.T):
        if value >= 1.0:
            break
        order = np.argsort(-np.abs(vector))[:4]
        weak.append((float(value), [(names[k], float(vector[k])) for k in order if abs(vector[k]) > 0.2]))
    fitted_rig = shape.rig(z)
    suspect = [names[k] for k in range(z.size) if shape.prior[k] and abs(z[k]) >= SUSPECT_SIGMA]
    on_bound = [names[k] for k in range(z.size) if shape.prior[k]
                and (z[k] <= shape.lower[k] + 1e-3 or z[k] >= shape.upper[k] - 1e-3)
                and not (names[k] == "legs.damping" and z[k] <= shape.lower[k] + 1e-3)]
    reasons = []
    if reduced > MAX_REDUCED_CHI_SQUARE:
        reasons.append(f"the reduced chi-square is {reduced:.3g}, far above 1: the model does not explain the data "
                       "(a structure it lacks: see above)")
    if on_bound:
        reasons.append(f"{len(on_bound)} parameters ended on their bound of {BOUND:g} prior spreads ("
                       + ", ".join(on_bound[:6]) + (" ..." if len(on_bound) > 6 else "") + "): the fit bends the "
                       "mechanics to absorb something else, or the tolerances are too tight")

    def misfit(rig) -> float:
        if not f.size:
            return 0.0
        return float(100 * np.sqrt(np.mean(np.abs(rig.response(f, sample_rate) - H) ** 2) / np.mean(np.abs(H) ** 2)))

    hold_chi = {h: float(v[0]) for h, v in tried.items() if v[0] is not None}      # short fits, FRF alone
    if hold_chi:
        hold_chi[hold] = float(chi_square(shape, z, False)) if f.size else reduced   # the chosen, to the end
    return Calibration(fitted_rig, shape.parameters, shape.values(z), uncertainty, misfit(design_rig),
                       misfit(fitted_rig), reduced, weak, int(f.size),
                       (float(f[0]), float(f[-1])) if f.size else (0.0, 0.0), calls[0], hold_chi, findings,
                       suspect, on_bound, not reasons, reasons,
                       sum(rec.measured.shape[0] for rec in records), shape, z, covariance)
