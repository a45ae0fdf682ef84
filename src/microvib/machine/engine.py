"""Independent verification in MuJoCo (the paper's ADAMS/NASTRAN role).

The engine shares nothing with :mod:`microvib.mechanics.dynamics` but the model
file: it gets a closed-loop multibody model built from the same
:class:`~microvib.mechanics.model.Simulator` and integrates its own equations.

Engine model
------------
* A static ``mount`` body at the mount point ``O``; everything else is in
  its subtree, so the engine's own force and torque sensors on the mount
  measure the total load that the mechanism puts on it.
* Per leg: lower part on a universal joint (two hinges, the first about the
  base-fixed axis ``Simulator.ujoint_axes``, the second perpendicular to it
  and to the leg) -> upper part on a slide along the leg, with the membrane
  spring (``stiffness``), damper (``damping``) and a motor (the actuator
  force, positive extending).
* The platform on three slides and a ball joint at the origin of {P}.
* Loops closed by ``connect`` equality constraints at the spherical joints.
* No gravity, no contacts. Each part's axial inertia, zero in our model, is
  1e-9 of its transverse inertia (the engine needs a positive inertia).

Settings that matter (measured, see the README): constraint impedance at
its maximum (``solimp`` 0.9999) and ``solref`` time constant ``2 dt``;
joint positions written at full precision; RK4 with the control evaluated
at every stage by a control callback, reading the drive between samples by
the same quintic spline as :func:`microvib.mechanics.simulation.simulate`.

Requires the optional extra: ``pip install microvib[verify]``.
"""

from __future__ import annotations

import time as _time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass

import numpy as np

from ..errors import EngineError, EngineMissing, MicrovibError
from ..mechanics.model import N_LEGS, Simulator
from ..mechanics.modes import Modes

AXIAL_INERTIA_FRACTION = 1e-9
SOLIMP = (0.9999, 0.9999, 0.001, 0.5, 2.0)
#: Largest gap [m] of a spherical joint accepted in a run: a run whose loops open further has failed. Sound
#: runs of micro-vibration drives stay below 1e-10 m (1.5e-11 m for Table 4).
MAX_CONSTRAINT_GAP = 1e-6

#: ``progress(done)``: drive samples run so far.
SampleProgress = Callable[[int], None]


def _mujoco():
    try:
        import mujoco
    except ImportError:
        raise EngineMissing("the MuJoCo engine is not installed: pip install 'microvib[verify]'") from None
    return mujoco


def _f(x) -> str:
    return " ".join(repr(float(v)) for v in np.atleast_1d(x))


def _leg_frame(model: Simulator, i: int) -> np.ndarray:
    """Rotation from the leg frame (x = first U-joint axis, z = leg axis) to {B}, shape (3, 3)."""
    z = model.nominal_leg_vectors[i] / model.nominal_leg_lengths[i]
    x = np.asarray(model.ujoint_axes[i], dtype=float)
    x = x - z * (x @ z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def _quat(R: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation
    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return np.array([w, x, y, z])


def _actuator_xml(model: Simulator, i: int) -> str:
    """Leg ``i``'s actuator: a motor (force drives, ideal current amplifiers) or a first-order filter whose
    activation is the coil current (a current amplifier's loop, a voltage amplifier's L/R), pushing with K i."""
    coils = model.actuators
    if coils is None:
        return f'    <motor name="f{i + 1}" joint="s{i + 1}" gear="1"/>'
    K = float(coils.force_constant[i])
    if coils.amplifier == "current" and coils.current_bandwidth is None:
        return f'    <motor name="f{i + 1}" joint="s{i + 1}" gear="{K * float(coils.amplifier_gain[i])!r}"/>'
    tau = (float(coils.inductance[i] / coils.resistance[i]) if coils.amplifier == "voltage"
           else 1.0 / (2 * np.pi * coils.current_bandwidth))
    return (f'    <general name="f{i + 1}" joint="s{i + 1}" dyntype="filter" dynprm="{tau!r}" gaintype="fixed" '
            f'gainprm="{K!r}" biastype="none"/>')


def coil_control(model: Simulator):
    """``(scale, velocity_gain)`` (6,) each: the engine's control is ``scale u - velocity_gain v``.

    For a filter actuator ``act' = (ctrl - act) / tau`` with ``act = i``: a current amplifier's loop wants
    ``ctrl = G u``; a voltage amplifier's coil, ``L di/dt = G u - R i - K v``, wants ``ctrl = (G u - K v) / R``
    with ``tau = L / R``. Motors take ``u`` (their gear holds ``K G``) or the leg force (times ``force_gain``).
    """
    coils = model.actuators
    if coils is None:                    # leg-force commands: the legs give force_gain times them
        return np.array(model.force_gain), np.zeros(6)
    if coils.amplifier == "current" and coils.current_bandwidth is None:
        return np.ones(6), np.zeros(6)
    if coils.amplifier == "current":
        return np.asarray(coils.amplifier_gain, dtype=float), np.zeros(6)
    return coils.amplifier_gain / coils.resistance, coils.force_constant / coils.resistance


def mjcf(model: Simulator, timestep: float) -> str:
    """The MJCF text of the engine model of ``model`` for integrator step ``timestep`` [s]."""
    O = model.mount_point
    I = model.platform_inertia
    solref = f"{2 * timestep!r} 1"
    solimp = _f(SOLIMP)
    legs, eqs, acts = [], [], []
    for i in range(N_LEGS):
        L = float(model.nominal_leg_lengths[i])
        R = _leg_frame(model, i)
        lower = (model.lower_inertia, model.lower_inertia, max(AXIAL_INERTIA_FRACTION * model.lower_inertia, 1e-15))
        upper = (model.upper_inertia, model.upper_inertia, max(AXIAL_INERTIA_FRACTION * model.upper_inertia, 1e-15))
        legs.append(f"""
      <body name="lower{i + 1}" pos="{_f(model.base_joints[i] - O)}" quat="{_f(_quat(R))}">
        <joint name="u{i + 1}a" type="hinge" axis="1 0 0"/>
        <joint name="u{i + 1}b" type="hinge" axis="0 1 0"/>
        <inertial pos="0 0 {model.lower_com!r}" mass="{model.lower_mass!r}" diaginertia="{_f(lower)}"/>
        <body name="upper{i + 1}">
          <joint name="s{i + 1}" type="slide" axis="0 0 1" stiffness="{model.stiffness!r}" damping="{model.damping!r}"/>
          <inertial pos="0 0 {L - model.upper_com!r}" mass="{model.upper_mass!r}" diaginertia="{_f(upper)}"/>
        </body>
      </body>""")
        eqs.append(f'    <connect name="p{i + 1}" body1="upper{i + 1}" body2="platform" anchor="0 0 {L!r}" '
                   f'solref="{solref}" solimp="{solimp}"/>')
        acts.append(_actuator_xml(model, i))
    return f"""<mujoco model="microvib simulator">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{timestep!r}" gravity="0 0 0" integrator="RK4">
    <flag contact="disable"/>
  </option>
  <worldbody>
    <body name="mount" pos="{_f(O)}">
      <site name="mount"/>
      <body name="platform" pos="{_f(model.platform_origin - O)}">
        <joint name="px" type="slide" axis="1 0 0"/>
        <joint name="py" type="slide" axis="0 1 0"/>
        <joint name="pz" type="slide" axis="0 0 1"/>
        <joint name="prot" type="ball"/>
        <inertial pos="{_f(model.platform_com)}" mass="{model.platform_mass!r}"
                  fullinertia="{_f([I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]])}"/>
      </body>{''.join(legs)}
    </body>
  </worldbody>
  <equality>
{chr(10).join(eqs)}
  </equality>
  <actuator>
{chr(10).join(acts)}
  </actuator>
  <sensor>
    <force name="mount_force" site="mount"/>
    <torque name="mount_torque" site="mount"/>
  </sensor>
</mujoco>
"""


def build(model: Simulator, timestep: float = 5e-5):
    """Compiled ``(MjModel, MjData)`` of the engine model."""
    mujoco = _mujoco()
    m = mujoco.MjModel.from_xml_string(mjcf(model, timestep))
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    return m, d


@dataclass(frozen=True)
class EngineRun:
    """An engine run: wrench on the mount at the drive's sample times."""

    time: np.ndarray           #: (n,) [s]
    wrench: np.ndarray         #: (n, 6) [N, N m], same sign as :func:`microvib.mechanics.dynamics.base_wrench`
    pose: np.ndarray           #: (n, 6) platform pose [x, y, z, gamma, beta, alpha] [m, rad], as everywhere
    wall_s: float              #: wall-clock time of the integration [s]
    timestep: float            #: engine step [s]
    max_constraint_violation: float  #: largest spherical-joint gap seen [m]

    @classmethod
    def concatenate(cls, parts) -> "EngineRun":
        """Consecutive block runs joined: samples concatenated, wall times added, the largest gap kept."""
        parts = list(parts)
        return cls(*(np.concatenate([getattr(p, name) for p in parts]) for name in ("time", "wrench", "pose")),
                   sum(p.wall_s for p in parts), parts[0].timestep, max(p.max_constraint_violation for p in parts))

    @property
    def realtime_factor(self) -> float:
        """Simulated seconds per wall-clock second."""
        return float((self.time[-1] - self.time[0]) / self.wall_s)


def run_drive(model: Simulator, time: np.ndarray, forces: np.ndarray, *, samples_per_step: int = 1,
              progress: SampleProgress | None = None) -> EngineRun:
    """Drive the engine's six actuators with a sampled drive from rest; read its mount sensors.

    Parameters
    ----------
    time : ndarray, shape (n,)
        Uniform drive times. [s]
    forces : ndarray, shape (n, 6)
        Leg forces, read between samples by the quintic spline of
        :class:`microvib.mechanics.simulation.DriveSignal`. [N]
    samples_per_step : int
        Drive samples per engine step (1: step = sample period; 2: the RK4
        stages fall on the drive samples).
    progress : callable, optional
        ``progress(n_done)`` in drive samples every 1000 engine steps.

    Returns
    -------
    EngineRun
        The wrench at the drive times (every ``samples_per_step``-th sample
        when that is above 1). For drives too long for memory use
        :func:`run_drive_blocks`.
    """
    return EngineRun.concatenate(run_drive_blocks(model, [(time, forces)], samples_per_step=samples_per_step,
                                                  progress=progress))


def run_drive_blocks(model: Simulator, blocks: Iterable[tuple[np.ndarray, np.ndarray]], *, samples_per_step: int = 1,
                     progress: SampleProgress | None = None) -> Iterator[EngineRun]:
    """:func:`run_drive` on a drive that arrives in consecutive blocks; yields an :class:`EngineRun` per block.

    Memory stays bounded by the block size. Each block reads the drive as
    :func:`microvib.mechanics.simulation.drive_blocks` says, so the result is that of
    the whole drive to rounding.

    Parameters
    ----------
    blocks : iterable of (times (m,), forces (m, 6))
        E.g. :meth:`microvib.files.SeriesReader.blocks`. [s], [N]
    samples_per_step : int
        As for :func:`run_drive`; at most ``SPLINE_HALO``.
    """
    from scipy.spatial.transform import Rotation

    from ..mechanics.simulation import SPLINE_HALO, drive_blocks

    mujoco = _mujoco()
    sps = int(samples_per_step)
    if not 1 <= sps <= SPLINE_HALO:
        raise MicrovibError(f"--samples-per-step must lie in [1, {SPLINE_HALO}], got {samples_per_step!r}")
    offset = 0                         # index of the block's first sample in the whole drive
    m = None
    scale, velocity_gain = coil_control(model)
    back_emf = bool(np.any(velocity_gain))
    t0 = inv_half = first_half = table = ctrl = qvel = slides = None
    emf = np.zeros(N_LEGS)

    def control(_m, _d):
        """Called at every RK4 stage (four times a step), so it makes no new array: the stage's row of the
        drive, already scaled, copied into the engine's controls (less the back-EMF term)."""
        row = table[int((_d.time - t0) * inv_half + 0.5) - first_half]
        if back_emf:              # a voltage amplifier: the coil's back-EMF from the legs' extension rates
            np.take(qvel, slides, out=emf)
            np.multiply(velocity_gain, emf, out=emf)
            np.subtract(row, emf, out=ctrl)
        else:
            ctrl[:] = row

    for t, _, drive, final in drive_blocks(blocks):
        if m is None:
            dt = float(t[1] - t[0]) * sps
            m, d = build(model, dt)
            d.time = t[0]
            t0, inv_half = t[0], 2.0 / dt
            ctrl, qvel = d.ctrl, d.qvel         # views of the engine's own buffers, which never move
            n_eq = 3 * m.neq                # each connect equality is three scalar constraints
            qadr = [m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)] for name in ("px", "prot")]
            slides = np.array([m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"s{i + 1}")]
                               for i in range(N_LEGS)])
        # Engine steps that start on a sample of this block; RK4 reads the drive at t, t + dt/2, t + dt.
        first_step = -(-offset // sps)
        last_step = (offset + t.size - 1) // sps
        steps = np.arange(first_step, last_step + 1)
        first_half = 2 * first_step
        # the control is scale u (- the back-EMF term): scaled here once, the same products as at each stage
        table = scale * drive(t0 + 0.5 * dt * np.arange(2 * first_step, 2 * last_step + 5))
        sensors = np.zeros((steps.size, 6))
        qpos = np.zeros((steps.size, m.nq))
        violation = np.zeros((steps.size, n_eq))
        warnings = []
        previous_handler = mujoco.get_mju_user_warning()
        mujoco.set_mju_user_warning(warnings.append)      # collected, never written to MUJOCO_LOG.TXT
        mujoco.set_mjcb_control(control)
        try:
            start = _time.perf_counter()
            qpos_now, sensors_now = d.qpos, d.sensordata[:6]     # views (the constraints' rows do move)
            forward_at = steps.size - 1 if final else -1
            for k in range(steps.size):
                # mj_step evaluates the sensors at the state it starts from; the very last needs a forward.
                qpos[k] = qpos_now
                if k == forward_at:
                    mujoco.mj_forward(m, d)
                else:
                    mujoco.mj_step(m, d)
                sensors[k] = sensors_now
                violation[k] = d.efc_pos[:n_eq]
                if warnings:
                    qpos, sensors, violation = qpos[:k + 1], sensors[:k + 1], violation[:k + 1]
                    break
                if progress is not None and k % 1000 == 999:
                    progress(offset + (k + 1) * sps)
            wall = _time.perf_counter() - start
        finally:
            mujoco.set_mjcb_control(None)
            mujoco.set_mju_user_warning(previous_handler)
        _check_run(t[steps * sps - offset], warnings, qpos, sensors, violation)
        quat = qpos[:, qadr[1]:qadr[1] + 4]
        # scipy's lower-case "xyz" is extrinsic X-Y-Z, R = Rz(alpha) Ry(beta) Rx(gamma): our fixed angles
        pose = np.concatenate([qpos[:, qadr[0]:qadr[0] + 3],
                               Rotation.from_quat(quat[:, [1, 2, 3, 0]]).as_euler("xyz")], axis=1)
        # The sensors give the load of the world on the mount subtree at the mount site;
        # the wrench ON the mount (our sign) is its negative.
        if progress is not None:
            progress(offset + t.size)
        yield EngineRun(t[steps * sps - offset], -sensors, pose, wall, dt,
                        float(np.abs(violation).max()) if n_eq and steps.size else 0.0)
        offset += t.size


def _check_run(time, warnings, qpos, sensors, violation) -> None:
    """Raise :class:`EngineError` for a failed block: an engine warning, a non-finite state, or an open joint.

    ``time`` (n,) are the step start times; the other arrays hold one row per step.
    """
    if warnings:                # the run stopped at the step that warned: the last row
        raise EngineError(f"the engine run failed at t = {time[len(qpos) - 1]:.6g} s: MuJoCo: {warnings[0].strip()} "
                          "(the drive is too large for the model?)")
    bad = np.argwhere(~np.isfinite(np.concatenate([qpos, sensors], axis=1)))
    if bad.size:
        raise EngineError(f"the engine state is not finite at t = {time[bad[0][0]]:.6g} s")
    if violation.size:
        gap = np.linalg.norm(violation.reshape(violation.shape[0], -1, 3), axis=2)      # (steps, legs)
        k, leg = np.unravel_index(np.argmax(gap), gap.shape)
        if gap[k, leg] > MAX_CONSTRAINT_GAP:
            raise EngineError(f"the engine's spherical joint of leg {leg + 1} opened by {gap[k, leg]:.3g} m at "
                              f"t = {time[k]:.6g} s (more than {MAX_CONSTRAINT_GAP:g} m): the run is not valid")


def engine_modes(model: Simulator) -> Modes:
    """Natural frequencies from the engine's own linearisation (the NASTRAN role).

    At the nominal pose the engine's joint-space mass matrix ``M`` (``mj_fullM``)
    and joint stiffness ``K`` are restricted to the null space of its
    equality-constraint Jacobian (``efc_J``), where the loops stay closed; the
    eigenproblem ``K_r x = w^2 M_r x`` there gives six frequencies.
    Mode shapes are the platform's slide and ball-joint velocities,
    normalised as eq. (74).
    """
    import scipy.linalg

    mujoco = _mujoco()
    m, d = build(model)
    mujoco.mj_forward(m, d)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    K = np.diag(m.jnt_stiffness[m.dof_jntid])
    J = np.asarray(d.efc_J).reshape(d.nefc, m.nv)[: d.ne]
    N = scipy.linalg.null_space(J)
    if N.shape[1] != 6:
        raise MicrovibError(f"engine model has {N.shape[1]} free degrees of freedom, expected 6")
    Mr, Kr = N.T @ M @ N, N.T @ K @ N
    eigvals, vecs = scipy.linalg.eigh(Kr, Mr)
    freqs = np.sqrt(np.clip(eigvals, 0, None)) / (2 * np.pi)
    platform = N[:6] @ vecs                         # px, py, pz, then the ball's angular velocity
    from ..mechanics.modes import _align_degenerate
    shapes = _align_degenerate(platform, np.eye(6), freqs)

    def energy_share(shapes):       # kinetic-energy share of each platform coordinate, through the full engine M
        full = N @ np.linalg.lstsq(N[:6], shapes, rcond=None)[0]
        energy = np.abs(np.stack([full[:, j] * (M @ full[:, j]) for j in range(6)], axis=1)[:6])
        return energy / energy.sum(axis=0)
    return Modes.from_shapes(freqs, shapes, energy_share)


def engine_state(model: Simulator, pose) -> np.ndarray:
    """Engine joint positions ``qpos`` (n, nq) for platform poses (n, 6), legs closed on the platform.

    Platform slides from the translation, ball quaternion from ``R``; per leg
    the two universal-joint angles ``(a, b)`` with leg axis
    ``R_leg Rx(a) Ry(b) e_z`` and the slide from the length change.
    """
    from scipy.spatial.transform import Rotation

    from ..mechanics.kinematics import as_samples, platform_kinematics, rotation_matrix

    pose = as_samples(pose, 6, "pose")
    kin = platform_kinematics(model, pose)
    n = pose.shape[0]
    qpos = np.zeros((n, 7 + 3 * N_LEGS))
    qpos[:, :3] = pose[:, :3]
    xyzw = Rotation.from_matrix(rotation_matrix(pose[:, 3:])).as_quat()
    qpos[:, 3:7] = xyzw[:, [3, 0, 1, 2]]
    for i in range(N_LEGS):
        local = kin.leg_axes[:, i] @ _leg_frame(model, i)
        qpos[:, 7 + 3 * i] = np.arctan2(-local[:, 1], local[:, 2])
        qpos[:, 8 + 3 * i] = np.arcsin(np.clip(local[:, 0], -1, 1))
        qpos[:, 9 + 3 * i] = kin.leg_lengths[:, i] - model.nominal_leg_lengths[i]
    return qpos


class EnginePlayer:
    """A machine as built played in the MuJoCo engine: a :class:`~microvib.machine.rig.Player` that shares nothing with
    microvib's own dynamics, for the loop's tests on machines it was not built from.

    The engine reads the drive between samples by the quintic spline (no hold: a smooth DAC); ``delay`` [s]
    (fractional in samples) is applied to the drive by its transform (the drive starts and ends at rest); the
    engine's mount sensors give the wrench at every sample (one step per sample, RK4), to which white noise of
    one-sided ``noise_density`` per channel is added, drawn from ``seed`` and the drive's bytes (another
    drive, other noise; the same drive, the same measurement).

    Parameters
    ----------
    machine : Simulator
        The truth (e.g. ``load_rig(FILE).rig.machine``, a drawn rig's).
    noise_density : float or ndarray (6,)
        [N/sqrt(Hz), N m/sqrt(Hz)]
    delay : float
        [s], not negative.
    mount : (float, float), optional
        A mount resonance between the machine and its sensors, ``(frequency [Hz], damping ratio)``, on every
        axis of the wrench (:class:`~microvib.machine.measurement.MeasurementChain`, at the sample rate).
    seed : int
    """

    def __init__(self, machine: Simulator, *, noise_density=0.0, delay: float = 0.0, mount=None, seed: int = 0):
        if not (np.isfinite(delay) and delay >= 0):
            raise MicrovibError(f"the engine player's delay must be zero or positive, got {delay!r}")
        self.machine, self.delay, self.seed, self.mount = machine, float(delay), int(seed), mount
        self.noise_density = np.broadcast_to(np.asarray(noise_density, dtype=float), (6,)).copy()
        _mujoco()

    def play(self, time, drive):
        import hashlib
        time, drive = np.asarray(time, dtype=float), np.asarray(drive, dtype=float)
        fs = 1.0 / (time[1] - time[0])
        played = drive
        if self.delay > 0:
            from .drive_path import DrivePath
            # played late: the compensation of a negative delay is the delay itself
            played = DrivePath("none", -self.delay).compensate(drive, fs)
        run = run_drive(self.machine, time, played, samples_per_step=1)
        wrench = np.asarray(run.wrench)
        if self.mount is not None:
            from .measurement import MeasurementChain
            chain = MeasurementChain(6, fs, mount_frequency=self.mount[0], mount_damping_ratio=self.mount[1])
            wrench = chain.start().measure(wrench)
        digest = hashlib.sha256(np.ascontiguousarray(drive).tobytes()).digest()
        rng = np.random.default_rng([self.seed, int.from_bytes(digest[:8], "little")])
        noise = rng.standard_normal(run.wrench.shape) * self.noise_density * np.sqrt(0.5 * fs)
        return wrench + noise
