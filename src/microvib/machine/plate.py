"""A four-sensor piezoelectric force plate: eight channels to the wrench on the mount, and back.

The plate
---------
The common multi-component plates (Kistler's type 9257, 9281, 9287 and
their kin) stand on four tri-axial piezoelectric sensors at the corners of a
rectangle, and sum their charges into eight channels. In the maker's plate
frame ``{K}`` (x, y horizontal, **z down**, origin at the centre of the
sensor plane) sensor ``i`` sits at ``(x_i, y_i, 0)``::

          y_K
           ^
     2 (-a, +b)  +-----------+  1 (+a, +b)
                 |           |
                 |     +-----|---> x_K        (z_K points into the page: down)
                 |           |
     3 (-a, -b)  +-----------+  4 (+a, -b)

Channels: ``fx12`` (x force of sensors 1 + 2), ``fx34``, ``fy14``, ``fy23``,
``fz1`` ... ``fz4``, each the force that the load exerts **on** the plate, in
``{K}``. The maker's formulae (Kistler, "Force plate formulae") are the
resultant force and moment about the centre of the sensor plane::

    Fx = fx12 + fx34          Mx = b (fz1 + fz2 - fz3 - fz4)
    Fy = fy14 + fy23          My = a (-fz1 + fz2 + fz3 - fz4)
    Fz = fz1 + fz2 + fz3 + fz4
    Mz = b (-fx12 + fx34) + a (fy14 - fy23)

which is ``M = sum r_i x f_i`` for the positions above. The top surface lies
``az0`` from the sensor plane (negative: above it, z being down); the moment
about the point ``p`` of the top surface is ``M - p x F``, the maker's
``Mx' = Mx + Fy az0``, ``My' = My - Fx az0`` for ``p = (0, 0, az0)``.

What microvib makes of it
-------------------------
The simulator's mount point ``O`` sits on the top surface at ``mount_x,
mount_y`` (in ``{K}``), and components in the simulator's base frame ``{B}``
(z up) turn into components in ``{K}`` by ``R_KB = Rx(pi) Rz(yaw)``: with
``yaw = 0``, ``x_B = x_K``, ``y_B = -y_K``, ``z_B = -z_K``; ``yaw`` turns the
simulator about its own vertical on the plate. The
force on the plate is the force on the mount, so the plate measures our
base wrench (the wrench *on* the mount), expressed in ``{K}`` about the
sensor-plane centre: :meth:`ForcePlate.wrench_from_channels` undoes that,
:meth:`ForcePlate.channels_from_wrench` does it. Going to channels, the
eight channels are two more than the six wrench components; a rigid top
plate on four equal sensors splits the load so that the combinations the
wrench does not fix vanish (``fz1 - fz2 + fz3 - fz4`` and the in-plane
twist of the x/y pairs beyond what ``Mz`` asks), which is the least-norm
solution of the formulae above.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ModelError

#: The plate's channels, in the makers' order.
PLATE_CHANNELS = ("fx12", "fx34", "fy14", "fy23", "fz1", "fz2", "fz3", "fz4")


@dataclass(frozen=True)
class ForcePlate:
    """A four-sensor force plate and where the simulator stands on it.

    Attributes
    ----------
    sensor_offset_x, sensor_offset_y : float
        The makers' ``a`` and ``b``: half the distances between the sensors
        along ``x_K`` and ``y_K``. [m]
    sensor_depth : float
        Distance from the top surface down to the sensor plane (the makers'
        ``-az0``). [m]
    mount_x, mount_y : float
        The simulator's mount point ``O`` on the top surface, in ``{K}``. [m]
    yaw : float
        Turn of the simulator's base frame about the vertical against the
        plate (see the module docstring). [rad]
    """

    sensor_offset_x: float
    sensor_offset_y: float
    sensor_depth: float
    mount_x: float = 0.0
    mount_y: float = 0.0
    yaw: float = 0.0

    def __post_init__(self):
        for name in ("sensor_offset_x", "sensor_offset_y"):
            value = getattr(self, name)
            if not (np.isfinite(value) and 1e-3 <= value <= 10.0):
                raise ModelError(name, f"must lie in [0.001, 10] m, got {value!r}")
        for name in ("sensor_depth", "mount_x", "mount_y", "yaw"):
            value = getattr(self, name)
            if not (np.isfinite(value) and abs(value) <= 10.0):
                raise ModelError(name, f"must be a finite number of at most 10 in size, got {value!r}")
        if self.sensor_depth < 0:
            raise ModelError("sensor_depth", f"must not be negative (the sensors lie below the top), got "
                                             f"{self.sensor_depth!r}")

    @property
    def az0(self) -> float:
        """The makers' top-plane offset (negative: z points down). [m]"""
        return -self.sensor_depth

    @property
    def rotation_kb(self) -> np.ndarray:
        """``R_KB`` (3, 3): components in ``{B}`` to components in ``{K}``, ``Rx(pi) Rz(yaw)``."""
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return np.diag([1.0, -1.0, -1.0]) @ rz

    @property
    def mount_point(self) -> np.ndarray:
        """``O`` in ``{K}`` relative to the sensor-plane centre, shape (3,). [m]"""
        return np.array([self.mount_x, self.mount_y, self.az0])

    def _formulae(self) -> np.ndarray:
        """The makers' formulae as a matrix (6, 8): channels -> [F; M] in ``{K}`` about the sensor-plane centre."""
        a, b = self.sensor_offset_x, self.sensor_offset_y
        return np.array([
            [1, 1, 0, 0, 0, 0, 0, 0],            # Fx = fx12 + fx34
            [0, 0, 1, 1, 0, 0, 0, 0],            # Fy = fy14 + fy23
            [0, 0, 0, 0, 1, 1, 1, 1],            # Fz = fz1 + fz2 + fz3 + fz4
            [0, 0, 0, 0, b, b, -b, -b],          # Mx = b (fz1 + fz2 - fz3 - fz4)
            [0, 0, 0, 0, -a, a, a, -a],          # My = a (-fz1 + fz2 + fz3 - fz4)
            [-b, b, a, -a, 0, 0, 0, 0],          # Mz = b (-fx12 + fx34) + a (fy14 - fy23)
        ], dtype=float)

    def _mount_map(self) -> np.ndarray:
        """(6, 6): [F; M] in ``{K}`` about the sensor-plane centre -> our wrench on the mount about ``O`` in ``{B}``."""
        R = self.rotation_kb.T                    # {K} -> {B}
        px, py, pz = self.mount_point
        cross = np.array([[0.0, -pz, py], [pz, 0.0, -px], [-py, px, 0.0]])     # p x
        shift = np.eye(6)
        shift[3:, :3] = -cross                    # M_O = M - p x F
        rotate = np.zeros((6, 6))
        rotate[:3, :3] = rotate[3:, 3:] = R
        return rotate @ shift

    def wrench_from_channels(self, channels) -> np.ndarray:
        """The wrench on the mount about ``O`` in ``{B}`` (n, 6) [N, N m] from the eight channels (n, 8) [N]."""
        channels = np.atleast_2d(np.asarray(channels, dtype=float))
        if channels.shape[-1] != 8:
            raise ValueError(f"channels must have 8 columns ({', '.join(PLATE_CHANNELS)}), got {channels.shape}")
        return channels @ (self._mount_map() @ self._formulae()).T

    def channels_from_wrench(self, wrench) -> np.ndarray:
        """The eight channels (n, 8) [N] a rigid plate on four equal sensors gives for a wrench (n, 6) on the mount."""
        wrench = np.atleast_2d(np.asarray(wrench, dtype=float))
        if wrench.shape[-1] != 6:
            raise ValueError(f"wrench must have 6 columns, got {wrench.shape}")
        A = self._formulae()
        sensor_wrench = np.linalg.solve(self._mount_map(), wrench.T)                # [F; M] in {K}, (6, n)
        return (A.T @ np.linalg.solve(A @ A.T, sensor_wrench)).T                    # least norm: rigid plate
