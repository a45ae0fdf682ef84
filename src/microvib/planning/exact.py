"""The exact planner: the drive whose base wrench under the full nonlinear model is the target.

The physics that makes exact planning possible
-----------------------------------------------
With no gravity, the wrench on the mount is minus the rate of change of the
total momentum ``h = [P; H_O]`` of the moving bodies (docs/paper.md), and
``h = A(q) nu`` is linear in the twist (:func:`~microvib.mechanics.dynamics.momentum_matrix`).
So a target wrench ``w(t)`` fixes the momentum history
``h(t) = -int_0^t w dt`` exactly, and with it the twist ``nu = A(q)^-1 h``;
the pose follows from one integration of ``nu``. No double integration of an
acceleration and no linearisation is needed (the paper's eqs. 69-71 do
both). A fixed-point iteration resolves the weak dependence of ``A`` on the
pose; the accelerations then come algebraically from
``base_wrench(q, nu, dnu/dt) = w`` and the leg forces from the full
inverse dynamics (eq. 50).

Rest to rest
------------
The drive starts at rest and ends at rest (``h = 0`` at both ends) at the
nominal pose, so the target's net impulse ``int w dt`` and first moment
``int (T - t) w dt`` must vanish; a ramped tone does not quite satisfy
either. :func:`plan_exact` adds the smallest honest fix: a correction
wrench ``a b1(t) + c b2(t)`` per channel, with ``b1 = sin^2(pi t/T)`` and
``b2 = sin^2(pi t/T) cos(pi t/T)``, whose content lies below ``2/T`` Hz, far
below any tone of interest. Its peak is reported with the plan.

Over a long run that whole-run correction lets the platform drift far
(a net impulse of 1e-6 N m s turns it by milliradians over ten minutes).
With ``washout=tau`` the correction is instead a cubic B-spline wrench with
knots ``tau`` apart, vanishing with its slope at both ends, fitted by least
squares to the slow part of the planned motion under the two end
conditions: the drift stays bounded by what builds up in about ``tau``, and
the wrench changes only below about ``1/tau`` Hz.

Reading between samples
-----------------------
The plan is exact at the sample times; a simulation or the engine reads the
drive between samples by the quintic spline of :mod:`microvib.mechanics.simulation`.
"""


from __future__ import annotations

import dataclasses
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from .._threads import one_blas_thread
from ..mechanics import compiled
from ..mechanics.dynamics import momentum_matrix
from ..errors import MicrovibError, RequestError
from ..mechanics.model import MAX_ROTATION, Simulator
from ..mechanics.simulation import Trajectory
from .quadrature import GAUSS_NODES, GAUSS_WEIGHTS, interval_increments, running_integral
from .request import Plan, PlanRequest, StageProgress, ramped
from .rest_to_rest import SineCorrection, SplineCorrection

#: Samples evaluated together; bounds memory for long plans.
CHUNK = 50_000


class _PassStore:
    """Momentum impulse and pose of every sample from the last pass, in memory or in a temporary file."""

    WIDTH = 12

    def __init__(self, n: int, in_memory: bool):
        if in_memory:
            self._rows, self._file = np.zeros((n, self.WIDTH)), None
        else:
            self._file = tempfile.TemporaryFile(prefix="microvib-plan-")
            self._file.truncate(n * self.WIDTH * 8)

    def _write(self, s, column, values):
        if self._file is None:
            self._rows[s:s + values.shape[0], column:column + 6] = values
            return
        rows = self.read_rows(s, s + values.shape[0])
        rows[:, column:column + 6] = values
        self._file.seek(s * self.WIDTH * 8)
        self._file.write(rows.tobytes())

    def read_rows(self, s, m):
        if self._file is None:
            return self._rows[s:m].copy()
        self._file.seek(s * self.WIDTH * 8)
        return np.frombuffer(self._file.read((m - s) * self.WIDTH * 8), dtype=float).reshape(m - s, self.WIDTH).copy()

    def write_impulse(self, s, impulse):
        self._write(s, 0, impulse)

    def write_pose(self, s, pose):
        self._write(s, 6, pose)

    def read(self, s, m):
        rows = self.read_rows(s, m)
        return rows[:, :6], rows[:, 6:]


def _blas_single_thread():
    """BLAS on one thread: its idle threads would spin against the compiled kernels' threads.

    The planner's matrix products are tiny (six columns); with two cores a
    spinning BLAS pool halves the speed of the kernels that follow it.
    """
    return one_blas_thread()


@dataclass(frozen=True)
class PlanChunk:
    """Consecutive samples of a streamed plan (see :class:`ExactPlanStream`).

    Attributes
    ----------
    start : int
        Index of the first sample in the whole plan.
    trajectory : Trajectory
        Planned motion, leg forces and model base wrench of these samples.
    target, correction : ndarray, shape (n, 6)
        Ramped target and rest-to-rest correction. [N, N m]
    iterations : int
        Pose iterations this chunk took.
    """

    start: int
    trajectory: Trajectory
    target: np.ndarray
    correction: np.ndarray
    iterations: int


class ExactPlanStream:
    """The exact plan of :func:`plan_exact`, produced chunk by chunk in bounded memory.

    Iterating yields :class:`PlanChunk` objects in time order; memory does
    not grow with the duration (beyond :attr:`CACHE_SAMPLES` the passes
    keep their results in a temporary file of 96 bytes a sample).

    How each chunk is planned: the momentum ``h = -int w`` is integrated
    across the chunk by three-point Gauss-Legendre (exact for degree 5 per
    interval) from the running total; the pose is the fixed point of
    ``q = q_start + int dq/dt(q, A(q)^-1 h)``, integrated by the six-point
    rule of :func:`~microvib.planning.quadrature.interval_weights` with three samples of look-ahead past
    the chunk, so that chunk boundaries leave no trace; the accelerations
    then follow algebraically from the wrench, and the leg forces from the
    full inverse dynamics (all in :mod:`microvib.mechanics.compiled`).

    Rest to rest takes a few passes. The first plans the target alone and
    keeps only its net impulse and where it ends up, ``q_1(T)``; the
    correction ``a b1 + c b2`` of the module docstring then takes
    ``a = -2 int w / T`` (so ``h(T) = 0``) and
    ``c = (A0 q(T) - a T^2/4) / int B2`` (so ``q(T) = 0`` to first order).
    The correction moves the platform slowly by as much as the uncorrected
    drift, so a second pass with it refines ``c`` from the pose it ends at
    (``c += A0 q(T) / int B2``), until the predicted end pose is below
    ``rest_tol`` of the peak motion (two passes for Table 4); the last pass
    plans target plus correction and yields the chunks. With ``washout``
    the correction is a :class:`SplineCorrection` instead, refitted after
    each pass to the slow motion and the end conditions (three passes).

    :meth:`prepare` runs the correction passes (iteration calls it if it has
    not run); after iteration ``diagnostics`` (:class:`PlanDiagnostics`) holds the iterations per chunk, the
    final pose, the largest model-wrench residual and the correction's size.
    """

    LOOKAHEAD = 3
    #: Each pass keeps its momentum and pose (96 bytes a sample) to start the next from them: in memory up
    #: to this many samples, beyond it in a temporary file (read and written a window at a time).
    CACHE_SAMPLES = 2_000_000
    #: Looser pose tolerance for the passes that only find the correction.
    SEARCH_TOL = 1e-10

    def __init__(self, model: Simulator, target, *, sample_rate: float = 20_000.0, duration: float = 1.0,
                 ramp: float = 0.1, tol: float = 1e-12, rest_tol: float = 1e-9, max_iter: int = 30,
                 chunk: int = CHUNK, washout: float | None = None, progress: StageProgress | None = None):
        request = PlanRequest(sample_rate, duration, ramp)
        request.check_target(target)
        if washout is not None and not (np.isfinite(washout) and washout > 0):
            raise RequestError("washout", f"must be a positive number of seconds, got {washout!r}")
        self.washout = washout
        self.model, self.sample_rate, self.tol, self.max_iter = model, float(sample_rate), tol, max_iter
        self.rest_tol = rest_tol
        self.chunk = max(int(chunk), 2 * self.LOOKAHEAD)
        self.n = request.samples
        self.dt = 1.0 / self.sample_rate
        self.duration = (self.n - 1) * self.dt
        self.ramp = ramp
        self.progress = progress
        self._wrench = ramped(target, self.duration, ramp)
        self._A0 = momentum_matrix(model, np.zeros(6))[0]
        self._A0_inv = np.linalg.inv(self._A0)
        self._contraction = None         # unknown until two iterations have been seen
        self._scale = 1e-300             # the largest pose component seen in the current pass
        self._store = _PassStore(self.n, in_memory=self.n <= self.CACHE_SAMPLES)
        self._pose_stored = False
        #: End pose of each correction pass relative to the peak motion; filled by :meth:`prepare`.
        self.search: list[float] = []
        #: The rest-to-rest correction found by :meth:`prepare` (None before).
        self.correction: SineCorrection | SplineCorrection | None = None
        self._shift = None
        self._diagnostics: PlanDiagnostics | None = None

    @property
    def diagnostics(self) -> "PlanDiagnostics":
        """What the plan achieved (:class:`PlanDiagnostics`); there once the stream has been iterated to its end."""
        if self._diagnostics is None:
            raise RuntimeError("the plan's diagnostics exist once the stream has been iterated to its end")
        return self._diagnostics

    def prepare(self) -> "ExactPlanStream":
        """Run the correction passes (the class docstring); iteration calls it when it has not been called."""
        if self.correction is None:
            with _blas_single_thread():
                self._search(self.rest_tol, max_passes=6)
        return self

    # --- pieces shared by all passes
    def _windows(self):
        """``(s, e, m)``: chunk samples ``[s, e)`` and look-ahead up to ``m``."""
        n, s = self.n, 0
        while s < n:
            e = min(s + self.chunk, n)
            if n - e < self.LOOKAHEAD:       # too short a last piece: take it into this chunk
                e = n
            yield s, e, min(n, e + self.LOOKAHEAD)
            s = e

    def _impulse(self, t, impulse_start):
        """``int_0^t w dt`` over a window from its value at ``t[0]`` (Gauss-Legendre per interval), (m, 6)."""
        nodes = (t[:-1, None] + GAUSS_NODES[None, :] * self.dt).ravel()
        w = self._wrench(nodes).reshape(-1, 3, 6)
        steps = (GAUSS_WEIGHTS[0] * w[:, 0] + GAUSS_WEIGHTS[1] * w[:, 1] + GAUSS_WEIGHTS[2] * w[:, 2]) * self.dt
        return impulse_start + np.concatenate([np.zeros((1, 6)), np.cumsum(steps, axis=0)])

    def _pose(self, t, momentum, pose_start, rate_tail, guess, tol):
        """Fixed point of the pose over a window: pose, twist, pose rate and the iterations taken.

        The iteration contracts by a factor ``q`` of the order of the motion
        over the leg length (1e-4 to 1e-3 here); it stops when the error
        left, ``change q / (1 - q)``, is below ``tol`` of the peak pose. A
        single iteration suffices from a good guess once ``q`` is known from
        earlier windows. The twist and rate returned are those of the last
        iterate but one, within ``tol`` of the pose returned.
        """
        pose, last_change = guess, np.inf
        for it in range(1, self.max_iter + 1):
            self._check_motion(t, pose)
            twist, rate = compiled.twist_from_momentum(self.model, pose, momentum)
            new_pose = running_integral(np.concatenate([rate_tail, rate]), rate_tail.shape[0], pose_start, self.dt)
            change = np.max(np.abs(new_pose - pose))
            pose = new_pose
            self._scale = max(self._scale, float(np.max(np.abs(pose))))
            if change == 0.0:            # a fixed point exactly (a zero target: the platform stays at rest)
                return pose, twist, rate, it
            # error left: change q / (1 - q) for contraction q, measured here or in earlier windows
            q = min(change / last_change, 0.5) if it > 1 else self._contraction
            if q is not None and change * q / (1 - q) <= tol * self._scale:
                if it > 1:
                    self._contraction = max(self._contraction or 0.0, q)
                return pose, twist, rate, it
            last_change = change
        raise MicrovibError(f"exact planning did not converge in {self.max_iter} iterations at t = {t[0]:.6g} s "
                            f"(last pose change {change:.3g}); the motion is too large for the model")

    def _check_motion(self, t, pose):
        """Refuse a motion beyond the small motions of a micro-vibration simulator, before the kernels see it.

        Translations above ``model.max_translation`` or rotations above
        :data:`~microvib.mechanics.model.MAX_ROTATION` rad mean the target is far too
        large for the machine; a non-finite pose means the same, reached by overflow.
        """
        translation = np.max(np.abs(pose[:, :3]), initial=0.0)
        rotation = np.max(np.abs(pose[:, 3:]), initial=0.0)
        limit = self.model.max_translation
        if not (translation <= limit and rotation <= MAX_ROTATION):
            k = int(np.argmax(np.max(np.abs(np.nan_to_num(pose, nan=np.inf)), axis=1)))
            raise MicrovibError(f"the target needs a platform motion of {translation:.3g} m and {rotation:.3g} rad "
                                f"(by t = {t[k]:.6g} s), beyond {limit:.3g} m or {MAX_ROTATION:g} rad: the target "
                                "is far too large for this simulator")

    def _walk(self, correction, tol, shift=None):
        """Plan the target plus ``correction`` window by window; yields the state of each window.

        The impulse comes from the store; the iteration starts from the last
        pass's pose shifted by the linear response to the change of
        correction ``shift`` (``q -= A0^-1 shift.displacement``), or, in
        the first pass, from the small-motion pose.
        """
        pose_start, rate_tail = np.zeros(6), np.zeros((0, 6))
        for s, e, m in self._windows():
            t = np.arange(s, m) * self.dt
            impulse, guess = self._store.read(s, m)
            momentum = -(impulse + correction.momentum(t))
            if not self._pose_stored:    # start from the small-motion pose, q' = A0^-1 h
                rate = np.concatenate([rate_tail, momentum @ self._A0_inv.T])
                guess = running_integral(rate, rate_tail.shape[0], pose_start, self.dt)
            elif shift is not None:
                guess = guess - shift.displacement(t) @ self._A0_inv.T
            pose, twist, rate, iterations = self._pose(t, momentum, pose_start, rate_tail, guess, tol)
            core = e - s
            yield s, e, t, pose, twist[:core], momentum, iterations
            if e < self.n:
                pose_start, rate_tail = pose[core], rate[core - 2:core]

    def _first_order_correction(self):
        """Store the target's impulse for the passes; return ``a, c`` of the whole-run correction.

        From the target alone: its net impulse and ``int h dt = -int (T - t) w dt``
        (the first-order end displacement).
        """
        T, impulse, moment = self.duration, np.zeros(6), np.zeros(6)
        for s, e, m in self._windows():
            t = np.arange(s, m) * self.dt
            h = self._impulse(t, impulse)
            self._store.write_impulse(s, h)
            # int over the chunk of the impulse (six-point rule: exact to degree 5 like the Gauss rule)
            moment += np.sum(interval_increments(h, 0, e - s if e < self.n else e - s - 1, self.dt), axis=0)
            impulse = h[e - s] if e < self.n else h[-1]
            if self.progress is not None:
                self.progress("target impulse", e, self.n)
        a = -impulse / (T / 2)                                 # h(T) = 0
        c = -(moment + a * T**2 / 4) / (4 * T**2 / (9 * np.pi**2))   # int_0^T h dt = 0
        return a, c

    def _search(self, rest_tol, max_passes):
        """Passes over the whole plan that fix the correction (class docstring)."""
        int_B2 = 4 * self.duration**2 / (9 * np.pi**2)
        a, c = self._first_order_correction()
        if self.washout is None:
            correction = SineCorrection(self.duration, a, c)
        else:
            correction = SplineCorrection(self.duration, self.washout)
        shift = None
        self.search = []
        step = max(1, int(round((self.washout or 0.0) / 40 / self.dt)))
        for p in range(max_passes):
            self._scale = 1e-300
            slow_t, slow_y = [], []
            for s, e, t, pose, _, momentum, _ in self._walk(correction, self.SEARCH_TOL, shift):
                self._store.write_pose(s, pose)
                if self.washout is not None:     # every step-th sample of the motion, for the fit
                    first = (-s) % step
                    slow_t.append(t[first:e - s:step])
                    slow_y.append(pose[first:e - s:step] @ self._A0.T)
                if self.progress is not None:
                    self.progress(f"correction pass {p + 1}", e, self.n)
            self._pose_stored = True
            end, end_momentum = pose[-1], momentum[-1]
            self.search.append(float(np.max(np.abs(end)) / self._scale))
            if self.washout is None:
                new = SineCorrection(self.duration, correction.a, correction.c + self._A0 @ end / int_B2)
            else:           # take out the slow motion and meet both end conditions
                new = correction + correction.fit(np.concatenate(slow_t), np.concatenate(slow_y),
                                                  self._A0 @ end, end_momentum)
            shift = new.difference(correction)
            correction = new
            converged = self.search[-1] == 0.0 or (             # at rest already (a zero target), or
                len(self.search) > 1 and self.search[-1] ** 2 / max(self.search[-2], 1e-300) <= rest_tol)
            if converged and (self.washout is None or len(self.search) > 2):
                break
        self.correction, self._shift = correction, shift

    def __iter__(self) -> Iterator[PlanChunk]:
        """The chunks of the plan in time order; the consumer's code between them runs without the BLAS limit."""
        self.prepare()
        chunks = self._final_pass()
        while True:
            with _blas_single_thread():
                chunk = next(chunks, None)
            if chunk is None:
                return
            yield chunk

    def _final_pass(self):
        self._scale = 1e-300
        residual, correction_peak, target_peak, iterations = 0.0, np.zeros(6), np.zeros(6), []
        peak_pose = np.zeros(6)
        for s, e, t, pose, twist, _, it in self._walk(self.correction, self.tol, self._shift):
            core = e - s
            correction = self.correction.wrench(t[:core])
            peak_pose = np.maximum(peak_pose, np.max(np.abs(pose[:core]), axis=0))
            w_target = self._wrench(t[:core])
            w_total = w_target + correction
            twist_rate, forces, wrench = compiled.twist_rate_for_wrench(self.model, pose[:core], twist, w_total)
            residual = max(residual, float(np.max(np.abs(wrench - w_total))))
            correction_peak = np.maximum(correction_peak, np.max(np.abs(correction), axis=0))
            target_peak = np.maximum(target_peak, np.max(np.abs(w_target), axis=0))
            iterations.append(it)
            final = pose[core - 1]
            yield PlanChunk(s, Trajectory(t[:core], pose[:core], twist, twist_rate, forces, wrench),
                            w_target, correction, it)
            if self.progress is not None:
                self.progress("plan", e, self.n)
        self._diagnostics = PlanDiagnostics(
            correction_passes=len(self.search),
            correction_pass_end_pose_relative=list(self.search),
            iterations_per_chunk=[int(min(iterations)), int(max(iterations))],
            chunks=len(iterations),
            final_pose=final.tolist(),
            final_pose_relative=float(np.max(np.abs(final)) / self._scale),
            model_wrench_residual=residual / max(float(np.max(target_peak + correction_peak)), 1e-300),
            correction_peak=correction_peak.tolist(),
            correction_peak_relative=(correction_peak / np.where(target_peak > 0, target_peak, np.inf)).tolist(),
            correction_band_hz=[0.0, self.correction.band_hz],
            washout_s=self.washout,
            peak_pose=peak_pose.tolist(),
        )


@dataclass(frozen=True)
class PlanDiagnostics:
    """What an exact plan achieved, for its sidecar and for tests.

    Attributes
    ----------
    correction_passes : int
        Passes over the run that found the rest-to-rest correction.
    correction_pass_end_pose_relative : list of float
        After each pass, the end pose relative to the peak motion.
    iterations_per_chunk : [int, int]
        Fewest and most pose iterations of a chunk in the final pass.
    chunks : int
    final_pose : list of float
        Pose at the last sample (zero for rest to rest). [m, rad]
    final_pose_relative : float
        Its largest component over the peak motion.
    model_wrench_residual : float
        Largest difference of the model's wrench from target plus correction, relative to their peak.
    correction_peak, correction_peak_relative : list of float
        Per channel: peak of the correction [N, N m] and its ratio to the target's peak.
    correction_band_hz : [float, float]
        The band the correction lies in. [Hz]
    washout_s : float or None
    peak_pose : list of float
        Largest absolute pose per component. [m, rad]
    """

    correction_passes: int
    correction_pass_end_pose_relative: list
    iterations_per_chunk: list
    chunks: int
    final_pose: list
    final_pose_relative: float
    model_wrench_residual: float
    correction_peak: list
    correction_peak_relative: list
    correction_band_hz: list
    washout_s: float | None
    peak_pose: list

    def as_dict(self) -> dict:
        """The fields as a plain dict, in this order (the sidecar's ``diagnostics``)."""
        return dataclasses.asdict(self)


def plan_exact(model: Simulator, target, *, sample_rate: float = 20_000.0, duration: float = 1.0,
               ramp: float = 0.1, tol: float = 1e-12, max_iter: int = 30, washout: float | None = None,
               progress: StageProgress | None = None) -> Plan:
    """The drive whose base wrench under the full nonlinear model equals the target.

    Parameters
    ----------
    target : ToneTable, SampledTarget or WheelModel
        Anything with ``wrench(t) -> (n, 6)``.
    sample_rate : float
        Drive sample rate. [Hz]
    duration : float
        Length of the drive, ramps included. [s]
    ramp : float
        Length of the raised-cosine ramp in and out. [s]
    tol : float
        Relative convergence tolerance of the pose iteration.
    washout : float, optional
        Time scale of the rest-to-rest correction [s]: a cubic B-spline
        wrench with knots this far apart (:class:`SplineCorrection`),
        fitted to take out the platform's slow drift. Without it the
        correction spans the whole run (:class:`SineCorrection`, content
        below ``2/duration`` Hz), which lets a long run drift far.
    progress : callable, optional
        ``progress(stage: str, done: int, total: int)`` in samples after each chunk of each pass.

    Returns
    -------
    Plan
        ``diagnostics`` holds the iterations, the final-pose error [m, rad],
        the model wrench residual and the correction's peak per channel.
        For runs too long to hold in memory use :class:`ExactPlanStream`.
    """
    stream = ExactPlanStream(model, target, sample_rate=sample_rate, duration=duration, ramp=ramp, tol=tol,
                             max_iter=max_iter, washout=washout, progress=progress)
    chunks = list(stream)
    return Plan(Trajectory.concatenate(c.trajectory for c in chunks), np.concatenate([c.target for c in chunks]),
                np.concatenate([c.correction for c in chunks]), "exact", sample_rate, stream.duration, ramp,
                stream.diagnostics.as_dict())
