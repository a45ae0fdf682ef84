"""A wheel integrated in MuJoCo: a spinning rotor on a flexible mount, on a force table, measured.

The truth on which the wheel fit is validated (:mod:`microvib.disturbance.wheel_fit`), made by nothing the fit
uses: no transmissibility, no whirl formula. The engine gets a rotor and its mount
(:class:`~microvib.disturbance.wheel_rotor.RotorOnMount`) and its sources
(:class:`~microvib.disturbance.wheel_rotor.RotorWheel`) and integrates its own rigid-body equations, the
gyroscopic terms of a spinning body included; the whirls' splitting and what the mount passes come out of
the integration.

Engine model
------------
* ``table``: a static body at the table's origin, its force and torque sensors measuring what its subtree puts
  on it (the engine's interaction force with the world, negated): the record.
* ``hub``: the mount, at its elastic centre, on three slides and two hinges (about the table's x and y), each
  with its spring and damper; a body of negligible mass.
* ``rotor``: on a hinge about its spin axis, started at its speed and held there by a slow speed loop
  (``SPEED_LOOP_HZ``, a velocity actuator between the hub and the rotor), far below every harmonic. Its static
  imbalance is its centre of mass ``epsilon = U_s / m`` off the axis, its dynamic imbalance its principal axis
  tilted by ``beta`` with ``|I_p - I_t| sin(beta) cos(beta) = U_d``: the fundamental's force and moment are the
  rotor's own inertia, not applied.
* The bearings' other harmonics: forces and moments on the rotor at its centre of mass (``xfrc_applied``); the
  axial moment's, the motor's torque ripple, a motor between the hub and the rotor, so that the table
  takes its reaction.
* The floor: white random forces and moments on the rotor (and torque ripple), drawn at every step.
* RK4 at ``oversample`` times the record's rate. The applied forces are held over each step (the engine
  holds them), each harmonic's value taken at the step's middle and divided by ``sinc(f dt)``, so that the
  held staircase carries the harmonic at its amplitude (the motor's ripple, which the table takes directly and
  the sensors sample at each step's start, at that start); the noise is white up to the step's rate. The
  table's record is then filtered by a linear-phase anti-alias filter (flat to 1e-4 up to 0.42 of the
  record's rate, 100 dB down from half of it) and decimated, as a data acquisition's own filter does.
* No gravity, no contacts. A settling time of twelve time constants of the slowest mode is integrated and
  dropped before each record.

Requires the optional extra: ``pip install microvib[verify]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal

from ..disturbance.wheel import RPM
from ..disturbance.wheel_rotor import RotorWheel
from .engine import _f, _mujoco

#: Integration steps per sample of the record.
OVERSAMPLE = 8
#: The anti-alias filter's passband edge and stopband start, as fractions of the record's rate.
PASSBAND, STOPBAND = 0.42, 0.5
#: Its stopband attenuation [dB].
ATTENUATION_DB = 100.0
#: Settling time in time constants ``1 / (zeta w)`` of the slowest mode.
SETTLE_TIME_CONSTANTS = 12.0
#: Bandwidth of the wheel's speed loop (a proportional loop on the motor, as a wheel's drive holds its speed):
#: it keeps the rotor's mean speed against the floor's random torque and the imbalance's slow exchange of
#: angular momentum, and is far below every harmonic, which pass as if the rotor spun free. [Hz]
SPEED_LOOP_HZ = 2.0
#: Mass and inertia of the hub, the massless mount between the table and the rotor [kg, kg m^2].
HUB_MASS, HUB_INERTIA = 1e-9, 1e-12


@dataclass(frozen=True)
class EngineWheelRecord:
    """What the table measured: ``time`` (n,) [s], ``wrench`` (n, 6) [N, N m] that the wheel puts on the table,
    about its origin, in its frame; ``speed`` (n,) [rad/s] and ``angle`` (n,) [rad] of the rotor."""

    time: np.ndarray
    wrench: np.ndarray
    speed: np.ndarray
    angle: np.ndarray
    wall_s: float


def _imbalance(wheel: RotorWheel):
    """``(offset (3,) [m], fullinertia (6,), applied)``: the fundamental's static and dynamic imbalance as the
    rotor's mass distribution (module's formulas), and which channels' order 1 must be applied instead."""
    rotor = wheel.rotor
    it, ip = rotor.transverse_inertia, rotor.polar_inertia
    offset, applied = np.zeros(3), set()
    inertia = np.diag([it, it, ip])
    radial = wheel.sources.get("radial_force")
    if radial is not None:
        for h, c, p in zip(radial.orders, radial.coefficients, radial.phases):
            if h == 1.0:
                offset = c / rotor.mass * np.array([np.cos(p), np.sin(p), 0.0])
    rocking = wheel.sources.get("rocking_moment")
    if rocking is not None:
        for h, c, p in zip(rocking.orders, rocking.coefficients, rocking.phases):
            if h != 1.0 or c == 0:
                continue
            if abs(ip - it) < 1e-9 * ip or 2 * c > abs(ip - it):
                applied.add("rocking_moment")        # no tilt makes it: applied as a moment
                continue
            beta = 0.5 * np.arcsin(2 * c / abs(ip - it))
            # the disturbance moment points along -(I_p - I_t) n for a tilt about n = (cos alpha, sin alpha, 0)
            alpha = p if ip < it else p + np.pi
            n = np.array([np.cos(alpha), np.sin(alpha), 0.0])
            axis = np.array([0.0, 0.0, np.cos(beta)]) + np.cross(n, [0.0, 0.0, 1.0]) * np.sin(beta)
            inertia = it * np.eye(3) + (ip - it) * np.outer(axis, axis)
    return offset, np.array([inertia[0, 0], inertia[1, 1], inertia[2, 2], inertia[0, 1], inertia[0, 2],
                             inertia[1, 2]]), applied


def mjcf(wheel: RotorWheel, timestep: float) -> str:
    """The MJCF text of the engine model of ``wheel`` for integrator step ``timestep`` [s]."""
    r = wheel.rotor
    offset, inertia, _ = _imbalance(wheel)
    centre = np.asarray(wheel.centre, dtype=float)
    e = r.elastic_centre
    spring = lambda k, c: f'stiffness="{float(k)!r}" damping="{float(c)!r}"'      # noqa: E731
    return f"""<mujoco model="microvib wheel on a table">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{timestep!r}" gravity="0 0 0" integrator="RK4">
    <flag contact="disable"/>
  </option>
  <worldbody>
    <body name="table">
      <site name="table"/>
      <body name="hub" pos="{_f(centre + [0.0, 0.0, e])}">
        <inertial pos="0 0 0" mass="{HUB_MASS!r}" diaginertia="{_f([HUB_INERTIA] * 3)}"/>
        <joint name="x" type="slide" axis="1 0 0" {spring(r.radial_stiffness, r.radial_damping)}/>
        <joint name="y" type="slide" axis="0 1 0" {spring(r.radial_stiffness, r.radial_damping)}/>
        <joint name="z" type="slide" axis="0 0 1" {spring(r.axial_stiffness, r.axial_damping)}/>
        <joint name="rx" type="hinge" axis="1 0 0" {spring(r.rocking_stiffness, r.rocking_damping)}/>
        <joint name="ry" type="hinge" axis="0 1 0" {spring(r.rocking_stiffness, r.rocking_damping)}/>
        <body name="rotor" pos="0 0 {-float(e)!r}">
          <inertial pos="{_f(offset)}" mass="{float(r.mass)!r}" fullinertia="{_f(inertia)}"/>
          <joint name="spin" type="hinge" axis="0 0 1"/>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="ripple" joint="spin" gear="1"/>
    <velocity name="speed_loop" joint="spin" kv="{float(r.polar_inertia) * 2 * np.pi * SPEED_LOOP_HZ!r}"/>
  </actuator>
  <sensor>
    <force name="table_force" site="table"/>
    <torque name="table_torque" site="table"/>
    <jointpos name="rotor_angle" joint="spin"/>
    <jointvel name="rotor_speed" joint="spin"/>
  </sensor>
</mujoco>
"""


def speed_loop_transmission(frequency):
    """What of the motor's torque ripple at ``frequency`` [Hz] the table takes with the speed loop holding the rotor:
    the rotor's inertia takes ``i w I_p`` of it and the loop ``k_v``, so the table has ``1 / (1 - i f_loop / f)``."""
    return 1.0 / (1.0 - 1j * SPEED_LOOP_HZ / np.asarray(frequency, dtype=float))


def anti_alias_filter(rate: float, oversample: int) -> np.ndarray:
    """Taps of the linear-phase FIR (Kaiser window) that precedes decimation by ``oversample`` to ``rate`` [Hz]."""
    fs = rate * oversample
    width = (STOPBAND - PASSBAND) * rate
    taps, beta = signal.kaiserord(ATTENUATION_DB, width / (fs / 2))
    taps += 1 - taps % 2                                 # odd: a whole-sample delay
    return signal.firwin(taps, 0.5 * (PASSBAND + STOPBAND) * rate, window=("kaiser", beta), fs=fs)


def _settle_time(wheel: RotorWheel, speed_hz: float) -> float:
    freq, zeta = wheel.rotor.whirls(speed_hz)
    fz, zz = wheel.rotor.axial_mode
    rates = np.concatenate([np.abs(2 * np.pi * freq) * zeta, [2 * np.pi * fz * zz]])
    return SETTLE_TIME_CONSTANTS / float(np.min(rates[rates > 0]))


def _sources(wheel: RotorWheel, applied, theta, omega, dt):
    """``(xfrc (k, 6) of the rotor, ctrl (k,))`` over the steps whose middles are at the angles ``theta`` (k,):
    the forces each divided by ``sinc(f dt)`` (module); the motor's ripple, which the table takes directly
    and the sensors sample at the step's start, at that start."""
    xfrc = np.zeros((theta.size, 6))
    ctrl = np.zeros(theta.size)
    w2 = omega**2
    for channel, hm in wheel.sources.items():
        for h, c, p in zip(hm.orders, hm.coefficients, hm.phases):
            if h == 1.0 and (channel == "radial_force" or (channel == "rocking_moment"
                                                             and channel not in applied)):
                continue                                   # the rotor's own imbalance
            if channel == "axial_moment":
                ctrl -= c * w2 * np.sin(h * (theta - 0.5 * omega * dt) + p)
                continue
            amp = c * w2 / np.sinc(h * omega / (2 * np.pi) * dt)
            arg = h * theta + p
            if channel == "radial_force":
                xfrc[:, 0] += amp * np.cos(arg)
                xfrc[:, 1] += amp * np.sin(arg)
            elif channel == "rocking_moment":
                xfrc[:, 3] += amp * np.cos(arg)
                xfrc[:, 4] += amp * np.sin(arg)
            else:
                xfrc[:, 2] += amp * np.sin(arg)
    return xfrc, ctrl


def record_engine_wheel(wheel: RotorWheel, *, speed_rpm: float, duration: float, rate: float, rng,
                        oversample: int = OVERSAMPLE, start_angle: float | None = None) -> EngineWheelRecord:
    """Integrate ``wheel`` spinning at ``speed_rpm`` and return the table's record of ``duration`` [s] at ``rate``
    [Hz] (module's engine model). The rotor starts at a random angle (``rng``), as a real one does; the
    floor's forces are drawn from ``rng`` too."""
    import time as _time

    mujoco = _mujoco()
    from mujoco import rollout

    dt = 1.0 / (rate * oversample)
    model = mujoco.MjModel.from_xml_string(mjcf(wheel, dt))
    data = mujoco.MjData(model)
    omega = float(speed_rpm) * RPM
    theta0 = rng.uniform(0, 2 * np.pi) if start_angle is None else float(start_angle)
    spin = model.joint("spin")
    data.qpos[spin.qposadr[0]] = theta0
    data.qvel[spin.dofadr[0]] = omega
    mujoco.mj_forward(model, data)
    taps = anti_alias_filter(rate, oversample)
    delay = (taps.size - 1) // 2
    settle = int(np.ceil(_settle_time(wheel, omega / (2 * np.pi)) / dt))
    n_out = int(round(duration * rate))
    steps = settle + delay + n_out * oversample + delay + oversample
    full = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state = np.empty(mujoco.mj_stateSize(model, full))
    mujoco.mj_getState(model, data, state, full)
    spec = mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_XFRC_APPLIED
    control = np.zeros((steps, mujoco.mj_stateSize(model, spec)))
    rid = model.body("rotor").id
    middle = theta0 + omega * (np.arange(steps) + 0.5) * dt
    _, _, applied = _imbalance(wheel)
    xfrc, ctrl = _sources(wheel, applied, middle, omega, dt)
    scale = 1.0 / np.sqrt(2 * dt)                          # a white step sequence of std s has one-sided PSD 2 s^2 dt
    axes = {"radial_force": (0, 1), "axial_force": (2,), "rocking_moment": (3, 4)}
    for channel, columns in axes.items():
        asd = wheel.floor_asd.get(channel, 0.0)
        for c in columns:
            if asd:
                xfrc[:, c] += asd * scale * rng.standard_normal(steps)
    if wheel.floor_asd.get("axial_moment", 0.0):
        ctrl -= wheel.floor_asd["axial_moment"] * scale * rng.standard_normal(steps)
    control[:, 0] = ctrl
    control[:, 1] = omega                                  # the speed loop's set point
    control[:, model.nu + 6 * rid:model.nu + 6 + 6 * rid] = xfrc
    started = _time.perf_counter()
    _, sensors = rollout.rollout(model, data, state, control, control_spec=spec)
    wall = _time.perf_counter() - started
    on_table = -sensors[0, :, :6]                          # the wheel on the table (the world holds it with +)
    filtered = signal.oaconvolve(on_table[settle:], taps[:, None], mode="valid", axes=0)
    wrench = filtered[: n_out * oversample: oversample]
    if wrench.shape[0] < n_out:
        raise RuntimeError("internal: the engine's record came out short")
    # sample k of the record is the engine's state at step settle + delay + k * oversample
    rows = settle + delay + oversample * np.arange(n_out)
    angle, speed = sensors[0, rows, 6], sensors[0, rows, 7]
    return EngineWheelRecord(np.arange(n_out) / rate, wrench[:n_out], speed, angle, wall)
