"""Time simulation: the full nonlinear forward dynamics from actuator forces.

How a sampled drive is read between its samples
------------------------------------------------
A drive is a table of leg forces at uniformly spaced times. Everywhere a
drive is read between samples (:func:`simulate` here and the engine
verification in :mod:`microvib.machine.engine`) it is reconstructed by the same rule,
:class:`DriveSignal`: a quintic interpolating spline through the samples
(``scipy.interpolate.make_interp_spline``, ``k=5``). It passes through every
sample; for a tone at ``f`` sampled at ``fs`` its amplitude error is of
order ``(2 pi f / fs)^6``: below 1e-8 at 250 Hz and 20 kHz, where linear
interpolation loses 5e-4 and a zero-order hold 3e-4 with a half-sample lag.
Hardware that holds each sample (a DAC's zero-order hold) sees a different
signal; :func:`microvib.planning.compensate_zero_order_hold` pre-distorts a
plan for it.

Two integrators
---------------
``fixed`` (the default): classical RK4 compiled in :mod:`microvib.mechanics.compiled`,
``substeps`` steps per sample interval, the forces read from the spline at
every half step. The forward dynamics ``Phi(q) dnu/dt = F - bias(q, nu)``
would cost seven Newton-Euler passes a stage if ``Phi`` (the mass matrix in
leg-force space) were built each time; it depends on the pose only, and a
micro-vibration pose hardly moves, so it is rebuilt only when the pose has
moved by 1e-5 (translation over the shortest leg, rotation in rad) since it
last was. Between rebuilds each stage takes one Newton step from the
previous stage's ``dnu/dt``: one Newton-Euler pass gives the exact forces of
that guess, the stored factors solve for the remaining force error, and what
is left is second order (``1e-5`` times the change of ``dnu/dt`` between
stages). The wrench, affine in ``dnu/dt`` as well, is corrected the same way,
so a step costs about four passes. On Table 4 at 20 kHz the wrench stays
within 2e-8 of the reference integrator's peak (tests hold it to 1e-6).
``reference``: adaptive DOP853 through scipy at ``rtol`` 1e-12, one Python
call per stage, some fifty times slower; the accurate reference.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp
from scipy.interpolate import make_interp_spline

from . import compiled
from ..errors import MicrovibError, RequestError
from .kinematics import as_samples
from .model import MAX_ROTATION, Simulator

#: RK4 steps per drive sample interval of the fixed-step integrator (the default of :func:`simulate`).
FIXED_SUBSTEPS = 1

#: ``progress(t)``: the integrator's time [s] after each piece of a simulation.
TimeProgress = Callable[[float], None]


class DriveSignal:
    """Leg forces read between samples by quintic spline interpolation.

    Parameters
    ----------
    time : ndarray, shape (n,)
        Uniform sample times. [s]
    forces : ndarray, shape (n, 6)
        Leg forces at those times. [N]
    """

    SPLINE_ORDER = 5

    def __init__(self, time: np.ndarray, forces: np.ndarray):
        self.time = np.asarray(time, dtype=float)
        self.forces = as_samples(forces, 6, "forces")
        if self.time.ndim != 1 or self.time.shape[0] != self.forces.shape[0]:
            raise ValueError(f"time must have shape ({self.forces.shape[0]},), got {self.time.shape}")
        k = min(self.SPLINE_ORDER, len(self.time) - 1)
        if k < 1:
            raise ValueError("a drive needs at least two samples")
        self._spline = make_interp_spline(self.time, self.forces, k=k, axis=0)

    def __call__(self, t) -> np.ndarray:
        """Forces at time(s) ``t``, shape ``np.shape(t) + (6,)``; zero outside the drive."""
        t = np.asarray(t, dtype=float)
        out = self._spline(np.clip(t, self.time[0], self.time[-1]))
        outside = (t < self.time[0]) | (t > self.time[-1])
        return np.where(outside[..., None], 0.0, out)

    def scaled(self, gain) -> "DriveSignal":
        """The same reading of the samples times ``gain`` (6,)."""
        return DriveSignal(self.time, self.forces * gain)


class HeldDrive:
    """Leg forces held from each sample to the next (a DAC's zero-order hold), as hardware plays a drive.

    Between ``time[k]`` and ``time[k + 1]`` the force is ``forces[k]``; a tone
    at ``f`` sampled at ``fs`` is passed with ``sinc(f/fs) exp(-i pi f/fs)``
    plus images about the multiples of ``fs``. Zero outside the drive.
    """

    def __init__(self, time: np.ndarray, forces: np.ndarray):
        self.time = np.asarray(time, dtype=float)
        self.forces = as_samples(forces, 6, "forces")
        if self.time.ndim != 1 or self.time.shape[0] != self.forces.shape[0] or self.time.size < 2:
            raise ValueError(f"time must have shape ({self.forces.shape[0]},) with two samples or more")
        self.dt = float(self.time[1] - self.time[0])

    def __call__(self, t) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        k = np.floor((t - self.time[0]) / self.dt + 1e-9).astype(int)
        inside = (k >= 0) & (k < self.time.size)
        return np.where(inside[..., None], self.forces[np.clip(k, 0, self.time.size - 1)], 0.0)

    def scaled(self, gain) -> "HeldDrive":
        """The same hold of the samples times ``gain`` (6,)."""
        return HeldDrive(self.time, self.forces * gain)


@dataclass(frozen=True)
class Trajectory:
    """A simulated or planned motion with its forces and base wrench, leading sample axis."""

    time: np.ndarray        #: (n,) [s]
    pose: np.ndarray        #: (n, 6) [m, rad]
    twist: np.ndarray       #: (n, 6) [m/s, rad/s]
    twist_rate: np.ndarray  #: (n, 6) [m/s^2, rad/s^2]
    leg_forces: np.ndarray  #: (n, 6) [N]
    wrench: np.ndarray      #: (n, 6) wrench on the mount about the mount point [N, N m]
    coil_current: np.ndarray | None = None   #: (n, 6) coil currents [A], for a model with actuators

    def __getitem__(self, samples) -> "Trajectory":
        """The samples ``samples`` (a slice or index array) of every field."""
        return Trajectory(*(None if getattr(self, f.name) is None else getattr(self, f.name)[samples]
                            for f in dataclasses.fields(self)))

    @classmethod
    def concatenate(cls, parts) -> "Trajectory":
        """Consecutive pieces (chunks, blocks) joined along the sample axis."""
        parts = list(parts)
        return cls(*(None if getattr(parts[0], f.name) is None else
                     np.concatenate([getattr(p, f.name) for p in parts]) for f in dataclasses.fields(cls)))


def simulate(model: Simulator, force: Callable[[float], np.ndarray], time: np.ndarray, *, initial_pose=None,
             initial_twist=None, integrator: str = "fixed", substeps: int = FIXED_SUBSTEPS, rtol: float = 1e-12,
             atol: float = 1e-16, max_step: float | None = None, progress: TimeProgress | None = None,
             carry: compiled.FixedStepState | None = None, initial_current=None) -> Trajectory:
    """Integrate the nonlinear equations of motion under given leg forces.

    Parameters
    ----------
    force : callable
        ``force(t) -> (6,)`` leg forces at time ``t`` [N]; a
        :class:`DriveSignal` (or :class:`HeldDrive`) for a sampled drive. For
        a model with ``actuators`` these are the six amplifier commands [V]
        (:mod:`microvib.mechanics.actuators`): the coils' currents are integrated with
        the motion, and the legs push with ``K i``.
    time : ndarray, shape (n,)
        Output times, increasing; integration starts at ``time[0]``. [s]
    initial_pose, initial_twist : ndarray, shape (6,), optional
        Start state; rest at the nominal pose by default.
    integrator : {"fixed", "reference"}
        ``fixed`` (default): compiled classical RK4 with ``substeps`` steps per
        sample interval on uniform ``time``, the forces read at every half
        step, the mass matrix reused while the pose moves less than 1e-5 (see
        the module docstring); about 50 times faster than ``reference`` and
        within 2e-8 of its wrench peak on Table 4 at 20 kHz. ``reference``:
        adaptive DOP853 through scipy at ``rtol``, ``atol``.
    substeps : int
        RK4 steps per sample interval (fixed integrator).
    carry : compiled.FixedStepState, optional
        The fixed integrator's own state, continued from an earlier piece of
        the same run and updated (:func:`simulate_blocks` uses it).
    initial_current : ndarray, shape (6,), optional
        Coil currents at the start (actuators; zero by default). [A]
    rtol, atol : float
        Tolerances of the reference integrator (DOP853) on the state ``[q, nu]``.
    max_step : float, optional
        Largest step of the reference integrator [s]; unbounded by default.
    progress : callable, optional
        Called as ``progress(t)`` with the integrator time after each chunk.

    Returns
    -------
    Trajectory
        State at ``time`` with the leg forces there and the resulting base wrench.
    """
    time = np.asarray(time, dtype=float)
    q0 = np.zeros(6) if initial_pose is None else np.asarray(initial_pose, dtype=float)
    v0 = np.zeros(6) if initial_twist is None else np.asarray(initial_twist, dtype=float)
    if integrator not in ("fixed", "reference"):
        raise RequestError("integrator", f"must be 'fixed' or 'reference', got {integrator!r}")
    y0 = np.concatenate([q0, v0])
    coils = model.actuators
    if coils is None and np.any(model.force_gain != 1.0):
        force = _scaled(force, model.force_gain)            # the legs give force_gain times the command
    if coils is not None and coils.amplifier == "current" and coils.current_bandwidth is None:
        force = _scaled(force, coils.force_constant * coils.amplifier_gain)    # an ideal current amp: F = K G u
        coils = None
    if coils is not None:
        i0 = np.zeros(6) if initial_current is None else np.asarray(initial_current, dtype=float)
        if integrator == "fixed":
            if carry is None:
                carry = compiled.FixedStepState()
                carry.current[:] = i0
            state, twist_rate, wrench, current = _integrate_fixed(model, force, time, y0, substeps, progress,
                                                                  carry, coils)
        else:
            state, current = _integrate_reference_coils(model, coils, force, time, y0, i0, rtol, atol, max_step)
        pose, twist = state[:, :6], state[:, 6:]
        forces = current * coils.force_constant
        if integrator == "reference":
            twist_rate = compiled.twist_rate_for_forces(model, pose, twist, forces)
            _, wrench = compiled.inverse_dynamics_and_wrench(model, pose, twist, twist_rate)
        return Trajectory(time, pose, twist, twist_rate, forces, wrench, current)
    forces = np.asarray(force(time) if isinstance(force, (DriveSignal, HeldDrive))
                        else np.stack([force(t) for t in time]), dtype=float)
    if integrator == "fixed":
        state, twist_rate, wrench = _integrate_fixed(model, force, time, y0, substeps, progress, carry)
        pose, twist = state[:, :6], state[:, 6:]
    else:
        state = _integrate_reference(model, force, time, y0, rtol, atol, max_step, progress)
        pose, twist = state[:, :6], state[:, 6:]
        twist_rate = compiled.twist_rate_for_forces(model, pose, twist, forces)
        _, wrench = compiled.inverse_dynamics_and_wrench(model, pose, twist, twist_rate)
    current = None if model.actuators is None else forces / model.actuators.force_constant
    return Trajectory(time, pose, twist, twist_rate, forces, wrench, current)


def _scaled(drive, gain):
    """``drive`` times ``gain`` (6,), of the same kind (a spline or a hold of scaled samples, or a callable)."""
    if isinstance(drive, (DriveSignal, HeldDrive)):
        return drive.scaled(gain)
    return lambda t: np.asarray(drive(t), dtype=float) * gain


def _integrate_reference_coils(model, coils, command, time, y0, i0, rtol, atol, max_step):
    """States (n, 12) and coil currents (n, 6) by DOP853 on ``[q, nu, i]`` (18 states) under amplifier commands."""
    packed = compiled.model_arrays(model)

    def rhs(t, y):
        u = np.asarray(command(t), dtype=float).reshape(6)
        current = y[12:]
        leg_rate = compiled.leg_motion(model, y[None, :6], y[None, 6:12])[1][0]
        mechanical = compiled.state_derivative(packed, y[:12], coils.force_constant * current)
        return np.concatenate([mechanical, coils.current_rate(u, current, leg_rate)])
    sol = solve_ivp(rhs, (time[0], time[-1]), np.concatenate([y0, i0]), method="DOP853", t_eval=time, rtol=rtol,
                    atol=atol, max_step=np.inf if max_step is None else max_step)
    if not sol.success or not np.all(np.isfinite(sol.y)):
        raise MicrovibError(f"the simulation failed: {sol.message}")
    return sol.y[:12].T, sol.y[12:].T


def _integrate_reference(model, force, time, y0, rtol, atol, max_step, progress) -> np.ndarray:
    """States (n, 12) at ``time`` by adaptive DOP853 (scipy), stopped where the motion leaves the model's range."""
    q0, v0 = y0[:6], y0[6:]
    if max_step is None:
        max_step = np.inf

    packed = compiled.model_arrays(model)

    def rhs(t, y):
        return compiled.state_derivative(packed, y, np.asarray(force(t), dtype=float))

    translation_limit = model.max_translation

    def within_range(t, y):     # > 0 while the motion stays a micro-motion; a zero stops the integration
        return min(translation_limit - np.max(np.abs(y[:3])), MAX_ROTATION - np.max(np.abs(y[3:6])))
    within_range.terminal = True

    states = [np.concatenate([q0, v0])[None, :]]
    # Integrate in chunks so that progress can be reported and memory stays bounded.
    chunk = max(2, min(time.size, 2000))
    start = 0
    y = states[0][0]
    while start < time.size - 1:
        stop = min(start + chunk, time.size - 1)
        sol = solve_ivp(rhs, (time[start], time[stop]), y, method="DOP853", t_eval=time[start + 1:stop + 1],
                        rtol=rtol, atol=atol, max_step=max_step, events=within_range)
        if sol.status == 1:
            raise MicrovibError(f"the drive moves the platform beyond {translation_limit:.3g} m or {MAX_ROTATION:g} "
                                f"rad by t = {sol.t_events[0][0]:.6g} s: it is far too large for the model")
        if not sol.success or not np.all(np.isfinite(sol.y)):
            raise MicrovibError(f"the simulation failed after t = {sol.t[-1] if sol.t.size else time[start]:.6g} s: "
                                f"{sol.message}")
        states.append(sol.y.T)
        y = sol.y[:, -1]
        start = stop
        if progress is not None:
            progress(time[stop])
    return np.concatenate(states)[: time.size]


def _integrate_fixed(model, force, time, y0, substeps, progress, carry=None, coils=None):
    """States (n, 12) at uniform ``time`` by compiled RK4, ``substeps`` steps per sample interval.

    The forces are read at every half step (``force`` on that grid, the
    quintic spline of a sampled drive), so RK4 sees the same drive as the
    reference integrator. The states are then checked: a non-finite state or
    one outside the model's range is an error naming the time.
    """
    if time.size < 2:
        state = y0[None, :].copy()
        push = (np.asarray(force(time), dtype=float).reshape(1, 6) if coils is None
                else (carry.current * coils.force_constant)[None])
        rate = compiled.twist_rate_for_forces(model, state[:, :6], state[:, 6:], push)
        wrench = compiled.inverse_dynamics_and_wrench(model, state[:, :6], state[:, 6:], rate)[1]
        return (state, rate, wrench) if coils is None else (state, rate, wrench, carry.current[None].copy())
    dt = np.diff(time)
    if np.any(np.abs(dt - dt[0]) > 1e-6 * dt[0]):
        raise RequestError("time", "the fixed-step integrator needs uniform sample times; use the reference one")
    if not (isinstance(substeps, (int, np.integer)) and substeps >= 1):
        raise RequestError("substeps", f"must be a whole number >= 1, got {substeps!r}")
    step = float(time[-1] - time[0]) / ((time.size - 1) * substeps)
    half = time[0] + 0.5 * step * np.arange(2 * substeps * (time.size - 1) + 1)
    half[-1] = time[-1]
    forces = np.asarray(force(half) if isinstance(force, (DriveSignal, HeldDrive))
                        else np.stack([force(t) for t in half]), dtype=float)
    held = isinstance(force, HeldDrive)
    if held and not np.isclose(force.dt, step * substeps, rtol=1e-9):
        raise RequestError("time", "a held drive is simulated on its own sample times")
    try:
        results = compiled.integrate_fixed_step(model, y0, forces, step, substeps, carry=carry, held=held,
                                                actuators=coils)
    except (ZeroDivisionError, FloatingPointError):     # the kernel's solve met a singular pose: far out of range
        raise MicrovibError(f"the drive moves the platform beyond {model.max_translation:.3g} m or "
                            f"{MAX_ROTATION:g} rad (the integration broke down): it is far too large for the "
                            "model") from None
    state = results[0]
    translation = np.max(np.abs(state[:, :3]), axis=1)
    rotation = np.max(np.abs(state[:, 3:6]), axis=1)
    bad = np.nonzero(~np.all(np.isfinite(state), axis=1) | ~(translation <= model.max_translation)
                     | ~(rotation <= MAX_ROTATION))[0]
    if bad.size:
        raise MicrovibError(f"the drive moves the platform beyond {model.max_translation:.3g} m or {MAX_ROTATION:g} "
                            f"rad by t = {time[bad[0]]:.6g} s: it is far too large for the model")
    if progress is not None:
        progress(time[-1])
    return results


#: Drive samples taken from each neighbouring block into a block's own spline.
#: The quintic interpolating spline's response to a change at one sample
#: decays by a factor of about 0.43 per sample, so 64 samples make the
#: block's spline equal to the whole drive's to rounding.
SPLINE_HALO = 64


def drive_blocks(blocks):
    """Each block of a drive with the reader for it: ``(time (m,), forces (m, 6), DriveSignal, last)``.

    The :class:`DriveSignal` is a quintic spline over the block and
    :data:`SPLINE_HALO` samples of each neighbouring block, so that reading
    the drive block by block gives what the whole drive's spline gives, to
    rounding. ``last`` is true for the final block.
    """
    pieces = iter(blocks)
    current = next(pieces, None)
    before_t, before_f = np.zeros(0), np.zeros((0, 6))
    while current is not None:
        following = next(pieces, None)
        t, f = np.asarray(current[0], dtype=float), as_samples(current[1], 6, "forces")
        after_t, after_f = (np.zeros(0), np.zeros((0, 6))) if following is None else (
            np.asarray(following[0][:SPLINE_HALO], dtype=float), as_samples(following[1], 6, "forces")[:SPLINE_HALO])
        yield t, f, DriveSignal(np.concatenate([before_t, t, after_t]), np.concatenate([before_f, f, after_f])), \
            following is None
        before_t, before_f = t[-SPLINE_HALO:], f[-SPLINE_HALO:]
        current = following


def simulate_blocks(model: Simulator, blocks: Iterable[tuple[np.ndarray, np.ndarray]], *, integrator: str = "fixed",
                    rtol: float = 1e-12, atol: float = 1e-16,
                    progress: TimeProgress | None = None) -> Iterator[Trajectory]:
    """Simulate from rest under a drive that arrives in consecutive blocks; yield each block's trajectory.

    Memory stays bounded by the block size whatever the drive's length.

    Parameters
    ----------
    blocks : iterable of (times (m,), forces (m, 6))
        Consecutive pieces of one uniformly sampled drive, e.g.
        :meth:`microvib.files.SeriesReader.blocks`. [s], [N]
    integrator, rtol, atol : str, float, float
        As for :func:`simulate`.
    progress : callable, optional
        ``progress(t)`` with the integrator time.

    Yields
    ------
    Trajectory
        The motion and base wrench at the samples of each block, the same
        (to the integrator's tolerance) as :func:`simulate` on the whole
        drive (the drive is read as :func:`drive_blocks` says).
    """
    state, current = np.zeros(12), None
    t_end = None
    carry = compiled.FixedStepState() if integrator == "fixed" else None
    for t, _, drive, _ in drive_blocks(blocks):
        times = t if t_end is None else np.concatenate([[t_end], t])
        piece = simulate(model, drive, times, initial_pose=state[:6], initial_twist=state[6:], integrator=integrator,
                         rtol=rtol, atol=atol, carry=carry, initial_current=current, progress=progress)
        if t_end is not None:
            piece = piece[1:]
        yield piece
        state = np.concatenate([piece.pose[-1], piece.twist[-1]])
        current = None if piece.coil_current is None else piece.coil_current[-1]
        t_end = t[-1]
