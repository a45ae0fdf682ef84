"""The performance envelope: the largest sinusoidal base wrench the machine can make, axis by axis, against
frequency, within its limits; and a target's margin to them.

A shaker maker's datasheet draws this: the largest amplitude against frequency, bounded by stroke at low
frequency, by force (or current) in the middle and by voltage at high frequency, where a coil's inductance
bites. For a micro-vibration simulator, to the order of the motion (the small-motion model is exact there:
a planned motion is micrometres), a wrench tone ``w e_a sin(2 pi f t)`` on axis ``a`` alone needs the leg
forces ``F = G(f)^-1 e_a w`` (``G`` the leg forces' response, eqs. 43, 48, 68,
:func:`~microvib.mechanics.small_motion.frequency_response`), the leg strokes ``l = J X(f) F``
(:func:`~microvib.mechanics.small_motion.motion_response`, eq. 9's ``J``), and with coils (``F = K i``,
``V = R i + L di/dt + K dl/dt``, :mod:`microvib.mechanics.actuators`) the currents ``i = F / K``, the
voltages ``V = (R + i w L) i + i w K l`` and the current amplifier's command ``i (1 + i f / f_c)``. Each limit
of the model file caps the amplitude at ``limit / max_legs |quantity per unit wrench|``; the envelope is the
smallest cap and the binding limit its name (:data:`LIMITS`).

A target's margin is the factor by which the whole target could grow before ``plan`` would refuse it: the
exact plan's peaks (force, stroke, and with coils current and voltage, as ``plan`` checks them) against each
limit, the smallest ratio deciding, with the leg and the frequency (the strongest line of that leg's signal)
that decide it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..disturbance.targets import CHANNELS
from ..errors import MicrovibError, RequestError
from ..mechanics.model import Simulator
from ..mechanics.small_motion import frequency_response, motion_response

#: The limits an envelope knows, and the model's attribute (or its coils') that sets each.
LIMITS = ("force", "stroke", "current", "voltage")


@dataclass(frozen=True)
class Envelope:
    """The largest amplitude of each axis alone against frequency, and the limit that binds.

    Attributes
    ----------
    frequency_hz : ndarray (f,)
    amplitude : ndarray (f, 6)
        [N, N m]; inf where the model sets no limit that binds.
    binding : ndarray (f, 6) of str
        The limit that binds (:data:`LIMITS`), "none" where none does.
    caps : dict
        Each limit's own cap (f, 6), for the plot's shading.
    """

    frequency_hz: np.ndarray
    amplitude: np.ndarray
    binding: np.ndarray
    caps: dict

    def regions(self, axis: int) -> list[tuple[str, float, float]]:
        """Axis ``axis``'s runs of one binding limit: ``(limit, first [Hz], last [Hz])`` in frequency order."""
        runs = []
        for f, name in zip(self.frequency_hz, self.binding[:, axis]):
            if runs and runs[-1][0] == name:
                runs[-1][2] = float(f)
            else:
                runs.append([name, float(f), float(f)])
        return [tuple(r) for r in runs]

    def at(self, frequency: float, axis: int) -> float:
        """The envelope of ``axis`` at ``frequency`` [Hz], log-log interpolated; nan outside the computed band."""
        f, a = self.frequency_hz, self.amplitude[:, axis]
        if not f[0] <= frequency <= f[-1]:
            return float("nan")
        with np.errstate(invalid="ignore"):
            return float(np.exp(np.interp(np.log(frequency), np.log(f), np.log(a))))

    def rows(self) -> list[list]:
        """``frequency_hz, Fx..Mz, limit_Fx..limit_Mz`` rows (an envelope CSV's)."""
        return [[float(f)] + [float(a) for a in amp] + list(lim)
                for f, amp, lim in zip(self.frequency_hz, self.amplitude, self.binding)]


def wrench_demand(model: Simulator, frequencies) -> dict:
    """Each quantity a limit is set on, per unit wrench on each axis: complex (f, 6 legs, 6 axes).

    Column ``a`` at line ``f`` is the legs' force [N], stroke [m] and with coils current [A] (the current
    amplifier's command where it has a bandwidth) and voltage [V] for a unit sinusoidal wrench on axis ``a``
    (the module docstring); a random target's demands are ``Q S Q^H`` of its spectral matrix ``S``
    (:mod:`microvib.planning.random_drive`).
    """
    f = np.atleast_1d(np.asarray(frequencies, dtype=float))
    G = frequency_response(model, f)                              # leg forces -> wrench (f, 6, 6)
    F = np.linalg.solve(G, np.broadcast_to(np.eye(6), G.shape))   # column a: forces for a unit wrench on axis a
    J = model.nominal_leg_jacobian
    stroke = J @ (motion_response(model, f) @ F)                  # (f, legs, axes)
    out = {"force": F, "stroke": stroke}
    coils = model.actuators
    if coils is not None:
        K = coils.force_constant[None, :, None]
        current = F / K
        w = 2 * np.pi * f[:, None, None]
        R, L = coils.resistance[None, :, None], coils.inductance[None, :, None]
        out["voltage"] = (R + 1j * w * L) * current + 1j * w * K * stroke
        out["current"] = current
        if coils.amplifier == "current" and coils.current_bandwidth is not None:   # the loop's command, i (1 + i f/fc)
            out["current"] = current * (1 + 1j * f[:, None, None] / coils.current_bandwidth)
    return out


def _per_unit_wrench(model: Simulator, frequencies) -> dict:
    """Each quantity a limit is set on, per unit wrench amplitude on each axis: (f, 6 axes, 6 legs) magnitudes."""
    out = {k: np.abs(v) for k, v in wrench_demand(model, frequencies).items()}     # |i (1 + i f/fc)| >= |i|
    return {k: np.swapaxes(v, 1, 2) for k, v in out.items()}      # (f, axes, legs)


def limit_values(model: Simulator) -> dict:
    """The model's limits by name (:data:`LIMITS`), those it sets: [N], [m], [A], [V]."""
    coils = model.actuators
    values = {"force": model.max_force, "stroke": model.max_stroke,
              "current": None if coils is None else coils.max_current,
              "voltage": None if coils is None else coils.max_voltage}
    return {k: float(v) for k, v in values.items() if v is not None}


def envelope(model: Simulator, frequencies) -> Envelope:
    """The performance envelope of ``model`` at ``frequencies`` [Hz] (the module docstring)."""
    f = np.atleast_1d(np.asarray(frequencies, dtype=float))
    if f.size == 0 or not np.all(np.isfinite(f)) or np.any(f <= 0):
        raise RequestError("band", "the envelope's frequencies must be positive and finite")
    limits = limit_values(model)
    need = _per_unit_wrench(model, f)
    caps = {}
    for name, limit in limits.items():
        with np.errstate(divide="ignore"):
            caps[name] = limit / need[name].max(axis=2)               # (f, axes)
    amplitude = np.full((f.size, 6), np.inf)
    binding = np.full((f.size, 6), "none", dtype=object)
    for name, cap in caps.items():
        tighter = cap < amplitude
        amplitude = np.where(tighter, cap, amplitude)
        binding = np.where(tighter, name, binding)
    return Envelope(f, amplitude, binding, caps)


@dataclass(frozen=True)
class Margin:
    """How far a target is from the limits: the factor it could grow by before ``plan`` refuses it."""

    factor: float             #: inf where the model sets no limit
    limit: str                #: the limit that decides it (:data:`LIMITS`), "none" without limits
    leg: int                  #: 1..6
    frequency_hz: float       #: the strongest line of that leg's signal
    peaks: dict               #: each limit's quantity, its plan's peak over the legs

    def describe(self) -> str:
        if not np.isfinite(self.factor):
            return "the model sets no limit: no margin to tell"
        return (f"the target could grow {self.factor:.3g} times before plan refuses it: {self.limit} on leg "
                f"{self.leg}, driven at {self.frequency_hz:.4g} Hz")


def target_margin(model: Simulator, target, *, sample_rate: float = 20_000.0, duration: float = 1.0,
                  ramp: float = 0.1) -> Margin:
    """The target's margin to the model's limits, from its exact plan (what ``plan`` checks)."""
    from ..mechanics import compiled
    from .commands import commands_for_plan
    from .exact import plan_exact
    limits = limit_values(model)
    plan = plan_exact(model, target, sample_rate=sample_rate, duration=duration, ramp=ramp)
    traj = plan.trajectory
    stroke, _ = compiled.leg_motion(model, traj.pose, traj.twist)
    signals = {"force": [traj.leg_forces], "stroke": [stroke]}       # each limit's signals, (n, 6) each
    if model.actuators is not None:
        saved = model.actuators
        unlimited = model.replace(actuators=dataclasses.replace(saved, max_current=None, max_voltage=None))
        commands, currents, voltages = commands_for_plan(unlimited, traj)
        output = commands * saved.amplifier_gain                      # what check_drive_limits checks
        signals["current"] = [currents] + ([output] if saved.amplifier == "current" else [])
        signals["voltage"] = [voltages] + ([output] if saved.amplifier == "voltage" else [])
    peaks = {name: float(max(np.max(np.abs(s)) for s in group)) for name, group in signals.items()}
    best = (np.inf, "none", 0, 0.0)
    for name, limit in limits.items():
        for signal in signals[name]:
            peak = np.max(np.abs(signal), axis=0)
            leg = int(np.argmax(peak))
            ratio = limit / peak[leg] if peak[leg] > 0 else np.inf
            if ratio < best[0]:
                spectrum = np.abs(np.fft.rfft(signal[:, leg]))
                line = np.fft.rfftfreq(signal.shape[0], 1.0 / sample_rate)[int(np.argmax(spectrum[1:])) + 1]
                best = (float(ratio), name, leg + 1, float(line))
    return Margin(best[0], best[1], best[2], best[3], peaks)


def closest_line(env: Envelope, content) -> tuple | None:
    """The target's line nearest the envelope: ``(frequency, axis, amplitude, envelope there, ratio)`` with
    the smallest ratio of envelope to amplitude, over the lines inside the envelope's band (None if none)."""
    best = None
    for f, axis, a, _ in content:
        cap = env.at(f, CHANNELS.index(axis))
        if np.isfinite(cap) and (best is None or cap / a < best[4]):
            best = (f, axis, a, cap, cap / a)
    return best


def target_content(target) -> list[tuple[float, str, float, str]]:
    """The target's content as ``(frequency [Hz], axis, amplitude, what)``: each tone, or each harmonic of a
    wheel at each speed of its run-up (a constant-speed wheel: its tones)."""
    from ..disturbance.targets import ToneTable
    rows = []
    if isinstance(target, ToneTable):
        for k, f in enumerate(target.frequencies):
            for c in range(6):
                if target.amplitudes[k, c] > 0:
                    rows.append((float(f), CHANNELS[c], float(target.amplitudes[k, c]), "tone"))
        return rows
    if hasattr(target, "speed"):
        from ..disturbance.wheel import SpeedProfile, wheel_tone_table
        speeds = (np.linspace(target.speed.start, target.speed.end, 40) if target.speed.duration > 0
                  else [target.speed.end])
        for speed in speeds:
            if speed == 0:
                continue
            tones = wheel_tone_table(dataclasses.replace(target, speed=SpeedProfile(speed, speed, 0.0)))
            for k, f in enumerate(tones.frequencies):
                for c in range(6):
                    if tones.amplitudes[k, c] > 0:
                        rows.append((float(f), CHANNELS[c], float(tones.amplitudes[k, c]), "harmonic"))
        return rows
    raise MicrovibError("a target's content on the envelope is drawn for tone tables and wheels")
