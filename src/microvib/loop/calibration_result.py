"""A calibration's result: the fitted rig, each parameter's value and uncertainty, and whether it can be trusted.

:func:`microvib.loop.calibration.calibrate` makes it; the fit and its data are described there.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import ModelError
from ..machine.drive_path import DrivePath
from ..mechanics.model import Simulator

#: Parameters at or beyond this many prior standard deviations are named as suspect.
SUSPECT_SIGMA = 3.0
#: A credible fit's reduced chi-square is at most this.
MAX_REDUCED_CHI_SQUARE = 10.0
#: A reduced chi-square below this says the noise was overestimated (the uncertainties are pessimistic).
LOW_REDUCED_CHI_SQUARE = 0.3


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
        Parameters held at their bound (:data:`~microvib.loop.parameters.BOUND` spreads).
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
        told_holds = any(f.startswith("the holds fit alike") for f in self.findings)    # they name the chi-squares
        text = [f"reduced chi-square {self.reduced_chi_square:.3g} (credible up to {MAX_REDUCED_CHI_SQUARE:g}); "
                f"drive path: {self.path_text()}"
                + (" (chosen by short fits to the response: " + ", ".join(
                    f"{h}: chi-square {c:.4g}" for h, c in self.hold_chi_square.items()) + ")"
                   if len(self.hold_chi_square) > 1 and not told_holds else "")]
        if self.reduced_chi_square < LOW_REDUCED_CHI_SQUARE:
            text.append(f"the reduced chi-square is far below 1: the stated noise is larger than what the fit leaves, "
                        f"so the uncertainties are about {1 / np.sqrt(self.reduced_chi_square):.2g} times too wide")
        if self.suspect:
            text.append(f"{len(self.suspect)} parameters at or beyond {SUSPECT_SIGMA:g} prior spreads: "
                        + ", ".join(self.suspect[:8]) + (" ..." if len(self.suspect) > 8 else ""))
        text += self.findings
        text.append("the calibration is credible" if self.credible else
                    "the calibration is NOT credible: " + "; ".join(self.reasons))
        return "\n".join(text)

    def path_text(self) -> str:
        """The fitted drive path in words, its delay with its uncertainty, in the unit that fits the uncertainty
        (a delay within two of its uncertainties of zero is said to be none)."""
        what = "a zero-order hold" if self.path.hold == "zoh" else "no hold"
        k = next((i for i, p in enumerate(self.parameters) if p.name == "drive.delay"), None)
        if k is None or not np.isfinite(self.uncertainty[k]) or self.uncertainty[k] <= 0:
            return self.path.describe()
        delay, sd = float(self.fitted[k]), float(self.uncertainty[k])
        size = max(abs(delay), sd)
        unit, scale = next((u, c) for u, c in (("s", 1.0), ("ms", 1e-3), ("us", 1e-6), ("ns", 1e-9), ("ps", 1e-12))
                           if size >= 0.1 * c or u == "ps")
        digits = max(0, 1 - int(np.floor(np.log10(sd / scale))))
        told = f"{delay / scale:+.{digits}f} +- {sd / scale:.{digits}f} {unit}"
        return f"{what}, delay {told}" + (" (none, within its uncertainty)" if abs(delay) <= 2 * sd else "")

    def measurement_table(self, declared: dict) -> dict:
        """The declared ``[measurement]`` table with the fitted sensitivities and resonances in it (a calibrated
        rig file's)."""
        table, rig = dict(declared), self.rig
        if any(p.name.startswith("measurement.output_matrix") for p in self.parameters):
            table["output_matrix"] = rig._output.tolist()
        if any(p.name.startswith("measurement.sensitivity[") for p in self.parameters):
            table["sensitivity"] = np.broadcast_to(np.asarray(rig.sensitivity_error, dtype=float), (8,)).tolist()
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
