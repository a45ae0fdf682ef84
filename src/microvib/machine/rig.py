"""A virtual test rig: a machine as built, played like hardware, measured like hardware.

A real rig takes a drive through a DAC, amplifiers that saturate, a machine
that is not its model, a mount that is not rigid, and gives back what its
transducer and acquisition make of the wrench. :class:`VirtualRig` does the
same with a :class:`~microvib.mechanics.model.Simulator` as the truth:

1. **DAC** (:class:`~microvib.machine.drive_path.DrivePath`): each drive sample held
   until the next (``hold = "zoh"``) or reconstructed smoothly through the
   samples (``"none"``: a delta-sigma DAC's interpolation, here the quintic
   spline of :class:`~microvib.mechanics.simulation.DriveSignal`), and delayed by
   ``delay`` (a held drive's to the nearest fine step, ``1 / (oversampling
   fs)``; a smooth one's exactly).
2. **Actuators**: each leg gives ``force_gain`` times the command (force
   constants and amplifier gains a few percent apart), and drive samples
   beyond the limit (``max_force``; for amplifier commands the amplifier's
   ``max_voltage`` or ``max_current`` over its gain) are clipped
   (saturation); the run counts the clipped samples instead of refusing.
   With ``[actuators]`` in the machine the drive is amplifier commands and
   the coils' currents are integrated with the motion (:mod:`microvib.mechanics.actuators`).
3. **Machine**: the full nonlinear dynamics, integrated by the fixed-step RK4
   of :mod:`microvib.mechanics.simulation` at ``oversampling`` times the drive rate, so
   that the staircase's images above the Nyquist frequency are in the
   continuous wrench as they are in hardware. Or (``fidelity``), where the motion is
   small, the machine linearised about its pose together with steps 4 and 5's analog
   parts as one linear system discretised exactly at the drive rate, with or without
   its second-order correction (:mod:`microvib.machine.sampled_rig`).
4. **Mount, transducer and analog chain** (:mod:`microvib.machine.measurement`): the
   mount's resonance, the wrench itself or a force plate's eight channels,
   each channel's resonance, sensitivity, cross talk and the anti-alias
   filter, all continuous, integrated exactly for a wrench that is linear
   between fine samples and jumps where a held force jumps (its values just
   before and just after each jump are both computed).
5. **ADC**: the continuous signal sampled at the drive rate, white noise of
   the stated density, and the latency.

With no analog filter at all, the ADC reads the wrench at each DAC update
just before the update (it shares the DAC's clock, and the DAC's output has
not moved yet); the held force's staircase then shows in the samples as the
force's previous samples, a whole sample late, and the hold's ``sinc(f/fs)``
only in the part of the wrench that the machine smooths (below and about its
suspension modes). Behind any filter the measured tones carry the hold, as
on hardware.

What it leaves out: structural modes of the base and the plate beyond the
mount's and the sensors' resonances, friction in the joints, temperature
drift, quantisation of the ADC and DAC.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from .._threads import one_blas_thread

from ..mechanics import compiled
from .drive_path import DEFAULT_PATH, DelayedSpline, DrivePath
from ..errors import ModelError
from .linear_mechanics import check_fidelity
from .measurement import MeasurementChain
from ..mechanics.model import KeepsDerived, Simulator
from .plate import ForcePlate
from ..mechanics.simulation import SPLINE_HALO, DriveSignal, HeldDrive, simulate


def _before_jumps(machine: Simulator, run, jumps: np.ndarray) -> np.ndarray:
    """The wrench just before each fine sample in ``jumps``: the state there under the previous step's force."""
    rate = compiled.twist_rate_for_forces(machine, run.pose[jumps], run.twist[jumps], run.leg_forces[jumps - 1])
    return compiled.inverse_dynamics_and_wrench(machine, run.pose[jumps], run.twist[jumps], rate)[1]


class Player(Protocol):
    """Something that plays a drive and returns a measurement: the virtual rig, or your acquisition.

    ``play(time, drive)`` takes the drive's uniform sample times (n,) [s] and
    its values (n, 6) (leg forces [N]) and returns the measured wrench on the
    mount about ``O`` at the same times (n, 6) [N, N m], in microvib's sign
    convention. Implement it for your own data acquisition (for example: write
    the drive to the DAQ's file format, run the test, read the force plate's
    channels and convert them with :class:`~microvib.machine.plate.ForcePlate`).
    """

    def play(self, time: np.ndarray, drive: np.ndarray) -> np.ndarray: ...


#: The largest step, over the coils' electrical time constant, that the rig integrates them with (RK4: 2.78).
RK4_COIL_LIMIT = 2.5


#: The legs' end stops are this many times as stiff as their membranes: a hard contact that RK4 at the rig's fine
#: step still integrates (for a leg's effective kilogram, 1000 x 16 kN/m rings at 640 Hz).
END_STOP_STIFFNESS = 1000.0


@dataclass
class RigRun:
    """What a play gave: the measurement and what the rig did on the way."""

    time: np.ndarray                 #: (n,) [s]
    measured: np.ndarray             #: (n, 6) measured wrench on the mount about O [N, N m]
    raw: np.ndarray | None           #: (n, 8) the plate's measured channels [N], or None (ideal transducer)
    saturated_samples: int = 0       #: drive samples clipped at max_force, over all legs
    latency_samples: int = 0         #: the latency applied, in samples
    notes: list = field(default_factory=list)
    end_stop_steps: int = 0          #: integration steps begun with a leg on its end stop (max_stroke)
    fidelity: str = "nonlinear"      #: the machine played: "linear", "second-order" (about its pose) or "nonlinear"
    linearisation_error: float | None = None    #: the fast path's estimated relative error (None: nonlinear)


class TooLargeForLinear(Exception):
    """The linear machine's motion left its range (end stops, or an error estimate over the limit); ``rung``: the
    fidelity of :data:`~microvib.machine.linear_mechanics.AUTO_LADDER` to play it with instead."""

    def __init__(self, rung: int):
        super().__init__(rung)
        self.rung = rung


#: The fields :meth:`VirtualRig.measuring_response` and :meth:`VirtualRig.chain_gains` read (besides the plate,
#: which is told by its identity).
CHAIN_FIELDS = ("plate", "sensitivity_error", "cross_talk", "natural_frequency", "damping_ratio", "anti_alias_hz",
                "anti_alias_order", "latency", "oversampling", "mount_frequency", "mount_damping_ratio",
                "output_matrix")
#: Chains' responses kept (:meth:`VirtualRig._chain_derived`), the least recently used dropped first.
CHAIN_DERIVED_KEPT = 64
_CHAIN_DERIVED: dict = {}


def _key_value(value):
    """A field's value as a dictionary key: arrays by their shape and bytes, objects (the plate) by identity."""
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, (np.ndarray, list, tuple, np.floating)):
        a = np.asarray(value, dtype=float)
        return a.shape, a.tobytes()
    return id(value)


@dataclass(frozen=True)
class VirtualRig(KeepsDerived):
    """A machine as built (``machine``) with its drive path, mount, transducer and measuring chain.

    Attributes
    ----------
    machine : Simulator
        The truth, which a planner does not know.
    path : DrivePath
        The DAC's hold and delay (a rig's delay is not negative: it cannot anticipate its drive).
    force_gain : ndarray (6,) or float
        Actual over commanded leg force, per leg.
    plate : ForcePlate or None
        The transducer: None for the ideal one (the wrench itself, six channels).
    sensitivity_error, cross_talk, natural_frequency, damping_ratio : as :class:`MeasurementChain`
        Per channel (six, or the plate's eight).
    mount_frequency, mount_damping_ratio : float or None
        The mount's resonance between machine and transducer [Hz], [-]; None: rigid.
    output_matrix : ndarray (6, 6) or None
        What the acquisition makes of the wrench the chain gives, ``y = O w`` (a calibration's fitted
        sensitivities and cross talk, at the wrench); None: the identity.
    fidelity : {"auto", "linear", "second-order", "nonlinear"}
        The machine played: ``"nonlinear"`` integrates the full dynamics (RK4); ``"linear"`` the machine
        linearised about its pose with the analog chain, exactly at the drive rate
        (:mod:`~microvib.machine.sampled_rig`, many times faster); ``"second-order"`` that and its correction
        by the linear motion's own residual (:mod:`~microvib.mechanics.second_order`); ``"auto"`` (default)
        the first of these whose estimated error (:func:`~microvib.machine.linear_mechanics.linearisation_error`)
        stays below :data:`~microvib.machine.linear_mechanics.LINEAR_ERROR_LIMIT` with no leg near its end stop,
        the play made again with the next where it does not (:data:`~microvib.machine.linear_mechanics.AUTO_LADDER`).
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
    path: DrivePath = DEFAULT_PATH
    mount_frequency: float | None = None
    mount_damping_ratio: float | None = None
    output_matrix: object = None
    fidelity: str = "auto"
    _rung: int = field(default=0, repr=False)       #: with fidelity "auto": the AUTO_LADDER's fidelity tried now

    def __post_init__(self):
        check_fidelity(self.fidelity, "measurement.fidelity", ModelError)
        if self.output_matrix is not None:
            O = np.asarray(self.output_matrix, dtype=float)
            if O.shape != (6, 6) or not np.all(np.isfinite(O)) or np.any(np.abs(np.diag(O) - 1) >= 0.5) \
                    or np.any(np.abs(O - np.diag(np.diag(O))) >= 0.5):
                raise ModelError("measurement.output_matrix", "must be a 6x6 matrix of finite numbers within 50 % "
                                                              "of the identity")
            object.__setattr__(self, "output_matrix", O)

    @property
    def _output(self) -> np.ndarray:
        return np.eye(6) if self.output_matrix is None else self.output_matrix

    @property
    def channels(self) -> int:
        return 6 if self.plate is None else 8

    def measuring_response(self, frequencies, sample_rate: float) -> np.ndarray:
        """Complex response (f, 6, 6) from the continuous wrench on the mount to the measured wrench, noise aside.

        ``O W C diag(1 + e) diag(h) P`` times the latency's ``exp(-i 2 pi f L)``: the plate's channels ``P``
        (identity for the ideal transducer), each channel's continuous analog path ``h`` (the mount's
        resonance, the sensor's, the anti-alias filter: :meth:`MeasurementChain.analog_response`), its
        sensitivity ``e`` and cross talk ``C``, the plate's formulae ``W`` back to the wrench and the output
        matrix ``O``
        (:mod:`microvib.machine.measurement`). The mount's and the filter's responses are common to all channels, so
        their order among the matrices does not matter.
        """
        f = np.atleast_1d(np.asarray(frequencies, dtype=float))
        return self._chain_derived(("measuring_response", f.tobytes(), float(sample_rate)),
                                   lambda: self._measuring_response(f, sample_rate))

    def _measuring_response(self, f, sample_rate):
        analog, digital = self._chains(sample_rate)
        P = np.eye(6) if self.plate is None else self.plate.channels_from_wrench(np.eye(6)).T      # (k, 6)
        W = np.eye(6) if self.plate is None else self.plate.wrench_from_channels(np.eye(8)).T      # (6, k)
        gains = analog.cross_talk * (1.0 + analog.sensitivity_error)[None, :]                     # C diag(1 + e)
        h = analog.analog_response(f)                                                           # (f, k)
        delay = np.exp(-2j * np.pi * f * digital.latency_samples / sample_rate)
        chain = ((self._output @ W @ gains)[None] * h[:, None, :]) @ P
        return chain * delay[:, None, None]

    def chain_gains(self) -> np.ndarray:
        """The chain's static part (6, 6), ``O W C diag(1 + e) P``: the measured wrench per wrench on the mount
        where the analog filters pass with unit gain."""
        def compute():
            analog = self._chains(20_000.0)[0]
            P = np.eye(6) if self.plate is None else self.plate.channels_from_wrench(np.eye(6)).T
            W = np.eye(6) if self.plate is None else self.plate.wrench_from_channels(np.eye(8)).T
            return self._output @ W @ (analog.cross_talk * (1.0 + analog.sensitivity_error)[None, :]) @ P
        return self._chain_derived(("chain_gains",), compute)

    def _chain_key(self) -> tuple:
        """The chain's values (:data:`CHAIN_FIELDS`) as a dictionary key."""
        return tuple(_key_value(getattr(self, name)) for name in CHAIN_FIELDS)

    def _chain_derived(self, key, compute):
        """``compute()`` of what the chain alone gives (machine, path, noise and seed aside), kept by the chain's
        values: a fit tries many machines on one chain (a Jacobian's mechanical columns) and pays for it once."""
        whole = (self._chain_key(), key)
        if whole in _CHAIN_DERIVED:
            _CHAIN_DERIVED[whole] = _CHAIN_DERIVED.pop(whole)          # the most recently used last
        else:
            if len(_CHAIN_DERIVED) >= CHAIN_DERIVED_KEPT:
                _CHAIN_DERIVED.pop(next(iter(_CHAIN_DERIVED)))
            value = compute()
            value.setflags(write=False)
            _CHAIN_DERIVED[whole] = (self.plate, value)                # the plate held: its id is in the key
        return _CHAIN_DERIVED[whole][1]

    def response(self, frequencies, sample_rate: float) -> np.ndarray:
        """Small-motion response (f, 6, 6) from the drive to the measured wrench at ``sample_rate``.

        The drive path's ``P(f)`` (:meth:`DrivePath.response`), the legs' gains, the machine's
        :func:`~microvib.mechanics.small_motion.drive_response` and :meth:`measuring_response`: what an
        identification of this rig estimates, to the small-motion approximation and below the Nyquist
        frequency, when its chain has an analog filter (without one, the samples of a held drive's staircase
        carry no hold: see the module docstring).
        """
        from ..mechanics.small_motion import drive_response
        f = np.atleast_1d(np.asarray(frequencies, dtype=float))
        gain = np.broadcast_to(np.asarray(self.force_gain, dtype=float), (6,))
        G = drive_response(self.machine, f) * (gain[None, None, :] * self.path.response(f, sample_rate)[:, None, None])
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
        """The analog chain at the fine rate (mount, sensors, gains, anti-alias filter) and the ADC's (noise,
        latency) at ``sample_rate``, once per rig and rate (they hold no state: a run starts its own)."""
        return self.derived(("chains", float(sample_rate)), lambda: self._new_chains(sample_rate))

    def _new_chains(self, sample_rate: float):
        analog = MeasurementChain(self.channels, sample_rate * self.oversampling,
                                  sensitivity_error=self.sensitivity_error, cross_talk=self.cross_talk,
                                  natural_frequency=self.natural_frequency, damping_ratio=self.damping_ratio,
                                  anti_alias_hz=self.anti_alias_hz, anti_alias_order=self.anti_alias_order,
                                  mount_frequency=self.mount_frequency, mount_damping_ratio=self.mount_damping_ratio)
        digital = MeasurementChain(self.channels, sample_rate, noise_density=self.noise_density,
                                   latency=self.latency, seed=self.seed)
        return analog, digital

    def for_drive(self, digest: str) -> "VirtualRig":
        """This rig as it plays the drive whose SHA-256 is ``digest``: its noise drawn from the rig's seed and
        the drive's, so that the same drive gives the same bytes and another drive other noise, as on
        hardware (``rig run`` hashes the drive file, :class:`RigPlayer` the drive's samples)."""
        return dataclasses.replace(self, seed=int(hashlib.sha256(f"{self.seed}:{digest}".encode()).hexdigest()[:15],
                                                  16))

    def play(self, time: np.ndarray, drive: np.ndarray) -> np.ndarray:
        """The measured wrench (n, 6) for a drive of leg forces (n, 6) at uniform ``time`` (:class:`Player`)."""
        return self.run(time, drive).measured

    def stream(self, blocks: Iterable[tuple[np.ndarray, np.ndarray]], counted=None) -> Iterator[np.ndarray]:
        """Each block's measured wrench (k, 6) as it is played (a streaming :class:`Player`: the caller may
        change the blocks it gives from what it measured, as a controller's abort does). Where the machine leaves
        its range (``fidelity="auto"``) the next fidelity plays the blocks from the start again and goes on.
        ``counted.last_clipped``, where given, adds up the drive samples clipped at the coils' limit."""
        given, live, yielded, rig = [], iter(blocks), 0, self     # the blocks taken so far, for a replay
        while True:
            # with fidelity="auto", as a whole play does: the next machine from the start, its blocks after those
            # already measured (those stay the last machine's, within its error limit of each other)
            try:
                taken = itertools.chain(list(given), (given.append(b) or b for b in live))
                for k, piece in enumerate(rig.run_blocks(taken)):
                    if k >= yielded:
                        yielded += 1
                        if counted is not None:
                            counted.last_clipped += int(piece.saturated_samples)
                        yield piece.measured
                return
            except TooLargeForLinear as fall:
                rig = dataclasses.replace(rig, _rung=fall.rung)

    def run(self, time: np.ndarray, drive: np.ndarray) -> RigRun:
        """The whole play of one drive in memory (:meth:`run_blocks` for long ones)."""
        pieces = self.blocks_or_nonlinear(lambda: [(time, drive)])
        return RigRun(np.concatenate([p.time for p in pieces]), np.concatenate([p.measured for p in pieces]),
                      None if self.plate is None else np.concatenate([p.raw for p in pieces]),
                      sum(p.saturated_samples for p in pieces), pieces[0].latency_samples,
                      end_stop_steps=sum(p.end_stop_steps for p in pieces), fidelity=pieces[-1].fidelity,
                      linearisation_error=pieces[-1].linearisation_error)

    def blocks_or_nonlinear(self, blocks) -> list:
        """Every :class:`RigRun` of the drive that ``blocks()`` gives, in memory (:meth:`with_fallback`)."""
        return self.with_fallback(lambda rig: list(rig.run_blocks(blocks())))

    def with_fallback(self, play):
        """``play(rig)`` on this rig; with ``fidelity="auto"`` made again on the next fidelity of the ladder
        whenever the machine leaves its range (:class:`TooLargeForLinear`)."""
        rig = self
        while True:
            try:
                return play(rig)
            except TooLargeForLinear as fall:
                rig = dataclasses.replace(rig, _rung=fall.rung)

    @staticmethod
    def _as_played(drive, gain, limit):
        """The drive times the legs' gains, clipped at ``limit``; and how many samples were clipped."""
        drive = drive * gain
        if limit is None:
            return drive, 0
        return np.clip(drive, -limit, limit), int(np.count_nonzero(np.abs(drive) > limit))

    def _ahead(self, following, gain, limit):
        """The next block's first ``SPLINE_HALO`` samples as played (times, forces): they shape a smooth DAC's
        spline near this block's end; none after the last block."""
        if following is None:
            return np.zeros(0), np.zeros((0, 6))
        return (np.asarray(following[0][:SPLINE_HALO], dtype=float),
                self._as_played(np.asarray(following[1][:SPLINE_HALO], dtype=float), gain, limit)[0])

    def _fine_delay(self, dt: float) -> int:
        """A held drive's delay in fine steps (the delay rounded to the nearest)."""
        return int(round(self.path.delay * self.oversampling / dt))

    def run_blocks(self, blocks: Iterable[tuple[np.ndarray, np.ndarray]]) -> Iterator[RigRun]:
        """Play a drive that arrives in consecutive blocks; one :class:`RigRun` per block, states carried."""
        m = int(self.oversampling)
        if m < 1:
            raise ModelError("measurement.oversampling", f"must be a whole number >= 1, got {self.oversampling!r}")
        if self.path.delay < 0:
            raise ModelError("drive.delay", f"a rig cannot play its drive early: the delay must not be negative, "
                                            f"got {self.path.delay!r} s")
        from .linear_mechanics import AUTO_LADDER, LINEAR_ERROR_LIMIT, STROKE_MARGIN, linearisation_error
        kind = AUTO_LADDER[self._rung] if self.fidelity == "auto" else self.fidelity
        from .sampled_rig import discretised
        state, carry, runs, sampled = np.zeros(12), compiled.FixedStepState(), None, None
        if self.machine.max_stroke is not None:     # hardware's end stops, END_STOP_STIFFNESS times the membranes
            carry.end_stop[:] = (self.machine.max_stroke, END_STOP_STIFFNESS * self.machine.stiffness)
        gain = np.broadcast_to(np.asarray(self.force_gain, dtype=float), (6,))
        limit = self._drive_limit()
        held = self.path.hold == "zoh"
        start = None            # the time of the last fine sample played, the next block's first
        history_t, history_d = np.zeros(0), np.zeros((0, 6))     # the drive samples before this block
        pieces = iter(blocks)
        following = next(pieces, None)
        while following is not None:
            time, drive = (np.asarray(a, dtype=float) for a in following)
            following = next(pieces, None)          # its first samples shape the spline near this block's end
            if runs is None:
                dt = float(time[1] - time[0])
                self._check_coil_step(dt / m)
                analog, digital = self._chains(1.0 / dt)
                runs = analog.start(), digital.start()
                t0, lag = float(time[0]), self._fine_delay(dt)
                keep_before = SPLINE_HALO + int(np.ceil(self.path.delay / dt)) + 2
                if kind != "nonlinear":      # a held drive's delay as the fine steps play it
                    late = lag * dt / m if held else self.path.delay
                    sampled = discretised(self.machine, analog, self.plate, dt, late, self._chain_key(),
                                          second_order=kind == "second-order")
            drive, saturated = self._as_played(drive, gain, limit)
            if sampled is not None:     # the linear rig at the drive rate: no fine steps at all
                if not held:            # the spline through the samples, the block's and their neighbours'
                    ahead_t, ahead_d = self._ahead(following, gain, limit)
                    spline = DriveSignal(np.concatenate([history_t, time, ahead_t]),
                                         np.concatenate([history_d, drive, ahead_d]))
                    history_t = np.concatenate([history_t, time])[-keep_before:]
                    history_d = np.concatenate([history_d, drive])[-keep_before:]
                with one_blas_thread():     # small products: a BLAS pool only spins
                    analog_out = sampled.run(drive) if held else sampled.run_smooth(time, spline)
                    analog_out = (analog_out * (1.0 + analog.sensitivity_error)) @ analog.cross_talk.T
                    channels = runs[1].measure(analog_out)
                    measured = channels if self.plate is None else self.plate.wrench_from_channels(channels)
                    if self.output_matrix is not None:
                        measured = measured @ self.output_matrix.T
                error = linearisation_error(sampled.largest_translation, sampled.largest_rotation,
                                            self.machine.nominal_leg_lengths,
                                            sampled.correction_size if kind == "second-order" else None)
                stops = (self.machine.max_stroke is not None
                         and sampled.largest_stroke > STROKE_MARGIN * self.machine.max_stroke)
                if stops or (self.fidelity == "auto" and error > LINEAR_ERROR_LIMIT):
                    if self.fidelity == "auto":
                        raise TooLargeForLinear(AUTO_LADDER.index("nonlinear") if stops else self._rung + 1)
                    raise ModelError("measurement.fidelity", "the linear machine's legs reach their end stops "
                                                             "(max_stroke): play this drive with the nonlinear one")
                yield RigRun(time, measured, None if self.plate is None else channels, saturated,
                             digital.latency_samples, fidelity=kind, linearisation_error=error)
                start = float(time[-1])
                continue
            first = time[0] if start is None else start
            fine = first + dt / m * np.arange(round((time[-1] - first) / dt * m) + 1)
            if held:            # the force over each fine step: the drive sample held there, ``lag`` steps late
                joined_t, joined_d = np.concatenate([history_t, time]), np.concatenate([history_d, drive])
                index = np.floor((np.round((fine - t0) / dt * m) - lag) / m + 1e-9).astype(int)
                index -= int(round((joined_t[0] - t0) / dt))
                forces = np.where((index >= 0)[:, None], joined_d[np.clip(index, 0, joined_d.shape[0] - 1)], 0.0)
                signal_ = HeldDrive(fine, forces)
            else:               # the spline through the samples, the block's and their neighbours', read late
                ahead_t, ahead_d = self._ahead(following, gain, limit)
                signal_ = DelayedSpline(np.concatenate([history_t, time, ahead_t]),
                                         np.concatenate([history_d, drive, ahead_d]), self.path.delay)
            new = slice(0, None) if start is None else slice(1, None)     # a later block's first was the last
            contacts = int(carry.contact[0])
            run = simulate(self.machine, signal_, fine, initial_pose=state[:6], initial_twist=state[6:],
                           carry=carry)
            contacts = int(carry.contact[0]) - contacts
            state = np.concatenate([run.pose[-1], run.twist[-1]])
            after = run.wrench
            before = after.copy()
            if held and (self.machine.actuators is None or (self.machine.actuators.amplifier == "current"
                                                            and self.machine.actuators.current_bandwidth is None)):
                jumps = 1 + np.nonzero(np.any(run.leg_forces[1:] != run.leg_forces[:-1], axis=1))[0]
                if jumps.size:
                    before[jumps] = _before_jumps(self.machine, run, jumps)
            if start is None:   # the drive's first sample: before it, the machine at rest under no force
                before[0] = 0.0
            to_channels = (lambda w: w) if self.plate is None else self.plate.channels_from_wrench
            analog_out = runs[0].measure(to_channels(after[new]), to_channels(before[new]))
            keep = slice(0, None, m) if start is None else slice(m - 1, None, m)
            channels = runs[1].measure(analog_out[keep])
            measured = channels if self.plate is None else self.plate.wrench_from_channels(channels)
            if self.output_matrix is not None:
                measured = measured @ self.output_matrix.T
            yield RigRun(time, measured, None if self.plate is None else channels, saturated,
                         digital.latency_samples, end_stop_steps=contacts,
                         fidelity="nonlinear")
            start = float(time[-1])
            history_t = np.concatenate([history_t, time])[-keep_before:]
            history_d = np.concatenate([history_d, drive])[-keep_before:]
