"""A wheel's channels: what each is, in the wheel's frame (``e3`` the spin axis)."""

#: The wheel's channels (:mod:`microvib.disturbance.wheel`).
CHANNEL_NAMES = ("radial_force", "axial_force", "rocking_moment", "axial_moment")
#: The channels that rotate in the wheel plane (two axes each); the others lie along the spin axis.
ROTATING_CHANNELS = ("radial_force", "rocking_moment")
#: Axes of the wheel frame (forces e1, e2, e3, then moments) that make each channel.
CHANNEL_AXES = {"radial_force": (0, 1), "axial_force": (2,), "rocking_moment": (3, 4), "axial_moment": (5,)}
