"""Drive planning: from a target base wrench to six actuator force signals (paper §3.4).

The physics that makes exact planning possible
-----------------------------------------------
With no gravity, the wrench on the mount is minus the rate of change of the
total momentum ``h = [P; H_O]`` of the moving bodies (NOTES.md), and
``h = A(q) nu`` is linear in the twist (:func:`~microvib.dynamics.momentum_matrix`).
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

Reading between samples
-----------------------
The plan is exact at the sample times; a simulation or the engine reads the
drive between samples by the quintic spline of :mod:`microvib.simulation`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import cumulative_trapezoid
from scipy.interpolate import make_interp_spline

from .dynamics import base_wrench, damping_matrix, inverse_dynamics_and_wrench, mass_matrix, momentum_matrix, \
    stiffness_matrix, wrench_matrix
from .errors import LimitError, MicrovibError
from .kinematics import leg_jacobian, platform_kinematics, pose_rate_from_twist
from .model import Simulator
from .simulation import Trajectory
from .targets import ToneTable

#: Samples evaluated together; bounds memory for long plans.
CHUNK = 20_000

# Three-point Gauss-Legendre rule on [0, 1]: exact for polynomials of degree 5.
_GAUSS_NODES = np.array([0.5 - np.sqrt(15) / 10, 0.5, 0.5 + np.sqrt(15) / 10])
_GAUSS_WEIGHTS = np.array([5 / 18, 8 / 18, 5 / 18])


def raised_cosine_envelope(t, duration: float, ramp: float) -> np.ndarray:
    """0 -> 1 over ``[0, ramp]``, 1, then 1 -> 0 over ``[duration - ramp, duration]``, shape (n,)."""
    t = np.asarray(t, dtype=float)
    if ramp <= 0:
        return ((t >= 0) & (t <= duration)).astype(float)
    rise = np.clip(t / ramp, 0.0, 1.0)
    fall = np.clip((duration - t) / ramp, 0.0, 1.0)
    return np.sin(0.5 * np.pi * rise) ** 2 * np.sin(0.5 * np.pi * fall) ** 2


def _chunked(fn, n: int, *arrays):
    """Apply ``fn`` to consecutive sample chunks of ``arrays`` and concatenate."""
    if n <= CHUNK:
        return fn(*arrays)
    return np.concatenate([fn(*(a[s:s + CHUNK] for a in arrays)) for s in range(0, n, CHUNK)])


@dataclass(frozen=True)
class Plan:
    """A planned drive with the motion it produces under the model.

    Attributes
    ----------
    trajectory : Trajectory
        Planned motion, the leg forces (the drive) and the model's base wrench.
    target : ndarray, shape (n, 6)
        The ramped target wrench at the sample times. [N, N m]
    correction : ndarray, shape (n, 6)
        Low-frequency correction added so that the motion is rest to rest (exact method). [N, N m]
    method : str
    sample_rate, duration, ramp : float
        [Hz], [s], [s]
    diagnostics : dict
        Iterations, residuals and the correction's size.
    """

    trajectory: Trajectory
    target: np.ndarray
    correction: np.ndarray
    method: str
    sample_rate: float
    duration: float
    ramp: float
    diagnostics: dict = field(default_factory=dict)

    @property
    def time(self):
        return self.trajectory.time

    @property
    def leg_forces(self):
        return self.trajectory.leg_forces

    def leg_summary(self, model: Simulator) -> list[dict]:
        """Per leg: peak force [N], peak stroke (length change) [m], peak velocity [m/s]."""
        tr = self.trajectory
        lengths = _chunked(lambda q: platform_kinematics(model, q).leg_lengths, tr.pose.shape[0], tr.pose)
        stroke = lengths - model.nominal_leg_lengths
        rate = _chunked(lambda q, v: np.einsum("nij,nj->ni", leg_jacobian(model, q), v), tr.pose.shape[0],
                        tr.pose, tr.twist)
        return [{"leg": i + 1, "peak_force_n": float(np.max(np.abs(tr.leg_forces[:, i]))),
                 "peak_stroke_m": float(np.max(np.abs(stroke[:, i]))),
                 "peak_velocity_m_s": float(np.max(np.abs(rate[:, i])))} for i in range(6)]


def _check_request(target, sample_rate, duration, ramp):
    if not np.isfinite(sample_rate) or sample_rate <= 0:
        raise MicrovibError(f"--sample-rate must be positive, got {sample_rate!r}")
    if not np.isfinite(duration) or duration <= 0:
        raise MicrovibError(f"--duration must be positive, got {duration!r}")
    if not np.isfinite(ramp) or ramp < 0 or 2 * ramp > duration:
        raise MicrovibError(f"--ramp must lie in [0, duration/2] = [0, {duration / 2:g}] s, got {ramp!r}")
    if isinstance(target, ToneTable):
        above = np.nonzero(target.frequencies >= 0.5 * sample_rate)[0]
        if above.size:
            raise MicrovibError(f"tone at {target.frequencies[above[0]]:g} Hz is at or above the Nyquist "
                                f"frequency {0.5 * sample_rate:g} Hz of --sample-rate {sample_rate:g} Hz")


def _time_grid(sample_rate, duration):
    n = int(round(duration * sample_rate)) + 1
    return np.arange(n) / sample_rate


def _ramped(target, duration, ramp):
    return lambda t: raised_cosine_envelope(t, duration, ramp)[:, None] * target.wrench(t)


def _impulse(wrench_fn, t):
    """``int_0^t w dt`` at the sample times by 3-point Gauss-Legendre per interval, shape (n, 6)."""
    dt = np.diff(t)
    increments = np.zeros((t.size - 1, 6))
    for node, weight in zip(_GAUSS_NODES, _GAUSS_WEIGHTS):
        increments += weight * wrench_fn(t[:-1] + node * dt)
    increments *= dt[:, None]
    return np.concatenate([np.zeros((1, 6)), np.cumsum(increments, axis=0)])


def _integrate_samples(t, rate):
    """``int_0^t rate dt`` through a quintic spline of the samples, shape (n, k)."""
    spline = make_interp_spline(t, rate, k=min(5, t.size - 1), axis=0).antiderivative()
    return spline(t) - spline(t[0])


def plan_exact(model: Simulator, target, *, sample_rate: float = 20_000.0, duration: float = 1.0,
               ramp: float = 0.1, tol: float = 1e-13, max_iter: int = 30, progress=None) -> Plan:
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
    progress : callable, optional
        ``progress(stage: str)`` after each iteration.

    Returns
    -------
    Plan
        ``diagnostics`` holds the iterations, the final-pose error [m, rad],
        the model wrench residual and the correction's peak per channel.
    """
    _check_request(target, sample_rate, duration, ramp)
    t = _time_grid(sample_rate, duration)
    n = t.size
    T = t[-1]
    ramped = _ramped(target, T, ramp)
    w_target = ramped(t)
    impulse_target = _impulse(ramped, t)

    # Correction basis (see module docstring) and its exact integrals.
    x = np.pi * t / T
    b1, b2 = np.sin(x) ** 2, np.sin(x) ** 2 * np.cos(x)
    B1 = t / 2 - T * np.sin(2 * x) / (4 * np.pi)           # int_0^t b1
    B2 = T / (3 * np.pi) * np.sin(x) ** 3                   # int_0^t b2
    int_B2 = 4 * T**2 / (9 * np.pi**2)                      # int_0^T B2
    a = -impulse_target[-1] / B1[-1]                        # zero net impulse: h(T) = 0
    # Zero net displacement to first order: int_0^T h dt = 0 (h = A0 nu); the loop below fixes the rest.
    c = -(_integrate_samples(t, impulse_target)[-1] + a * T**2 / 4) / int_B2
    A0 = momentum_matrix(model, np.zeros(6))[0]

    pose = np.zeros((n, 6))
    iterations = 0
    for outer in range(max_iter):
        momentum_hist = -(impulse_target + B1[:, None] * a + B2[:, None] * c)
        for _ in range(max_iter):
            iterations += 1
            twist = _chunked(lambda q, h: np.linalg.solve(momentum_matrix(model, q), h[..., None])[..., 0],
                             n, pose, momentum_hist)
            rate = _chunked(pose_rate_from_twist, n, pose, twist)
            new_pose = _integrate_samples(t, rate)
            change = np.max(np.abs(new_pose - pose))
            pose = new_pose
            if progress is not None:
                progress(f"iteration {iterations}: pose change {change:.3g}")
            if change <= tol * max(np.max(np.abs(pose)), 1e-300):
                break
        else:
            raise MicrovibError(f"exact planning did not converge in {max_iter} iterations "
                                f"(last pose change {change:.3g}); the motion is too large for the model")
        final = pose[-1]
        scale = max(np.max(np.abs(pose)), 1e-300)
        if np.max(np.abs(final)) <= 1e-9 * scale or outer == max_iter - 1:
            break
        # Zero net displacement: the b2 term moves the end pose by -A0^-1 c int_B2 (to first order).
        c = c + A0 @ final / int_B2

    correction = b1[:, None] * a + b2[:, None] * c
    w_total = w_target + correction
    twist_rate = _chunked(
        lambda q, v, w: np.linalg.solve(momentum_matrix(model, q),
                                        (base_wrench(model, q, v, np.zeros_like(v)) - w)[..., None])[..., 0],
        n, pose, twist, w_total)
    both = _chunked(lambda q, v, a_: np.concatenate(inverse_dynamics_and_wrench(model, q, v, a_), axis=1),
                    n, pose, twist, twist_rate)
    forces, wrench = both[:, :6], both[:, 6:]
    peak = np.max(np.abs(w_target), axis=0)
    diagnostics = {
        "iterations": iterations,
        "final_pose": final.tolist(),
        "model_wrench_residual": float(np.max(np.abs(wrench - w_total)) / max(np.max(np.abs(w_total)), 1e-300)),
        "correction_peak": np.max(np.abs(correction), axis=0).tolist(),
        "correction_peak_relative": (np.max(np.abs(correction), axis=0) / np.where(peak > 0, peak, np.inf)).tolist(),
        "correction_band_hz": [0.0, 2.0 / T],
    }
    return Plan(Trajectory(t, pose, twist, twist_rate, forces, wrench), w_target, correction, "exact",
                sample_rate, T, ramp, diagnostics)


def plan_paper(model: Simulator, target, *, sample_rate: float = 20_000.0, duration: float = 1.0,
               ramp: float = 0.1, progress=None) -> Plan:
    """The paper's planning method, as printed (eqs. 61-72), kept as a baseline.

    The platform acceleration is the target through the constant
    small-motion matrix (eq. 70, ``Theta`` at the nominal pose); velocity and
    pose are its first and second time integrals from zero (eq. 71,
    trapezoidal rule, the angles taken as integrals of ``omega``); the leg
    forces follow from the dynamics (eq. 72). Velocity-product terms of the
    wrench are dropped and nothing keeps the integrals from drifting.
    """
    _check_request(target, sample_rate, duration, ramp)
    t = _time_grid(sample_rate, duration)
    n = t.size
    w_target = _ramped(target, t[-1], ramp)(t)
    accel = np.linalg.solve(wrench_matrix(model), w_target.T).T          # eq. (70)
    twist = cumulative_trapezoid(accel, t, axis=0, initial=0.0)          # eq. (71)
    pose = cumulative_trapezoid(twist, t, axis=0, initial=0.0)
    both = _chunked(lambda q, v, a_: np.concatenate(inverse_dynamics_and_wrench(model, q, v, a_), axis=1),
                    n, pose, twist, accel)                                                   # eq. (72)
    forces, wrench = both[:, :6], both[:, 6:]
    diagnostics = {"final_pose": pose[-1].tolist(), "final_twist": twist[-1].tolist()}
    return Plan(Trajectory(t, pose, twist, accel, forces, wrench), w_target, np.zeros_like(w_target),
                "paper", sample_rate, t[-1], ramp, diagnostics)


def frequency_response(model: Simulator, frequencies) -> np.ndarray:
    """Small-motion frequency response from leg forces to base wrench, shape (k, 6, 6), complex.

    About the nominal pose, ``M x'' + C x' + K x = J^T F`` (eqs. 43, 48) and
    the wrench is ``wrench_matrix @ x''``, so
    ``G(w) = -w^2 Theta (K - w^2 M + i w C)^-1 J^T`` with
    ``Theta = wrench_matrix(model)``. Phasor convention: ``x(t) = Im(X e^{i w t})``.
    """
    freqs = np.atleast_1d(np.asarray(frequencies, dtype=float))
    w = 2 * np.pi * freqs[:, None, None]
    M = mass_matrix(model, np.zeros(6))[0]
    K, C = stiffness_matrix(model), damping_matrix(model)
    J = leg_jacobian(model, np.zeros(6))[0]
    dynamic = K[None] - w**2 * M[None] + 1j * w * C[None]
    return -(w**2) * wrench_matrix(model)[None] @ np.linalg.solve(dynamic, np.broadcast_to(J.T, dynamic.shape))


def plan_frequency_domain(model: Simulator, target: ToneTable, *, sample_rate: float = 20_000.0,
                          duration: float = 1.0, ramp: float = 0.1, progress=None) -> Plan:
    """Steady-state drive of a tone table from the linear frequency response.

    Each tone's leg-force phasor is ``G(f)^-1 W``; the drive is their sum
    under the ramp envelope. Valid for small motions; it ignores the ramps'
    transients and the velocity-product terms.
    """
    if not isinstance(target, ToneTable):
        raise MicrovibError("frequency-domain planning needs a tone table target")
    _check_request(target, sample_rate, duration, ramp)
    t = _time_grid(sample_rate, duration)
    env = raised_cosine_envelope(t, t[-1], ramp)
    G = frequency_response(model, target.frequencies)
    phasors = target.amplitudes * np.exp(1j * target.phases)              # W = Im(phasor e^{iwt})
    force_phasors = np.linalg.solve(G, phasors[..., None])[..., 0]
    forces = env[:, None] * np.imag(np.exp(2j * np.pi * target.frequencies[None, :, None] * t[:, None, None])
                                    * force_phasors[None]).sum(axis=1)
    w_target = _ramped(target, t[-1], ramp)(t)
    zeros = np.zeros_like(forces)
    return Plan(Trajectory(t, zeros, zeros, zeros, forces, w_target), w_target, zeros, "frf",
                sample_rate, t[-1], ramp, {})


def check_limits(model: Simulator, plan: Plan, frequencies=None) -> None:
    """Raise :class:`LimitError` naming leg, time and driving frequency if a limit is exceeded.

    The driving frequency is the target tone (from ``frequencies`` [Hz], when
    given) with the largest amplitude in the offending signal, else the peak
    of its spectrum.
    """
    checks = []
    if model.max_force is not None:
        checks.append(("force", model.max_force, "N", plan.leg_forces))
    if model.max_stroke is not None:
        tr = plan.trajectory
        lengths = _chunked(lambda q: platform_kinematics(model, q).leg_lengths, tr.pose.shape[0], tr.pose)
        checks.append(("stroke", model.max_stroke, "m", lengths - model.nominal_leg_lengths))
    for name, limit, unit, signal in checks:
        peak = np.max(np.abs(signal), axis=0)
        leg = int(np.argmax(peak / limit))
        if peak[leg] > limit:
            k = int(np.argmax(np.abs(signal[:, leg])))
            if frequencies is not None and len(frequencies):
                from .spectrum import extract_tones
                phasors = extract_tones(plan.time, signal[:, leg:leg + 1], np.asarray(frequencies))
                f_peak = float(np.asarray(frequencies)[int(np.argmax(np.abs(phasors[:, 0])))])
            else:
                spectrum = np.abs(np.fft.rfft(signal[:, leg]))
                freqs = np.fft.rfftfreq(signal.shape[0], 1.0 / plan.sample_rate)
                f_peak = freqs[1 + int(np.argmax(spectrum[1:]))]
            raise LimitError(f"leg {leg + 1} exceeds max_{name} = {limit:g} {unit}: peak {peak[leg]:.4g} {unit} "
                             f"at t = {plan.time[k]:.6f} s, driven mostly by {f_peak:.4g} Hz")


def compensate_zero_order_hold(forces: np.ndarray, sample_rate: float) -> np.ndarray:
    """Pre-distort a drive for hardware that holds each sample (a DAC's zero-order hold).

    A zero-order hold passes a tone at ``f`` with gain ``sinc(f/fs)`` and a
    lag of half a sample, ``H(f) = sinc(f/fs) exp(-i pi f/fs)``; dividing the
    drive's spectrum by ``H`` makes the held signal's baseband content equal
    the plan. The drive starts and ends at rest, so the FFT's periodic
    extension adds no jump.

    Parameters
    ----------
    forces : ndarray, shape (n, 6)
        [N]
    sample_rate : float
        [Hz]
    """
    n = forces.shape[0]
    spectrum = np.fft.rfft(forces, axis=0)
    f = np.fft.rfftfreq(n, 1.0 / sample_rate)
    hold = np.sinc(f / sample_rate) * np.exp(-1j * np.pi * f / sample_rate)
    return np.fft.irfft(spectrum / hold[:, None], n=n, axis=0)
