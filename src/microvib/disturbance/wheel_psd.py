"""A wheel's random spectra: its speed-averaged harmonics and its broadband floor, as spectral targets.

**Speed-averaged harmonics.** At a constant speed ``Omega`` each harmonic ``h`` of the wheel model
(:class:`~microvib.disturbance.wheel.WheelModel`) is a tone at ``f = h Omega / 2 pi``, its phasor on the six
wheel-frame axes (two radial, axial; two rocking, axial moment) ``v_h(Omega)``: ``C Omega^2 A(f, nu)`` on the
radial axes as ``[1, -i]`` (a force turning with the wheel: e1 leads e2 by 90 deg), ``-i`` on the axial ones
(:meth:`WheelModel.wrench`'s ``cos`` and ``sin``), ``A`` the wheel's modal amplification. With the speed
uniformly distributed over ``[Omega_1, Omega_2]``, the harmonic's frequency is uniform over
``h [Omega_1, Omega_2] / 2 pi`` with density ``2 pi / (h (Omega_2 - Omega_1))``, and its power ``|v|^2 / 2``
is spread over it: the one-sided spectral matrix on the wheel axes is

    S_w(f) = sum_h  v_h v_h^H / 2  x  2 pi / (abs(h) (Omega_2 - Omega_1))     for f in h [Omega_1, Omega_2] / 2 pi

(``v`` at ``Omega = 2 pi f / h``). The channels of one harmonic are coherent (one speed, fixed phases);
different harmonics at one frequency come from different speeds and add as independent.

**The broadband floor** (:class:`~microvib.disturbance.wheel_modes.BroadbandFloor`): each wheel axis'
ASD squared, independent axes, averaged over the same speeds (the modes move with the speed).

Both are mapped to the base wrench about the mount point by ``T``: ``F_B = R F_w``,
``M_B = R M_w + (p - o) x R F_w`` (:meth:`WheelModel.wrench`), ``S_B = T S_w T^T``.
"""

from __future__ import annotations

import numpy as np

from ..errors import RequestError
from .spectral_target import SpectralTarget
from .wheel import CHANNEL_NAMES, WheelModel
from .wheel_modes import amplification

#: Speeds the floor is averaged over.
FLOOR_SPEEDS = 64
#: Each channel's wheel axes (indices into e1, e2, e3 forces, then e1, e2, e3 moments) and its phasor there.
AXES = {"radial_force": ((0, 1), (1.0, -1j)), "axial_force": ((2,), (-1j,)),
        "rocking_moment": ((3, 4), (1.0, -1j)), "axial_moment": ((5,), (-1j,))}


def wheel_to_base(wheel: WheelModel) -> np.ndarray:
    """``T`` (6, 6): the wheel-frame wrench about its centre to the base wrench about the mount point."""
    R = np.column_stack(wheel.frame())
    r = np.asarray(wheel.position, dtype=float) - np.asarray(wheel.mount_point, dtype=float)
    skew = np.array([[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]])
    T = np.zeros((6, 6))
    T[:3, :3], T[3:, 3:], T[3:, :3] = R, R, skew @ R
    return T


def _lines(resolution: float, band) -> np.ndarray:
    lo, hi = band
    if not (np.isfinite(resolution) and resolution > 0):
        raise RequestError("resolution", f"must be positive, got {resolution!r}")
    if not (0 < lo < hi and np.isfinite(hi)):
        raise RequestError("band", f"must be 0 < LO < HI, got {lo!r} {hi!r}")
    return np.arange(np.ceil(lo / resolution - 1e-9), np.floor(hi / resolution + 1e-9) + 1) * resolution


def speed_averaged_cpsd(wheel: WheelModel, speeds, frequencies, *, floor: bool = True) -> np.ndarray:
    """The base wrench's spectral matrix (m, 6, 6) at ``frequencies`` [Hz] for the speed uniform over
    ``speeds = (low, high)`` [rad/s] (the module docstring), with the floor where ``floor``."""
    low, high = (abs(float(s)) for s in speeds)
    if not high > low:
        raise RequestError("speeds", f"the speed range must have high > low, got {low:g} to {high:g} rad/s")
    f = np.asarray(frequencies, dtype=float)
    S = np.zeros((f.size, 6, 6), dtype=complex)
    orders = sorted({float(h) for hm in wheel.channels.values() for h, c in zip(hm.orders, hm.coefficients)
                     if c != 0 and h != 0})
    for h in orders:
        omega = 2 * np.pi * f / abs(h)                         # the speed that puts harmonic h at each line
        inside = (omega >= low) & (omega <= high)
        if not np.any(inside):
            continue
        w, nu = omega[inside], omega[inside] / (2 * np.pi)
        v = np.zeros((w.size, 6), dtype=complex)
        for name in CHANNEL_NAMES:
            hm = wheel.channels.get(name)
            if hm is None:
                continue
            for order, c, phase in zip(hm.orders, hm.coefficients, hm.phases):
                if order != h or c == 0:
                    continue
                gain = amplification(wheel.modes, name, h * nu, nu) if wheel.modes else 1.0
                phasor = c * w ** 2 * gain * np.exp(1j * phase)
                for axis, unit in zip(*AXES[name]):
                    v[:, axis] += unit * phasor
        density = 2 * np.pi / (abs(h) * (high - low))
        S[inside] += 0.5 * density * v[:, :, None] * np.conj(v[:, None, :])
    if floor and wheel.floor is not None:
        speeds_hz = np.linspace(low, high, FLOOR_SPEEDS) / (2 * np.pi)
        for name in CHANNEL_NAMES:
            power = np.mean([wheel.floor.at(name, f, wheel.modes, nu) ** 2 for nu in speeds_hz], axis=0)
            for axis in AXES[name][0]:
                S[:, axis, axis] += power
    T = wheel_to_base(wheel)
    return T @ S @ T.T


def wheel_spectral_target(wheel: WheelModel, speeds_rpm, *, resolution: float, band, floor: bool = True
                          ) -> SpectralTarget:
    """A random target: the wheel's speed-averaged spectrum over ``speeds_rpm = (low, high)`` on lines
    ``resolution`` [Hz] apart in ``band`` [Hz] (the module docstring)."""
    from .wheel import RPM
    lines = _lines(resolution, band)
    S = speed_averaged_cpsd(wheel, (speeds_rpm[0] * RPM, speeds_rpm[1] * RPM), lines, floor=floor)
    return SpectralTarget(lines, S)
