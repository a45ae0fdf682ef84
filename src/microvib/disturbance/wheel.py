"""Reaction-wheel disturbance model (Masterson, Miller and Grogan, 2002, empirical form).

Each channel is a sum of harmonics of the wheel speed ``Omega`` [rad/s]::

    d(t) = sum_i C_i Omega^2 sin(h_i theta(t) + phi_i),   theta = int Omega dt

with ``h_i`` the harmonic number and ``C_i`` the amplitude coefficient (a
static imbalance ``U_s`` [kg m] for the fundamental radial force, a dynamic
imbalance ``U_d`` [kg m^2] for the fundamental rocking moment). Channels, in
the wheel frame (``e3`` along the spin axis, ``e1, e2`` in the wheel plane):

* radial force, rotating: ``C Omega^2 [cos(.) e1 + sin(.) e2]``;
* axial force: ``C Omega^2 sin(.) e3``;
* rocking moment, rotating: ``C Omega^2 [cos(.) e1 + sin(.) e2]``;
* axial moment (optional): ``C Omega^2 sin(.) e3``.

At constant speed every harmonic is a tone at ``h Omega / 2 pi`` Hz of
amplitude ``C Omega^2``. The wheel's forces act at its centre
``position``; the target is the wrench on the simulator's mount about the
mount point, so moments gain ``(position - O) x F``.

A wheel fitted from its records (:mod:`microvib.disturbance.wheel_fit`) also carries its structural
modes, which multiply each harmonic by the complex modal amplification ``A_c(h nu, nu)``
(:mod:`microvib.disturbance.wheel_modes`, the "extended" model), its broadband floor and the speed
range it was measured over.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .wheel_modes import amplification

from .wheel_channels import CHANNEL_AXES, CHANNEL_NAMES, ROTATING_CHANNELS  # noqa: F401  (the wheel's channels)
RPM = 2 * np.pi / 60.0   # rad/s per rpm


@dataclass(frozen=True)
class Harmonics:
    """Harmonic numbers ``h`` (k,), SI coefficients ``C`` (k,) [kg m or kg m^2] and phases (k,) [rad]."""

    orders: np.ndarray
    coefficients: np.ndarray
    phases: np.ndarray

    @classmethod
    def empty(cls):
        return cls(np.zeros(0), np.zeros(0), np.zeros(0))


@dataclass(frozen=True)
class SpeedProfile:
    """Wheel speed: constant, or a linear run-up from ``start`` to ``end`` over ``duration`` then held.

    Speeds in rad/s, duration in s.
    """

    start: float
    end: float
    duration: float = 0.0

    def speed(self, t):
        t = np.asarray(t, dtype=float)
        if self.duration <= 0:
            return np.full_like(t, self.end)
        frac = np.clip(t / self.duration, 0.0, 1.0)
        return self.start + (self.end - self.start) * frac

    def angle(self, t):
        t = np.asarray(t, dtype=float)
        if self.duration <= 0:
            return self.end * t
        tc = np.clip(t, 0.0, self.duration)
        ramp = self.start * tc + 0.5 * (self.end - self.start) * tc**2 / self.duration
        return ramp + self.end * np.maximum(t - self.duration, 0.0)

    @property
    def max_speed(self) -> float:
        return max(abs(self.start), abs(self.end))


@dataclass(frozen=True)
class WheelModel:
    """A reaction wheel's disturbance as a target (``wrench(t) -> (n, 6)``).

    Attributes
    ----------
    channels : dict[str, Harmonics]
        Keys from :data:`CHANNEL_NAMES`.
    speed : SpeedProfile
    axis : ndarray, shape (3,)
        Spin axis in {B} (unit vector).
    position : ndarray, shape (3,)
        Wheel centre in {B}. [m]
    mount_point : ndarray, shape (3,)
        Point about which the target moments are taken (the simulator's ``O``). [m]
    modes : tuple of :class:`~microvib.disturbance.wheel_modes.WheelMode`
        The wheel's own modes; each harmonic is multiplied by their amplification (none: the empirical model).
    floor : :class:`~microvib.disturbance.wheel_modes.BroadbandFloor` or None
        The broadband floor under the tones (not part of :meth:`wrench`, which is deterministic).
    speed_range : (float, float) or None
        The speeds the model was measured over [rad/s]; ``None`` for a model written by hand.
    """

    channels: dict
    speed: SpeedProfile
    axis: np.ndarray
    position: np.ndarray
    mount_point: np.ndarray
    modes: tuple = ()
    floor: object = None
    speed_range: tuple | None = None

    def frame(self):
        """Unit vectors ``e1, e2, e3`` of the wheel frame in {B}, each shape (3,)."""
        e3 = np.asarray(self.axis, dtype=float) / np.linalg.norm(self.axis)
        trial = np.array([1.0, 0.0, 0.0]) if abs(e3[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        e1 = trial - e3 * (trial @ e3)
        e1 /= np.linalg.norm(e1)
        return e1, np.cross(e3, e1), e3

    def _channel(self, name, omega, theta):
        """(n, 2) in-phase/quadrature sums ``sum C Omega^2 [cos, sin](h theta + phi)``."""
        hm = self.channels.get(name, Harmonics.empty())
        if hm.orders.size == 0:
            return np.zeros((omega.size, 2))
        arg = hm.orders[None, :] * theta[:, None] + hm.phases[None, :]
        amp = hm.coefficients[None, :] * omega[:, None] ** 2
        if self.modes:
            nu = np.abs(omega)[:, None] / (2 * np.pi)
            gain = amplification(self.modes, name, hm.orders[None, :] * nu, nu)
            amp, arg = amp * np.abs(gain), arg + np.angle(gain)
        return np.stack([np.sum(amp * np.cos(arg), axis=1), np.sum(amp * np.sin(arg), axis=1)], axis=1)

    def wrench(self, t) -> np.ndarray:
        """Wrench on the mount about the mount point, shape (n, 6). [N, N m]"""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        omega, theta = self.speed.speed(t), self.speed.angle(t)
        e1, e2, e3 = self.frame()
        radial = self._channel("radial_force", omega, theta)
        axial = self._channel("axial_force", omega, theta)[:, 1]
        rocking = self._channel("rocking_moment", omega, theta)
        twist = self._channel("axial_moment", omega, theta)[:, 1]
        force = radial[:, :1] * e1 + radial[:, 1:] * e2 + axial[:, None] * e3
        moment = rocking[:, :1] * e1 + rocking[:, 1:] * e2 + twist[:, None] * e3
        moment = moment + np.cross(self.position - self.mount_point, force)
        return np.concatenate([force, moment], axis=1)

    @property
    def harmonic_orders(self) -> list[float]:
        """The harmonic numbers with a non-zero coefficient on some channel, ascending."""
        return sorted({float(h) for hm in self.channels.values() for h, c in zip(hm.orders, hm.coefficients)
                       if c != 0})

    @property
    def is_run_up(self) -> bool:
        """Whether the speed changes over the profile (a run-up has no fixed tones)."""
        return self.speed.duration > 0 and self.speed.start != self.speed.end

    @property
    def max_frequency(self) -> float:
        """Highest tone frequency over the speed profile. [Hz]"""
        orders = [np.max(np.abs(h.orders)) for h in self.channels.values() if h.orders.size]
        return (max(orders) if orders else 0.0) * self.speed.max_speed / (2 * np.pi)


def wheel_tone_table(wheel: WheelModel):
    """The tones of a constant-speed wheel as a :class:`~microvib.disturbance.targets.ToneTable`.

    Raises ValueError for a speed profile that changes (a run-up has no fixed tones).
    """
    from .targets import ToneTable

    if wheel.is_run_up:
        raise ValueError("a run-up has no fixed tones; compare needs a constant-speed wheel")
    omega = wheel.speed.end
    orders = sorted({float(h) for hm in wheel.channels.values() for h in hm.orders})
    if omega == 0:
        raise ValueError("a wheel at zero speed has no tones to compare")
    if not any(np.any(hm.coefficients > 0) for hm in wheel.channels.values()):
        raise ValueError("the wheel has no harmonics with a non-zero coefficient: no tones to compare")
    freqs = np.array(orders) * abs(omega) / (2 * np.pi)
    # Each channel is linear in the harmonics: sample one period of each tone through wrench().
    from .spectrum import extract_tones
    period = 2 * np.pi / (abs(omega) * min(orders)) if orders else 1.0
    t = np.linspace(0.0, 4 * period, 4001)
    phasors = extract_tones(t, wheel.wrench(t), freqs)
    amps, phases = np.abs(phasors), np.angle(phasors)
    amps[amps < 1e-12 * max(amps.max(), 1e-300)] = 0.0
    return ToneTable(freqs, amps, np.where(amps > 0, phases, 0.0))
