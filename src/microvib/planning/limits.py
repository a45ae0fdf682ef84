"""Actuator limits: running per-leg peaks of a drive, checked chunk by chunk as it is written."""

from __future__ import annotations

import numpy as np

from ..mechanics import compiled
from ..errors import LimitError, MicrovibError
from ..mechanics.model import Simulator
from ..mechanics.simulation import Trajectory


def check_limit(name: str, limit, unit: str, time, signal, explain=None) -> None:
    """Raise :class:`LimitError` if a leg's ``signal`` (n, 6) exceeds ``limit``, naming the leg, peak and time.

    ``explain(leg_signal) -> str``, when given, adds to the message (the driving frequency).
    """
    if limit is None:
        return
    peak = np.max(np.abs(signal), axis=0)
    leg = int(np.argmax(peak))
    if peak[leg] > limit:
        k = int(np.argmax(np.abs(signal[:, leg])))
        raise LimitError(f"leg {leg + 1} exceeds max_{name} = {limit:g} {unit}: peak {peak[leg]:.4g} {unit} at "
                         f"t = {time[k]:.6f} s" + (explain(signal[:, leg]) if explain else ""))


def check_drive_limits(model: Simulator, time, drive) -> None:
    """A drive's own limits: ``max_force`` for leg forces; for amplifier commands the amplifier's output
    (``max_voltage`` or ``max_current``, the command times the gain)."""
    coils = model.actuators
    if coils is None:
        check_limit("force", model.max_force, "N", time, drive)
    elif coils.amplifier == "voltage":
        check_limit("voltage", coils.max_voltage, "V", time, drive * coils.amplifier_gain)
    else:
        check_limit("current", coils.max_current, "A", time, drive * coils.amplifier_gain)


class DriveMonitor:
    """Running per-leg peaks of a drive as it is planned, and its actuator limits.

    Feed it the planned trajectory chunk by chunk (:meth:`update`); it keeps
    the peak force, stroke (leg length change) and leg velocity of each leg
    and raises :class:`LimitError` at the first chunk where a leg exceeds
    the model's ``max_force`` or ``max_stroke``, naming the leg, the time of
    the chunk's peak and the frequency that drives it: the target tone (from
    ``frequencies`` [Hz], when given) with the largest amplitude in the
    offending signal over the chunk, else the peak of its spectrum.
    """

    def __init__(self, model: Simulator, frequencies=None, *, check: bool = True):
        self.model, self.check = model, check
        self.frequencies = None if frequencies is None or not len(frequencies) else np.asarray(frequencies)
        self.peak_force, self.peak_stroke, self.peak_velocity = np.zeros(6), np.zeros(6), np.zeros(6)

    def update(self, trajectory: Trajectory) -> None:
        for name, values in (("leg force", trajectory.leg_forces), ("pose", trajectory.pose),
                             ("twist", trajectory.twist)):
            bad = np.argwhere(~np.isfinite(values))
            if bad.size:
                k, j = bad[0]
                raise MicrovibError(f"planning produced a non-finite {name} (column {j + 1}) at "
                                    f"t = {trajectory.time[k]:.6f} s: the target is too large for the model")
        stroke, velocity = compiled.leg_motion(self.model, trajectory.pose, trajectory.twist)
        self.peak_force = np.maximum(self.peak_force, np.max(np.abs(trajectory.leg_forces), axis=0))
        self.peak_stroke = np.maximum(self.peak_stroke, np.max(np.abs(stroke), axis=0))
        self.peak_velocity = np.maximum(self.peak_velocity, np.max(np.abs(velocity), axis=0))
        if not self.check:
            return
        for name, limit, unit, signal in (("force", self.model.max_force, "N", trajectory.leg_forces),
                                          ("stroke", self.model.max_stroke, "m", stroke)):
            check_limit(name, limit, unit, trajectory.time, signal,
                        lambda leg_signal: f", driven mostly by "
                                           f"{self._driving_frequency(trajectory.time, leg_signal):.4g} Hz")

    def _driving_frequency(self, time, signal):
        if self.frequencies is not None:
            from ..disturbance.spectrum import extract_tones
            phasors = extract_tones(time, signal[:, None], self.frequencies)
            return float(self.frequencies[int(np.argmax(np.abs(phasors[:, 0])))])
        spectrum = np.abs(np.fft.rfft(signal))
        freqs = np.fft.rfftfreq(signal.size, time[1] - time[0])
        return float(freqs[1 + int(np.argmax(spectrum[1:]))])

    def summary(self) -> list[dict]:
        """Per leg: peak force [N], peak stroke [m], peak velocity [m/s]."""
        return [{"leg": i + 1, "peak_force_n": float(self.peak_force[i]), "peak_stroke_m": float(self.peak_stroke[i]),
                 "peak_velocity_m_s": float(self.peak_velocity[i])} for i in range(6)]


# Every play is checked against every limit declared: the machine layer holds them (:mod:`..machine.limits`).
from ..machine.limits import DeclaredLimit, PlayLimitError, PlayLimits, predicted_leg_quantities  # noqa: E402,F401
