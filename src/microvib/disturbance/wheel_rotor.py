"""A rigid rotor on a flexible mount: the force and moment it passes to a hard table.

A wheel's disturbance sources act on its rotor: the static imbalance ``U_s`` (its centre of mass ``epsilon``
off the spin axis, ``U_s = m epsilon``) and the dynamic imbalance ``U_d`` (its principal axis tilted by ``beta``
from the spin axis, ``U_d = |I_p - I_t| beta``) as a force ``U_s Omega^2`` and a moment ``U_d Omega^2`` turning
with the rotor; the bearings' harmonics as forces and moments at other orders; a broadband floor as random
forces at the bearings. Where the rotor meets the housing and the housing the table were rigid, the table would
measure these sources themselves: the empirical model (Masterson, Miller and Grogan, J. Sound Vib. 2002). The
rotor sits on a flexible mount instead (bearings, shaft, an isolator), and the table measures what the mount
passes: Masterson and Miller's analytical model, and the structural filter of the RWDMES tool.

Equations
---------
The rotor: mass ``m``, transverse and polar inertias ``I_t``, ``I_p`` about its centre of mass ``G``, spin
``Omega`` about ``e3``. The mount: radial stiffness and damping ``k_r``, ``c_r``, axial ``k_z``, ``c_z``, rocking
``k_t``, ``c_t``, all at the mount's elastic centre ``E = G + e e3``. In the wheel plane, write a vector as one
complex number, ``u = u_1 + i u_2``: ``u`` the translation of ``E``, ``psi = theta_1 + i theta_2`` the tilt,
``F`` and ``M`` the sources' force at ``G`` and moment about ``G``. The rotor's centre moves by ``u + i e psi``
(``theta x (-e e3)``), the tilt of a spinning rotor obeys ``I_t psi'' - i I_p Omega psi' = (moments)`` (the
gyroscopic term: ``dH/dt`` of ``H = I_p Omega e3`` tilted by ``psi``), and the mount's force at ``E`` has the
moment ``i e F`` about ``G``::

    m (u'' + i e psi'')                                = F - (k_r u + c_r u')
    I_t psi'' - i I_p Omega psi' + k_t psi + c_t psi' = M - i e (k_r u + c_r u')

The table receives what the mount passes, ``F_t = k_r u + c_r u'`` at ``E`` and ``k_t psi + c_t psi'``, so,
about ``G``, ``M_t = k_t psi + c_t psi' + i e F_t``. In steady state at ``exp(i w t)`` (``w > 0``: what
rotates forward; ``w < 0``: backward), with ``K_r = k_r + i w c_r``, ``K_t = k_t + i w c_t``::

    [ K_r - m w^2      -i e m w^2              ] [u  ]   [F]        [F_t]   [ K_r       0  ] [u  ]
    [ i e K_r          K_t - I_t w^2 + I_p Omega w ] [psi] = [M],       [M_t] = [ i e K_r   K_t ] [psi]

:meth:`RotorOnMount.transmissibility` is that matrix of ``(F_t, M_t)`` against ``(F, M)``. It is the identity
at ``w = 0`` (the sources themselves), and its modes are the roots of the determinant: two forward
(``Re w > 0``) and two backward. Along the axis, ``m z'' + c_z z' + k_z z = F_z`` passes
``(k_z + i w c_z) / (k_z - m w^2 + i w c_z)``; an axial moment (the motor's torque ripple, between the housing
and the rotor) reaches the table unfiltered.

Decoupled (``e = 0``) the matrix is diagonal: the force passes the mass-on-spring transmissibility, the
moment ``(k_t + i w c_t) / (k_t - I_t w^2 + I_p Omega w + i w c_t)``, which peaks at the forward whirl for
what rotates forward and at the backward whirl for what rotates backward: exactly the ``"mount"`` radial
and axial modes and the ``"rotor"`` whirls of :mod:`microvib.disturbance.wheel_modes`, each with a share of one
on its channel (:meth:`RotorOnMount.wheel_modes`). Coupled (``e != 0``), each channel passes all four modes and
the force and the moment pass into each other; the modal form then holds only approximately.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .wheel_modes import WheelMode


@dataclass(frozen=True)
class RotorOnMount:
    """A rigid rotor on a flexible mount (SI; the module's symbols).

    Attributes
    ----------
    mass : float
        ``m`` [kg]
    transverse_inertia, polar_inertia : float
        ``I_t``, ``I_p`` about the rotor's centre of mass [kg m^2]
    radial_stiffness, radial_damping : float
        ``k_r`` [N/m], ``c_r`` [N s/m] in each direction of the wheel plane
    axial_stiffness, axial_damping : float
        ``k_z`` [N/m], ``c_z`` [N s/m]
    rocking_stiffness, rocking_damping : float
        ``k_t`` [N m/rad], ``c_t`` [N m s/rad] about each axis of the wheel plane
    elastic_centre : float
        ``e``: the mount's elastic centre along the spin axis from the centre of mass [m] (0: decoupled)
    """

    mass: float
    transverse_inertia: float
    polar_inertia: float
    radial_stiffness: float
    radial_damping: float
    axial_stiffness: float
    axial_damping: float
    rocking_stiffness: float
    rocking_damping: float
    elastic_centre: float = 0.0

    @classmethod
    def from_modes(cls, *, mass, transverse_inertia, polar_inertia, radial_hz, radial_damping, axial_hz,
                   axial_damping, rocking_hz, rocking_damping, elastic_centre=0.0):
        """A mount given by its decoupled modes at rest: frequencies [Hz] and damping ratios."""
        k = lambda inertia, f: inertia * (2 * np.pi * f) ** 2                       # noqa: E731
        c = lambda inertia, f, zeta: 2 * zeta * np.sqrt(k(inertia, f) * inertia)    # noqa: E731
        return cls(mass, transverse_inertia, polar_inertia, k(mass, radial_hz), c(mass, radial_hz, radial_damping),
                   k(mass, axial_hz), c(mass, axial_hz, axial_damping), k(transverse_inertia, rocking_hz),
                   c(transverse_inertia, rocking_hz, rocking_damping), elastic_centre)

    @property
    def gyroscopic(self) -> float:
        """``a = I_p / I_t`` [-]"""
        return self.polar_inertia / self.transverse_inertia

    def _rest(self, stiffness, inertia, damping):
        return float(np.sqrt(stiffness / inertia) / (2 * np.pi)), float(damping / (2 * np.sqrt(stiffness * inertia)))

    @property
    def radial_mode(self):
        """``(f [Hz], zeta)`` of the radial translation alone."""
        return self._rest(self.radial_stiffness, self.mass, self.radial_damping)

    @property
    def axial_mode(self):
        """``(f [Hz], zeta)`` of the axial translation."""
        return self._rest(self.axial_stiffness, self.mass, self.axial_damping)

    @property
    def rocking_mode(self):
        """``(f0 [Hz], zeta)`` of the rocking alone, at rest."""
        return self._rest(self.rocking_stiffness, self.transverse_inertia, self.rocking_damping)

    def transmissibility(self, frequency, speed_hz):
        """The module's matrix, shape ``(..., 2, 2)``: ``(F_t, M_t)`` against ``(F, M)`` in the wheel plane.

        ``frequency`` [Hz] is signed: positive for what rotates forward, negative for backward;
        ``speed_hz`` the spin [rev/s]. Complex, broadcast.
        """
        w = 2 * np.pi * np.asarray(frequency, dtype=float)
        spin = 2 * np.pi * np.asarray(speed_hz, dtype=float)
        w, spin = np.broadcast_arrays(w, spin)
        e, m = self.elastic_centre, self.mass
        kr = self.radial_stiffness + 1j * w * self.radial_damping
        kt = self.rocking_stiffness + 1j * w * self.rocking_damping
        z = np.empty(w.shape + (2, 2), dtype=complex)
        z[..., 0, 0] = kr - m * w**2
        z[..., 0, 1] = -1j * e * m * w**2
        z[..., 1, 0] = 1j * e * kr
        z[..., 1, 1] = kt - self.transverse_inertia * w**2 + self.polar_inertia * spin * w
        out = np.zeros_like(z)
        out[..., 0, 0] = kr
        out[..., 1, 0] = 1j * e * kr
        out[..., 1, 1] = kt
        return out @ np.linalg.inv(z)

    def axial_transmissibility(self, frequency):
        """``(k_z + i w c_z) / (k_z - m w^2 + i w c_z)`` at ``frequency`` [Hz] (complex)."""
        w = 2 * np.pi * np.asarray(frequency, dtype=float)
        kz = self.axial_stiffness + 1j * w * self.axial_damping
        return kz / (kz - self.mass * w**2)

    def whirls(self, speed_hz):
        """The in-plane modes at spin ``speed_hz`` [rev/s]: ``(frequency [Hz] (4,), damping ratio (4,))``, roots of
        the determinant, the backward two (negative frequencies) first, ascending."""
        spin = 2 * np.pi * float(speed_hz)
        m, e, it = self.mass, self.elastic_centre, self.transverse_inertia
        P = np.polynomial.Polynomial
        kr = P([self.radial_stiffness, 1j * self.radial_damping])
        kt = P([self.rocking_stiffness, 1j * self.rocking_damping])
        w2 = P([0, 0, 1])
        det = (kr - m * w2) * (kt - it * w2 + self.polar_inertia * spin * P([0, 1])) - e**2 * m * w2 * kr
        roots = det.roots()
        roots = roots[np.argsort(roots.real)]
        return roots.real / (2 * np.pi), roots.imag / np.abs(roots)

    def wheel_modes(self) -> tuple:
        """The decoupled mount as the modal form of :mod:`.wheel_modes` (exact there): a radial and an axial
        ``"mount"`` mode and the two ``"rotor"`` whirls, each with a share of one on its channel.

        Raises ValueError for a coupled mount (``elastic_centre != 0``), which the modal form only approximates.
        """
        if self.elastic_centre != 0:
            raise ValueError("a coupled mount (elastic_centre != 0) has no exact modal form")
        fr, zr = self.radial_mode
        fz, zz = self.axial_mode
        f0, zt = self.rocking_mode
        a = self.gyroscopic
        return (WheelMode("forward_whirl", f0, zt, {"rocking_moment": 1.0}, a, "rotor"),
                WheelMode("backward_whirl", f0, zt, {"rocking_moment": 1.0}, a, "rotor"),
                WheelMode("radial", fr, zr, {"radial_force": 1.0}, 0.0, "mount"),
                WheelMode("axial", fz, zz, {"axial_force": 1.0}, 0.0, "mount"))


@dataclass(frozen=True)
class RotorWheel:
    """A wheel described by its physics: a rotor on its mount, the sources on the rotor, and where it stands.

    Attributes
    ----------
    rotor : RotorOnMount
    sources : dict[str, Harmonics]
        Per channel (keys of :data:`~microvib.disturbance.wheel.CHANNEL_NAMES`) the sources' harmonics as the
        empirical model writes them (``C`` [kg m or kg m^2], phase [rad]): what a table would measure were
        the mount rigid. Order 1 of the radial force is the static imbalance, of the rocking moment the
        dynamic imbalance.
    floor_asd : dict[str, float]
        Per channel the broadband source's ASD on each of its axes, white [N/sqrt(Hz) or N m/sqrt(Hz)].
    centre : ndarray (3,)
        The rotor's centre of mass in the table's frame [m]; the spin axis is the table's z.
    """

    rotor: RotorOnMount
    sources: dict
    floor_asd: dict
    centre: np.ndarray

    def wheel_model(self):
        """The same wheel as a :class:`~microvib.disturbance.wheel.WheelModel` on the table (mount point at its
        origin): the sources with the modal form of the decoupled mount (:meth:`RotorOnMount.wheel_modes`, exact)
        and the floor as a white source through it. What ``microvib wheel record`` synthesises."""
        from .wheel import SpeedProfile, WheelModel
        from .wheel_modes import BroadbandFloor

        floor = BroadbandFloor(np.array([1e-3, 1e6]), {c: np.full(2, float(v)) for c, v in self.floor_asd.items()})
        return WheelModel(dict(self.sources), SpeedProfile(0.0, 0.0), np.array([0.0, 0.0, 1.0]),
                          np.asarray(self.centre, dtype=float), np.zeros(3), self.rotor.wheel_modes(), floor)
