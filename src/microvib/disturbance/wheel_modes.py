"""A reaction wheel's own structural modes: whirl frequencies against speed and what each mode transmits.

The empirical model (:mod:`microvib.disturbance.wheel`) gives each harmonic the amplitude ``C Omega^2``: the
force a wheel puts on a table that is hard everywhere, the wheel included. A real wheel's rotor sits on a
flexible mount (bearings, shaft, housing, an isolator): what reaches the table is that source filtered by the
mount's dynamics. :mod:`microvib.disturbance.wheel_rotor` derives it for a rigid rotor; this module holds the
modal form the wheel file and the fit use, and which contains the derived one.

Whirl frequencies
-----------------
A rigid rotor rocking on its mount, transverse inertia ``I_t``, polar inertia ``I_p``, spin ``Omega``, with
the complex tilt ``phi = theta_y - i theta_x``, obeys ``I_t phi'' - i I_p Omega phi' + k phi = M``. With
``phi ~ exp(i w t)``: ``w^2 - a Omega w - w0^2 = 0``, ``a = I_p / I_t``, ``w0^2 = k / I_t``; so, in Hz::

    f_forward(nu)  = ( a nu + sqrt(a^2 nu^2 + 4 f0^2)) / 2     (rises with speed)
    f_backward(nu) = (-a nu + sqrt(a^2 nu^2 + 4 f0^2)) / 2     (falls with speed)

``f_forward f_backward = f0^2`` at every speed. ``a`` is 2 for a thin disc, about 1-1.5 for a wheel with
its hub and motor. Translation modes (axial, radial) carry no gyroscopic term: their frequency is ``f0``.

What a mode transmits
---------------------
Each mode ``m`` of frequency ``f_m(nu)`` adds ``g_mc rho_m(f, nu)`` to what channel ``c`` passes at frequency
``f``::

    T_c(f, nu) = 1 + sum_m g_mc rho_m(f, nu)

    rho_m = r (lambda r + 1 - lambda) / ((1 - r)(1 + lambda r) + 2 i zeta_m r),     r = f / f_m(nu)

with one of three transmissions (:data:`TRANSMISSIONS`):

``"mount"``
    ``lambda = 1``, ``zeta_m = zeta``: ``rho = r^2 / (1 - r^2 + 2 i zeta r)``, so ``1 + rho`` is the
    transmissibility ``(1 + 2 i zeta r) / (1 - r^2 + 2 i zeta r)`` of a mass on a spring and damper, the
    force it passes to a hard base. Below the mode 1, at it ``-i / 2 zeta`` (phase -90 deg), above it
    falling as ``1 / r^2``. For modes without gyroscopic coupling it is exact, ``g_mc`` the mode's share of
    the channel's mass (the shares of a channel sum to one over its modes; :mod:`.wheel_rotor`). A whirl
    given this transmission acts on every tone of its channels, as a mode of a non-spinning mount would.
``"rotor"``
    For the whirls of a spinning rotor: ``lambda = f_m / f_other = f_m^2 / f0^2`` and ``zeta_m = zeta f_m /
    f0``, with ``zeta`` the rocking mode's damping at rest. Then ``1 + rho`` is the rigid rotor's own
    transmissibility of moment, ``(k + i c w) / (k - I_t w^2 +- I_p Omega w + i c w)``
    (:func:`~microvib.disturbance.wheel_rotor.RotorOnMount.transmissibility`), exactly. The forward whirl acts
    only on what rotates forward (every harmonic of the model), the backward whirl only on what rotates
    backward (half of an isotropic floor). A translation mode given it is the ``"mount"`` mode.
``"resonant"``
    ``rho = 2 i zeta r / (1 - r^2 + 2 i zeta r)``: the phenomenological amplification of earlier versions
    (1 far from the mode on both sides, ``1 + g`` at it). Read from wheel files written before, never fitted:
    the force a flexible mount passes falls above its mode, and this form does not.

The broadband floor, a source isotropic in the wheel plane, reaches each axis of a rotating channel half
forward and half backward: its power is ``(|T_+|^2 + |T_-|^2) / 2``, ``T_+`` with the modes that act forward,
``T_-`` with those that act backward (:func:`floor_gain`). Where every mode acts both ways, that is ``|T|^2``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .wheel_channels import ROTATING_CHANNELS

#: Kinds of mode: the rocking mode's two whirls, and the translation modes.
MODE_KINDS = ("forward_whirl", "backward_whirl", "axial", "radial")
#: How a mode passes a channel's source to the table (see the module's derivation).
TRANSMISSIONS = ("mount", "rotor", "resonant")
WHIRLS = ("forward_whirl", "backward_whirl")


@dataclass(frozen=True)
class WheelMode:
    """One structural mode of a wheel.

    Attributes
    ----------
    kind : str
        One of :data:`MODE_KINDS`.
    frequency : float
        ``f0``, the frequency at zero speed. [Hz]
    damping : float
        Damping ratio ``zeta`` (for a ``"rotor"`` whirl, the rocking mode's at rest). [-]
    gains : dict[str, float]
        Gain ``g`` on each wheel channel it passes (keys from
        :data:`~microvib.disturbance.wheel.CHANNEL_NAMES`): the mode's share of that channel. [-]
    gyroscopic : float
        ``a = I_p / I_t`` of a whirl (0 for translation modes). [-]
    transmission : str
        One of :data:`TRANSMISSIONS`; ``"resonant"`` for modes written before transmissions were named.
    """

    kind: str
    frequency: float
    damping: float
    gains: dict = field(default_factory=dict)
    gyroscopic: float = 0.0
    transmission: str = "resonant"

    def __post_init__(self):
        if self.kind not in MODE_KINDS:
            raise ValueError(f"mode kind must be one of {', '.join(MODE_KINDS)}, got {self.kind!r}")
        if self.transmission not in TRANSMISSIONS:
            raise ValueError(f"mode transmission must be one of {', '.join(TRANSMISSIONS)}, got {self.transmission!r}")

    def frequency_at(self, speed_hz):
        """The mode's frequency at wheel speed ``speed_hz`` (revolutions per second). [Hz]"""
        return whirl_frequency(self.kind, self.frequency, self.gyroscopic, speed_hz)

    @property
    def acts(self) -> tuple:
        """The branches it acts on: ``"+"`` (what rotates forward, and the axial channels), ``"-"`` (backward)."""
        if self.transmission == "rotor" and self.kind in WHIRLS:
            return ("+",) if self.kind == "forward_whirl" else ("-",)
        return ("+", "-")

    def term(self, frequency, speed_hz):
        """``rho_m(f, nu)`` of the module's formula (complex, broadcast over ``frequency`` and ``speed_hz``)."""
        f_m = self.frequency_at(speed_hz)
        r = np.asarray(frequency, dtype=float) / f_m
        if self.transmission == "resonant":
            jz = 2j * self.damping * r
            return jz / (1.0 - r**2 + jz)
        if self.transmission == "rotor" and self.kind in WHIRLS:
            lam = (f_m / self.frequency) ** 2
            zeta = self.damping * f_m / self.frequency
        else:
            lam, zeta = 1.0, self.damping
        return r * (lam * r + 1.0 - lam) / ((1.0 - r) * (1.0 + lam * r) + 2j * zeta * r)


def whirl_frequency(kind, f0, gyroscopic, speed_hz):
    """``f_m(nu)`` of a mode of ``kind`` (see the module's derivation). [Hz]"""
    nu = np.asarray(speed_hz, dtype=float)
    if kind not in WHIRLS:
        return np.broadcast_to(np.asarray(f0, dtype=float), np.broadcast(nu, f0).shape) * np.ones_like(nu)
    split = np.asarray(gyroscopic, dtype=float) * np.abs(nu)
    root = np.sqrt(split**2 + 4.0 * f0**2)
    return 0.5 * (root + split) if kind == "forward_whirl" else 0.5 * (root - split)


def branch_gain(modes, channel: str, frequency, speed_hz, branch: str = "+"):
    """``T_c`` of the modes that act on ``branch`` (``"+"`` forward, ``"-"`` backward): complex, broadcast."""
    frequency = np.asarray(frequency, dtype=float)
    speed_hz = np.asarray(speed_hz, dtype=float)
    out = np.ones(np.broadcast(frequency, speed_hz).shape, dtype=complex)
    for mode in modes:
        g = mode.gains.get(channel, 0.0)
        if g and branch in mode.acts:
            out = out + g * mode.term(frequency, speed_hz)
    return out


def amplification(modes, channel: str, frequency, speed_hz):
    """What channel ``channel`` passes of a harmonic at ``frequency`` [Hz] and speed ``speed_hz`` [rev/s]: ``T_c``
    of the forward branch (every harmonic of the model rotates forward or is axial). Complex, broadcast."""
    return branch_gain(modes, channel, frequency, speed_hz, "+")


def floor_gain(modes, channel: str, frequency, speed_hz, rotating: bool | None = None):
    """The RMS gain of the broadband floor on one axis of ``channel``: ``sqrt((|T_+|^2 + |T_-|^2) / 2)`` for a
    rotating channel (radial force, rocking moment), ``|T_+|`` for an axial one."""
    plus = np.abs(branch_gain(modes, channel, frequency, speed_hz, "+"))
    if not (channel in ROTATING_CHANNELS if rotating is None else rotating):
        return plus
    if all(m.acts == ("+", "-") for m in modes if m.gains.get(channel, 0.0)):
        return plus
    minus = np.abs(branch_gain(modes, channel, frequency, speed_hz, "-"))
    return np.sqrt(0.5 * (plus**2 + minus**2))


@dataclass(frozen=True)
class BroadbandFloor:
    """Each wheel channel's broadband floor as a smooth amplitude spectral density, before the modes.

    ``asd[channel]`` (m,) at ``frequency`` (m,) [Hz], in N/sqrt(Hz) or N m/sqrt(Hz), interpolated
    log-log; for a rotating channel (radial force, rocking moment) it is each of its two axes' ASD. The
    floor at speed ``nu`` is ``asd(f)`` times :func:`floor_gain`.
    """

    frequency: np.ndarray
    asd: dict

    def at(self, channel: str, frequency, modes=(), speed_hz=None, branch: str | None = None):
        """The floor's ASD of ``channel`` at ``frequency`` [Hz] (0 outside the breakpoints), with the modes
        at ``speed_hz`` when given: on each axis, or, with ``branch`` ``"+"`` or ``"-"``, of the part that
        rotates forward or backward (the two-sided ASD of ``x_1 + i x_2`` at ``+f`` or ``-f``; each is one
        axis' where every mode acts both ways)."""
        if channel not in self.asd:
            return np.zeros_like(np.asarray(frequency, dtype=float))
        f = np.asarray(frequency, dtype=float)
        inside = (f >= self.frequency[0]) & (f <= self.frequency[-1])
        with np.errstate(divide="ignore"):
            value = np.exp(np.interp(np.log(np.clip(f, self.frequency[0], None)), np.log(self.frequency),
                                     np.log(self.asd[channel])))
        value = np.where(inside, value, 0.0)
        if modes and speed_hz is not None:
            value = value * (floor_gain(modes, channel, f, speed_hz) if branch is None
                             else np.abs(branch_gain(modes, channel, f, speed_hz, branch)))
        return value
