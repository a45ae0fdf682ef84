"""Calibration: fit a model's parameters, its drive path and its chain to what a machine measured.

The data
--------
* an identified response ``H_m(f)`` from the drive to the measured wrench
  (:mod:`microvib.loop.identification`) with each element's standard error
  ``s(f)``, on the lines above :data:`MODE_MARGIN` times the design's highest
  suspension mode (below, its blocks smear the modes);
* optionally played records: each one's low band in time
  (:class:`~microvib.loop.records.LowBandRecord`, the suspension modes from the
  record's own transient) and tone plays' phasors
  (:class:`~microvib.loop.records.TonePhasors`).

The model of it is the rig's small-motion response
(:meth:`microvib.machine.rig.VirtualRig.response`): the drive path's hold and delay
(:mod:`microvib.machine.drive_path`), the legs' gains, the machine's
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
the design (the tolerance of a machine as built), and ``r`` a record's weighted residual::

    minimise  sum |(H(p, f) - H_m(f)) / s(f)|^2  +  sum_records |r|^2  +  |z|^2,   |z_k| <= BOUND,

by ``scipy.optimize.least_squares`` (trust-region reflective) on the residual projected onto its Jacobian's
columns, an exact residual of ``p + 1`` rows (:mod:`.projected_fit`), the Jacobian by forward differences with
the output matrix's entries of distinct channels stepped at once (:mod:`.fit_jacobian`). The standard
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

import numpy as np

from .._threads import one_blas_thread
from ..errors import MicrovibError, ModelError
from ..machine.drive_path import HOLDS, DrivePath
from ..mechanics.modes import normal_modes
from .calibration_result import MAX_REDUCED_CHI_SQUARE, SUSPECT_SIGMA, Calibration
from .fit_jacobian import column_groups, forward_steps, grouped_jacobian
from .parameters import BOUND, DEFAULT_PRIORS, Parameter, Parametrisation
from .projected_fit import projected_least_squares
from .residuals import coarse_delay, residual_structure

__all__ = ["BOUND", "Calibration", "DEFAULT_PRIORS", "MAX_REDUCED_CHI_SQUARE", "MODE_MARGIN", "Parameter",
           "SUSPECT_SIGMA", "calibrate", "coarse_delay", "residual_structure"]

#: The standard error's floor, relative to the largest entry of the row (model and estimator bias).
MODEL_FLOOR = 2e-3
#: A record's noise floor, relative to its channel's RMS (the small-motion model's own error on a record).
RECORD_FLOOR = 2e-3
#: Without a band, lines below this many times the design's highest suspension mode are left out.
MODE_MARGIN = 3.0
#: Lines whose smallest multiple coherence is below this are left out of the fit.
MIN_COHERENCE = 0.5
#: Holds whose short fits' chi-squares lie within this ratio cannot be told apart by the data: the design's is
#: kept, and the calibration says so (the reported hold is then no evidence of the hardware's).
HOLD_MARGIN = 1.02
#: The fit stops when the cost changes by less than this relative part, or its step by less than this relative
#: part of ``|z|`` (in prior spreads; on Table 4 the iterations past it moved no parameter by 1e-5 of its
#: uncertainty). A relative change of 1e-7 is a chi-square change of about 1e-3 on Table 4 (chi-square 5770
#: over 16 400 degrees of freedom): a thousandth of the change that moves a parameter by its standard deviation.
FTOL = 1e-7
XTOL = 1e-5
#: A parameter a fit leaves on its bound starts the fit again at this part of the bound, and the fit starts
#: again RESTARTS times from its own start perturbed by RESTART_SPREAD prior spreads (:func:`calibrate`).
RELEASE = 0.5
RESTARTS, RESTART_SPREAD, RESTART_SEED = 2, 1e-2, 2026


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


def calibrate(design_rig, frf=None, **kwargs) -> Calibration:
    """Fit ``design_rig`` (a :class:`~microvib.machine.rig.VirtualRig`: the design, its path and its chain as declared)
    to what the machine measured.

    Parameters
    ----------
    design_rig : VirtualRig
        The design machine, path and chain; noise, seed and latency are kept as they are.
    frf : FrequencyResponse or dict, optional
        ``frequency_hz``, ``H``, ``coherence``, ``standard_error`` (:func:`~microvib.loop.identification.estimate_frf`).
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
        Played records' low bands (:func:`~microvib.loop.records.low_band_record`).
    phasors : sequence of TonePhasors
        Tone plays (:func:`~microvib.loop.records.tone_phasors`).
    holds : sequence of str, optional
        The holds to try (:data:`~microvib.machine.drive_path.HOLDS`); the design's own when ``fit_path`` is False.
    fit_path : bool
        Fit the delay (from a coarse search) and choose the hold; False keeps the design's path.
    max_iterations : int
        Function evaluations of the final fit, at most (the Jacobian's are not counted).
    warm_start : Calibration, optional
        An earlier fit of the same design to start from (its path, resonances and parameters).

    Notes
    -----
    BLAS runs on one thread here: the fit's matrices are small, and OpenBLAS's idle threads spin, which on a
    machine shared with other work multiplies the CPU time the fit takes.
    """
    with one_blas_thread():
        return _calibrate(design_rig, frf, **kwargs)


def _calibrate(design_rig, frf=None, *, sample_rate: float, band: tuple[float, float] | None = None,
              excited: tuple[float, float] | None = None, priors: dict | None = None, progress=None,
              records=(), phasors=(), holds=None, fit_path: bool = True, max_iterations: int = 60,
              warm_start=None) -> Calibration:
    """The fit itself (:func:`calibrate`, with BLAS on one thread)."""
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
            if f.size:      # each of the real and imaginary parts carries half of |dH|^2's variance s^2
                r = ((rig.response(f, sample_rate) - H) * (np.sqrt(2.0) * weight)).ravel()
                parts += [r.real, r.imag]
            if with_records or not f.size:
                parts += [rec.residual(rig) for rec in records] + [ph.residual(rig) for ph in phasors]
            out = np.concatenate(parts)
        except ModelError:      # a trial step outside what is a machine: a large residual, not a crash
            return None
        return out if np.all(np.isfinite(out)) else None

    # a record's decimated samples are correlated over sample_rate / (2 cutoff) of them: it counts as its
    # independent samples (weight^2 of them), as its residual's weight has it
    n_records = sum(rec.measured.size for rec in records) + sum(2 * ph.measured.size for ph in phasors)
    independent_records = sum(rec.measured.size * rec.weight**2 for rec in records) + sum(2 * ph.measured.size
                                                                                          for ph in phasors)
    n_frf = 2 * H.size

    def size(with_records):
        """The residual's entries."""
        return n_frf + (n_records if with_records or not f.size else 0)

    def degrees(with_records):
        """The data's independent entries (a chi-square's count)."""
        return n_frf + (independent_records if with_records or not f.size else 0)

    def row_channels(with_records):
        """The measured channel of each data row (the identified response's row index, a record's column)."""
        frf_rows = np.broadcast_to(np.arange(6)[None, :, None], H.shape).ravel()
        parts = [frf_rows, frf_rows] if f.size else []
        if with_records or not f.size:
            parts += [np.arange(rec.measured.size) % 6 for rec in records]
            parts += [np.arange(2 * ph.measured.size) % 6 for ph in phasors]
        return np.concatenate(parts) if parts else np.zeros(0, int)

    def fit(shape, z0, iterations, with_records=True):
        n = size(with_records)
        last = {}

        def residual(z):
            data = data_residual(shape, z, with_records)
            if data is None:
                data = np.full(n, 1e6)
            last.clear()
            last[z.tobytes()] = out = np.concatenate([data, z[shape.prior]])
            return out
        channels, groups = row_channels(with_records), column_groups(shape.output_channels, shape.p0.size)
        prior_row = {k: n + r for r, k in enumerate(np.flatnonzero(shape.prior))}

        def jacobian(z):        # trf asks at the point it just evaluated: that residual is kept
            f0 = last[z.tobytes()] if z.tobytes() in last else residual(z)
            return grouped_jacobian(residual, z, f0, forward_steps(z, shape.lower, shape.upper), groups,
                                    shape.output_channels, channels, prior_row)
        z0 = np.clip(z0, shape.lower + 0.05, shape.upper - 0.05)   # inside: trf's steps at a bound shrink to nothing
        return projected_least_squares(residual, jacobian, z0, bounds=(shape.lower, shape.upper), xtol=XTOL,
                                       ftol=FTOL, max_nfev=iterations)

    def chi_square(shape, z, with_records=True):
        data = data_residual(shape, z, with_records)
        return np.inf if data is None else float(np.sum(data**2)) / max(degrees(with_records) - z.size, 1)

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
        return Parametrisation(design_rig, priors, hold=hold, delay=delay, sample_rate=sample_rate, mount=mount)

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
    findings = []
    if design_path.hold in tried and tried[design_path.hold][0] is not None and hold != design_path.hold \
            and tried[design_path.hold][0] <= HOLD_MARGIN * tried[hold][0]:
        findings.append("the holds fit alike (" + ", ".join(f"{h}: chi-square {v[0]:.4g}" for h, v in tried.items())
                        + f"): the data cannot tell them apart, the design's ({design_path.hold}) is kept and is no "
                        "evidence of the hardware's hold")
        hold = design_path.hold
    _, shape, solution = tried[hold]
    z0 = start_of(shape) if solution is None else solution.x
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
    # records with the short fits' mechanics or the design's, whichever explains all the data better (above the
    # modes a resonance of the chain can mimic a stiffness, which the short fits' mechanics then carry and the
    # records' modes then refute; on Table 4 they explain the records 150 times better than the design's)
    starts = [np.asarray(z0, dtype=float)]
    if (records or phasors) and warm_start is None:
        from_design = starts[0].copy()
        from_design[:shape.mechanical] = shape.start[:shape.mechanical]
        starts.insert(0 if chi_square(shape, from_design) <= chi_square(shape, starts[0]) else 1, from_design)
        starts.append(np.concatenate([shape.start[:-1], starts[-1][-1:]]))   # all the design, the fit's delay
    bound_count = lambda z: int(np.count_nonzero(shape.prior & ((z <= shape.lower + 1e-3)  # noqa: E731
                                                                | (z >= shape.upper - 1e-3))))

    solution = fit(shape, starts[0], max_iterations)
    for other in starts[1:]:           # a fit that explains the data badly, or leans on a bound: another start
        if chi_square(shape, solution.x) <= 0.5 * MAX_REDUCED_CHI_SQUARE and not bound_count(solution.x):
            break
        again = fit(shape, other, max(10, max_iterations // 2))
        chi_again, chi_now = chi_square(shape, again.x), chi_square(shape, solution.x)
        if chi_again < 0.9 * chi_now or (chi_again <= 1.1 * chi_now and bound_count(again.x) < bound_count(solution.x)):
            solution = again           # a clearly better fit, or as good a fit off the bounds
    # a fit that ends on a bound may have stopped there, not found its optimum there: trust-region steps shrink
    # at a bound until the step test (XTOL) ends the fit, and where they shrink depends on the path, down to
    # the last bit. Each bound parameter is released to RELEASE of the bound and the fit made again; the better
    # of the two is kept, and a bound only where the released fit comes back to it or does worse.
    # Where a fit leans on a bound, the data may hold two minima as good as each other (a centre of mass
    # traded for cross talk, say), and which one a path finds depends on its last bits. So the fit is made
    # again from the bound parameters released to RELEASE of their bound and from RESTARTS of its own starts
    # perturbed by RESTART_SPREAD prior spreads (seeded), and of the fits within a chi-square of 1 of the best the one
    # with the fewest parameters on a bound, then the least far from the design, is kept: a rule that a
    # rounding cannot flip while the minima differ by more than that.
    if bound_count(solution.x):
        released = solution.x.copy()
        held = shape.prior & ((released <= shape.lower + 1e-3) | (released >= shape.upper - 1e-3))
        released[held] *= RELEASE
        rng = np.random.default_rng(RESTART_SEED)
        candidates = [solution, fit(shape, released, max_iterations)]
        candidates += [fit(shape, starts[0] + RESTART_SPREAD * rng.standard_normal(solution.x.size), max_iterations)
                       for _ in range(RESTARTS)]
        dof = max(degrees(True) - solution.x.size, 1)
        totals = [chi_square(shape, c.x) * dof for c in candidates]
        near = [k for k, total in enumerate(totals) if total <= min(totals) + 1.0]
        solution = candidates[min(near, key=lambda k: (bound_count(candidates[k].x),
                                                       float(np.sum(candidates[k].x[shape.prior] ** 2))))]
    if f.size:
        structure = residual_structure(f, H, shape.rig(solution.x).response(f, sample_rate), weight)
        findings += [m for m in structure["messages"] if not (findings and "resonance" in m)]
    n_data = size(True)
    z = solution.x
    J = solution.jac
    data = data_residual(shape, z)
    reduced = float(np.sum(data**2)) / max(degrees(True) - z.size, 1)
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

    hold_chi = {h: float(v[0]) for h, v in tried.items() if v[0] is not None}      # the short fits that chose
    return Calibration(fitted_rig, shape.parameters, shape.values(z), uncertainty, misfit(design_rig),
                       misfit(fitted_rig), reduced, weak, int(f.size),
                       (float(f[0]), float(f[-1])) if f.size else (0.0, 0.0), calls[0], hold_chi, findings,
                       suspect, on_bound, not reasons, reasons,
                       sum(rec.measured.shape[0] for rec in records), shape, z, covariance)
