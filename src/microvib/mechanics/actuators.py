"""Voice-coil actuators and their amplifiers: from amplifier commands to leg forces, and back.

The coil law
------------
A voice coil of force constant ``K`` [N/A], resistance ``R`` [ohm] and
inductance ``L`` [H] carrying the current ``i`` pushes its leg with
``F = K i`` (positive extending) and, moving with the leg's extension rate
``v = dl/dt``, needs the voltage

    V = R i + L di/dt + K v

(the last term is the back-EMF; the same ``K`` in both, in SI units). Power:
``V i = F v + R i^2 + d/dt (L i^2 / 2)``: what the amplifier delivers goes
into mechanical work, heat and the coil's magnetic energy.

Amplifiers
----------
* ``current``: the amplifier forces the current ``i_c = G u`` [A/V]; with a
  bandwidth ``f_c`` its loop follows as ``di/dt = 2 pi f_c (G u - i)``,
  without one ``i = G u``. The back-EMF does not reach the force (it only
  costs voltage).
* ``voltage``: the amplifier forces the voltage ``V = G u`` [V/V], and the
  current follows the coil law, ``L di/dt = G u - R i - K v``: the back-EMF
  acts as a damper of ``K^2 / R`` per leg at low frequency.

:meth:`Actuators.commands_for` gives the command that produces a planned
force exactly, from the force, its rate and the leg's extension rate (all
known from a plan, see :mod:`microvib.planning.commands`);
:meth:`Actuators.current_rate` is the electrical state equation that the
reference integrator uses (the fixed-step one has the same equations
compiled); :func:`microvib.mechanics.small_motion.command_response` is the linear
response from commands.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ModelError

AMPLIFIERS = ("current", "voltage")


@dataclass(frozen=True)
class Actuators:
    """Six voice coils and their amplifiers. Per-leg values are arrays (6,).

    Attributes
    ----------
    force_constant : ndarray (6,)
        ``K`` [N/A], also the back-EMF constant [V s/m].
    resistance, inductance : ndarray (6,)
        [ohm], [H]
    amplifier : {"current", "voltage"}
    amplifier_gain : ndarray (6,)
        [A/V] (current) or [V/V] (voltage).
    current_bandwidth : float or None
        Current amplifier's loop bandwidth [Hz]; None: ideal.
    max_current, max_voltage : float or None
        Peak current [A] and voltage [V].
    max_rms_current : float or None
        A coil's largest RMS current over a play (its heating) [A].
    """

    force_constant: np.ndarray
    resistance: np.ndarray
    inductance: np.ndarray
    amplifier: str = "current"
    amplifier_gain: np.ndarray = 1.0            # type: ignore[assignment]
    current_bandwidth: float | None = None
    max_current: float | None = None
    max_voltage: float | None = None
    max_rms_current: float | None = None

    def __post_init__(self):
        for name in ("force_constant", "resistance", "inductance", "amplifier_gain"):
            arr = np.broadcast_to(np.asarray(getattr(self, name), dtype=float), (6,)).copy()
            low = 0.0 if name == "inductance" else 1e-9
            if not np.all(np.isfinite(arr)) or np.any(arr < low) or np.any(arr > 1e6):
                raise ModelError(f"actuators.{name}", f"must be {'>= 0' if low == 0 else 'positive'} and finite "
                                                      f"(one value or six), got {arr.tolist()}")
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        if self.amplifier not in AMPLIFIERS:
            raise ModelError("actuators.amplifier", f"must be 'current' or 'voltage', got {self.amplifier!r}")
        if self.amplifier == "voltage" and np.any(self.inductance <= 0):
            raise ModelError("actuators.inductance", "a voltage amplifier drives a coil with inductance > 0")
        if self.current_bandwidth is not None:
            if self.amplifier != "current":
                raise ModelError("actuators.current_bandwidth", "applies to a current amplifier only")
            if not (np.isfinite(self.current_bandwidth) and self.current_bandwidth > 0):
                raise ModelError("actuators.current_bandwidth", f"must be positive, got {self.current_bandwidth!r}")
        for name in ("max_current", "max_voltage", "max_rms_current"):
            value = getattr(self, name)
            if value is not None and not (np.isfinite(value) and value > 0):
                raise ModelError(f"actuators.{name}", f"must be positive, got {value!r}")

    def coil_voltage(self, current, current_rate, leg_rate) -> np.ndarray:
        """``V = R i + L di/dt + K v`` (n, 6) [V] for currents [A], their rates [A/s], leg extension rates [m/s]."""
        return self.resistance * current + self.inductance * current_rate + self.force_constant * leg_rate

    def commands_for(self, forces, force_rate, leg_rate):
        """The amplifier commands (n, 6) [V] that make the coils give ``forces`` (n, 6) [N].

        ``force_rate`` [N/s] and ``leg_rate`` (extension rates [m/s]) come from
        the same plan. Returns ``(commands, currents, voltages)``.
        """
        forces, force_rate, leg_rate = (np.asarray(a, dtype=float) for a in (forces, force_rate, leg_rate))
        current = forces / self.force_constant
        current_rate = force_rate / self.force_constant
        voltage = self.coil_voltage(current, current_rate, leg_rate)
        if self.amplifier == "voltage":
            command = voltage / self.amplifier_gain
        elif self.current_bandwidth is None:
            command = current / self.amplifier_gain
        else:                            # i + (di/dt) / w_c = G u
            command = (current + current_rate / (2 * np.pi * self.current_bandwidth)) / self.amplifier_gain
        return command, current, voltage

    def current_rate(self, command, current, leg_rate) -> np.ndarray:
        """``di/dt`` (n, 6) [A/s] of the coils under ``command`` [V] (the state equation of the electrics).

        Zero for an ideal current amplifier, whose current is ``G u`` at once
        (:meth:`current_of`).
        """
        if self.amplifier == "voltage":
            return (self.amplifier_gain * command - self.resistance * current
                    - self.force_constant * leg_rate) / self.inductance
        if self.current_bandwidth is None:
            return np.zeros(np.broadcast(command, current).shape)
        return 2 * np.pi * self.current_bandwidth * (self.amplifier_gain * command - current)

    def current_of(self, command) -> np.ndarray:
        """The current of an ideal current amplifier, ``G u`` (n, 6) [A]."""
        if self.amplifier != "current" or self.current_bandwidth is not None:
            raise ValueError("only an ideal current amplifier sets the current directly")
        return self.amplifier_gain * np.asarray(command, dtype=float)

    def force_per_command(self, frequencies, leg_rate_per_force=None) -> np.ndarray:
        """Complex force per command (f, 6) [N/V] at ``frequencies`` [Hz], leg by leg.

        For a voltage amplifier the back-EMF depends on the leg's motion:
        ``leg_rate_per_force`` (f, 6), the extension rate per unit of the
        leg's own force [m/s/N] at each frequency, closes that loop
        (``F = K (G u - K v) / (R + i w L)``); without it the legs are held.
        """
        f = np.atleast_1d(np.asarray(frequencies, dtype=float))[:, None]
        w = 2 * np.pi * f
        K, G = self.force_constant, self.amplifier_gain
        if self.amplifier == "current":
            lag = 1.0 if self.current_bandwidth is None else 1.0 / (1 + 1j * f / self.current_bandwidth)
            return K * G * lag * np.ones_like(w)
        impedance = self.resistance + 1j * w * self.inductance
        mobility = 0.0 if leg_rate_per_force is None else np.asarray(leg_rate_per_force)
        return K * G / (impedance + K**2 * mobility)
