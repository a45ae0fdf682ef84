"""A virtual test rig: a machine as built, played like hardware, measured like hardware.

A real rig takes a drive through a DAC that holds each sample, amplifiers
that saturate, a machine that is not its model, and gives back what its
transducer and acquisition make of the wrench. :class:`VirtualRig` does the
same with a :class:`~microvib.model.Simulator` as the truth:

1. **DAC**: each drive sample is held until the next (zero-order hold).
2. **Actuators**: each leg gives ``force_gain`` times the command (force
   constants and amplifier gains a few percent apart), and drive samples
   beyond the limit (``max_force``; for amplifier commands the amplifier's
   ``max_voltage`` or ``max_current`` over its gain) are clipped
   (saturation); the run counts the clipped samples instead of refusing.
   With ``[actuators]`` in the machine the drive is amplifier commands and
   the coils' currents are integrated with the motion (:mod:`microvib.actuators`).
3. **Machine**: the full nonlinear dynamics, integrated by the fixed-step RK4
   of :mod:`microvib.simulation` at ``oversampling`` times the drive rate, so
   that the staircase's images above the Nyquist frequency are in the
   continuous wrench as they are in hardware.
4. **Transducer and analog chain** at that rate: the wrench itself or a force
   plate's eight channels (:mod:`microvib.plate`), each channel's resonance,
   sensitivity, cross talk and the anti-alias filter
   (:mod:`microvib.measurement`).
5. **ADC**: every ``oversampling``-th sample, then white noise of the stated
   density and the latency, at the drive rate.

Without an anti-alias filter the images fold back onto the tones when the
ADC samples, and the hold's ``sinc(f/fs) exp(-i pi f/fs)`` disappears from
the sampled wrench (the samples of a mass-dominated response follow the
force's samples); with one, the measured tones carry it, as on hardware.

What it leaves out: amplifier and coil dynamics (drives are leg forces),
structural modes of the base and the plate beyond the sensors' resonance,
friction in the joints, temperature drift, quantisation of the ADC and DAC.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from . import compiled
from .errors import ModelError
from .measurement import MeasurementChain
from .model import Simulator
from .planning.hold import zero_order_hold_response
from .plate import ForcePlate
from .simulation import HeldDrive, simulate


def _interval_means(machine: Simulator, run, held_forces: np.ndarray, m: int) -> np.ndarray:
    """The wrench averaged over each fine interval of ``run`` (trapezoid), shape (fine samples - 1, 6).

    The held force jumps at every drive sample and so does the inertial
    wrench. The analog chain is fed the mean over each fine interval, the
    trapezoid of the value just after the interval's start and just before
    its end: at a jump these differ, and the value before it comes from the
    same state under the previous force. This is a short averaging front
    end (the trapezoid over one fine interval, ``front_end_response``), which a
    continuous analog chain and an integrating ADC have too; fed the samples
    at the jumps instead, the chain would see the hold's lag short by half a
    fine interval and images near the fine rate would fold onto the tones.
    """
    after = run.wrench
    before = run.wrench.copy()
    coils = machine.actuators
    jumps = np.arange(m, run.time.size, m)
    if coils is not None and (coils.amplifier == "voltage" or coils.current_bandwidth is not None):
        jumps = jumps[:0]                # the coils' currents, and so the forces, do not jump
    if jumps.size:
        pose, twist = run.pose[jumps], run.twist[jumps]
        previous = held_forces[jumps // m - 1]
        if coils is not None:            # an ideal current amplifier: the force is K G u
            previous = previous * coils.force_constant * coils.amplifier_gain
        rate = compiled.twist_rate_for_forces(machine, pose, twist, previous)
        before[jumps] = compiled.inverse_dynamics_and_wrench(machine, pose, twist, rate)[1]
    return 0.5 * (after[:-1] + before[1:])


class Player(Protocol):
    """Something that plays a drive and returns a measurement: the virtual rig, or your acquisition.

    ``play(time, drive)`` takes the drive's uniform sample times (n,) [s] and
    its values (n, 6) (leg forces [N]) and returns the measured wrench on the
    mount about ``O`` at the same times (n, 6) [N, N m], in microvib's sign
    convention. Implement it for your own data acquisition (for example: write
    the drive to the DAQ's file format, run the test, read the force plate's
    channels and convert them with :class:`~microvib.plate.ForcePlate`).
    """

    def play(self, time: np.ndarray, drive: np.ndarray) -> np.ndarray: ...


#: The largest step, over the coils' electrical time constant, that the rig integrates them with (RK4: 2.78).
RK4_COIL_LIMIT = 2.5


@dataclass
class RigRun:
    """What a play gave: the measurement and what the rig did on the way."""

    time: np.ndarray                 #: (n,) [s]
    measured: np.ndarray             #: (n, 6) measured wrench on the mount about O [N, N m]
    raw: np.ndarray | None           #: (n, 8) the plate's measured channels [N], or None (ideal transducer)
    saturated_samples: int = 0       #: drive samples clipped at max_force, over all legs
    latency_samples: int = 0         #: the latency applied, in samples
    notes: list = field(default_factory=list)


@dataclass(frozen=True)
class VirtualRig:
    """A machine as built (``machine``) with its transducer and measuring chain.

    Attributes
    ----------
    machine : Simulator
        The truth, which a planner does not know.
    force_gain : ndarray (6,) or float
        Actual over commanded leg force, per leg.
    plate : ForcePlate or None
        The transducer: None for the ideal one (the wrench itself, six channels).
    sensitivity_error, cross_talk, natural_frequency, damping_ratio : as :class:`MeasurementChain`
        Per channel (six, or the plate's eight).
    noise_density : ndarray or float
        White noise at the ADC, one-sided amplitude density per channel. [N/sqrt(Hz), N m/sqrt(Hz)]
    anti_alias_hz : float or None
        The analog anti-alias filter's cut-off [Hz]; None: none.
    latency : float
        DAC to ADC [s], whole samples of the drive rate.
    oversampling : int
        Simulation and analog chain run at this many times the drive rate.
    seed : int
    """

    machine: Simulator
    plate: ForcePlate | None = None
    force_gain: object = 1.0
    sensitivity_error: object = 0.0
    cross_talk: object = None
    natural_frequency: object = None
    damping_ratio: object = None
    noise_density: object = 0.0
    anti_alias_hz: float | None = None
    anti_alias_order: int = 4
    latency: float = 0.0
    oversampling: int = 4
    seed: int = 0

    @property
    def channels(self) -> int:
        return 6 if self.plate is None else 8

    def front_end_response(self, frequencies, sample_rate: float) -> np.ndarray:
        """Complex response (f, channels) from the continuous wrench channels to the ADC, before noise and latency.

        The one-fine-interval trapezoid (``cos(pi f d) exp(-i pi f d)``, ``d = 1 / (oversampling fs)``), then
        the sensor resonance and anti-alias filter as discretised at the fine rate. The zero-order hold of the
        drive is not part of it: it acts on the drive, ``sinc(f/fs) exp(-i pi f/fs)``.
        """
        f = np.atleast_1d(np.asarray(frequencies, dtype=float))
        d = 1.0 / (self.oversampling * sample_rate)
        box = np.cos(np.pi * f * d) * np.exp(-1j * np.pi * f * d)
        return box[:, None] * self._chains(sample_rate)[0].sensor_response(f)

    def measuring_response(self, frequencies, sample_rate: float) -> np.ndarray:
        """Complex response (f, 6, 6) from the continuous wrench on the mount to the measured wrench, noise aside.

        ``W diag(a) C diag(1 + e) diag(r) P`` times the front end's trapezoid and the latency's
        ``exp(-i 2 pi f L)``: the plate's channels ``P`` (identity for the ideal transducer), each channel's
        sensor resonance ``r``, sensitivity ``e`` and cross talk ``C``, the anti-alias filter ``a`` and the
        plate's formulae ``W`` back to the wrench (:mod:`microvib.measurement`, steps 1-6).
        """
        f = np.atleast_1d(np.asarray(frequencies, dtype=float))
        analog, digital = self._chains(sample_rate)
        k = self.channels
        P = np.eye(6) if self.plate is None else self.plate.channels_from_wrench(np.eye(6)).T      # (k, 6)
        W = np.eye(6) if self.plate is None else self.plate.wrench_from_channels(np.eye(8)).T      # (6, k)
        gains = analog.cross_talk * (1.0 + analog.sensitivity_error)[None, :]                     # C diag(1 + e)
        front = self.front_end_response(f, sample_rate)                                         # (f, k): box r a
        sensor = MeasurementChain(k, analog.sample_rate, natural_frequency=analog.natural_frequency,
                                  damping_ratio=analog.damping_ratio).sensor_response(f)       # r alone
        filt = front / sensor                                                                   # box a
        delay = np.exp(-2j * np.pi * f * digital.latency_samples / sample_rate)
        chain = np.einsum("ik,fk,kj,fj,jl->fil", W, filt, gains, sensor, P)
        return chain * delay[:, None, None]

    def response(self, frequencies, sample_rate: float) -> np.ndarray:
        """Small-motion response (f, 6, 6) from the drive to the measured wrench at ``sample_rate``.

        The DAC's hold ``sinc(f/fs) exp(-i pi f/fs)``, the legs' gains, the
        machine's :func:`~microvib.small_motion.drive_response` and
        :meth:`measuring_response`: what an identification of this rig
        estimates, to the small-motion approximation and below the Nyquist frequency.
        """
        from .small_motion import drive_response
        f = np.atleast_1d(np.asarray(frequencies, dtype=float))
        hold = zero_order_hold_response(f, sample_rate)
        gain = np.broadcast_to(np.asarray(self.force_gain, dtype=float), (6,))
        G = drive_response(self.machine, f) * (gain[None, None, :] * hold[:, None, None])
        return self.measuring_response(f, sample_rate) @ G

    def _drive_limit(self):
        """Where the drive saturates: ``max_force`` [N] for force drives; for commands [V], the amplifier's
        output limit (``max_voltage`` or ``max_current``) over its gain."""
        coils = self.machine.actuators
        if coils is None:
            return self.machine.max_force
        limit = coils.max_voltage if coils.amplifier == "voltage" else coils.max_current
        return None if limit is None else limit / coils.amplifier_gain

    def _check_coil_step(self, step: float) -> None:
        """Refuse an integration step the coils' electrics cannot take: classical RK4 on ``di/dt = -i / tau``
        is stable for ``step / tau`` up to 2.78; past about 2.5 it is neither stable nor accurate."""
        coils = self.machine.actuators
        if coils is None:
            return
        if coils.amplifier == "current":
            if coils.current_bandwidth is None:
                return
            rate, what = 2 * np.pi * coils.current_bandwidth, f"current loop of {coils.current_bandwidth:g} Hz"
        else:
            rate = float(np.max(np.asarray(coils.resistance) / np.asarray(coils.inductance)))
            what = f"coils' R/L of {rate:.4g} 1/s"
        if rate * step > RK4_COIL_LIMIT:
            needed = int(np.ceil(rate * step * self.oversampling / RK4_COIL_LIMIT))
            raise ModelError("measurement.oversampling", f"{self.oversampling} is too few for the {what} at this "
                                                         f"drive rate (the integration step would be {step:.3g} s); "
                                                         f"give at least {needed}")

    def _chains(self, sample_rate: float):
        analog = MeasurementChain(self.channels, sample_rate * self.oversampling,
                                  sensitivity_error=self.sensitivity_error, cross_talk=self.cross_talk,
                                  natural_frequency=self.natural_frequency, damping_ratio=self.damping_ratio,
                                  anti_alias_hz=self.anti_alias_hz, anti_alias_order=self.anti_alias_order)
        digital = MeasurementChain(self.channels, sample_rate, noise_density=self.noise_density,
                                   latency=self.latency, seed=self.seed)
        return analog, digital

    def play(self, time: np.ndarray, drive: np.ndarray) -> np.ndarray:
        """The measured wrench (n, 6) for a drive of leg forces (n, 6) at uniform ``time`` (:class:`Player`)."""
        return self.run(time, drive).measured

    def run(self, time: np.ndarray, drive: np.ndarray) -> RigRun:
        """The whole play of one drive in memory (:meth:`run_blocks` for long ones)."""
        pieces = list(self.run_blocks([(time, drive)]))
        return RigRun(np.concatenate([p.time for p in pieces]), np.concatenate([p.measured for p in pieces]),
                      None if self.plate is None else np.concatenate([p.raw for p in pieces]),
                      sum(p.saturated_samples for p in pieces), pieces[0].latency_samples)

    def run_blocks(self, blocks: Iterable[tuple[np.ndarray, np.ndarray]]) -> Iterator[RigRun]:
        """Play a drive that arrives in consecutive blocks; one :class:`RigRun` per block, states carried."""
        state, carry, runs, last = np.zeros(12), compiled.FixedStepState(), None, None
        m = int(self.oversampling)
        if m < 1:
            raise ModelError("measurement.oversampling", f"must be a whole number >= 1, got {self.oversampling!r}")
        for time, drive in blocks:
            time, drive = np.asarray(time, dtype=float), np.asarray(drive, dtype=float)
            if runs is None:
                dt = float(time[1] - time[0])
                self._check_coil_step(dt / m)
                analog, digital = self._chains(1.0 / dt)
                runs = analog.start(), digital.start()
            drive = drive * np.broadcast_to(np.asarray(self.force_gain, dtype=float), (6,))
            limit = self._drive_limit()
            saturated = 0
            if limit is not None:
                saturated = int(np.count_nonzero(np.abs(drive) > limit))
                drive = np.clip(drive, -limit, limit)
            # the held drive at m times the rate, from the last sample of the previous block on
            start = time[0] if last is None else last[0]
            held_forces = drive if last is None else np.concatenate([last[1][None], drive])
            fine = start + dt / m * np.arange(m * (held_forces.shape[0] - 1) + 1)
            fine_forces = np.repeat(held_forces, m, axis=0)[: fine.size]
            run = simulate(self.machine, HeldDrive(fine, fine_forces), fine, initial_pose=state[:6],
                           initial_twist=state[6:], carry=carry)
            state = np.concatenate([run.pose[-1], run.twist[-1]])
            wrench = _interval_means(self.machine, run, held_forces, m)
            if last is None:             # the interval before the drive starts: at rest, no force, no wrench
                wrench = np.concatenate([np.zeros((1, 6)), wrench])
            true = wrench if self.plate is None else self.plate.channels_from_wrench(wrench)
            analog_out = runs[0].measure(true)
            keep = slice(0, None, m) if last is None else slice(m - 1, None, m)
            channels = runs[1].measure(analog_out[keep])
            measured = channels if self.plate is None else self.plate.wrench_from_channels(channels)
            yield RigRun(time, measured, None if self.plate is None else channels, saturated,
                         digital.latency_samples)
            last = (time[-1], drive[-1])
