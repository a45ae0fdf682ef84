"""The limits a machine's declarations set, and what a drive would make of them before it is played.

A play is refused when a leg would pass any limit that anything declares: the design's model file, a rig file,
the virtual rig a :class:`~microvib.machine.rig_player.RigPlayer` plays (``[legs] max_force, max_stroke, max_rms_force``,
``[actuators] max_current, max_voltage, max_rms_current``). The tightest of each quantity and kind is kept, with who
declared it (:class:`PlayLimits`). A drive of leg forces gives its force exactly; the stroke, and with coils the
currents and voltages, are the small-motion model's prediction (:func:`predicted_leg_quantities`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import LimitError
from ..mechanics.model import Simulator

#: The quantities a play is checked for, their unit and the attribute that declares each (``legs`` or ``actuators``).
PLAY_QUANTITIES = {"force": ("N", "max_force", "max_rms_force"), "stroke": ("m", "max_stroke", None),
                   "current": ("A", "max_current", "max_rms_current"), "voltage": ("V", "max_voltage", None)}
#: Longest stretch of frequency lines solved at once when predicting a play's leg quantities (memory).
_LINES_AT_ONCE = 8192


@dataclass(frozen=True)
class DeclaredLimit:
    """One limit: ``quantity`` (a key of :data:`PLAY_QUANTITIES`), ``kind`` ("peak" or "rms"), its ``value`` in
    the quantity's SI unit, and who declared it (``source``: "the rig file example_rig.toml", ...)."""

    quantity: str
    kind: str
    value: float
    source: str

    @property
    def unit(self) -> str:
        return PLAY_QUANTITIES[self.quantity][0]

    @property
    def name(self) -> str:
        attribute = PLAY_QUANTITIES[self.quantity][1 if self.kind == "peak" else 2]
        return attribute or f"max_{self.kind}_{self.quantity}"


class PlayLimitError(LimitError):
    """A play refused before it was played: which leg, which limit (and who declared it), the peak or RMS."""

    def __init__(self, limit: DeclaredLimit, leg: int, value: float, time: float | None, what: str):
        self.limit, self.leg, self.value, self.time, self.what = limit, leg, value, time, what
        at = f" at t = {time:.4f} s" if time is not None else ""
        predicted = " (predicted by the model)" if limit.quantity in ("stroke", "voltage", "current") else ""
        super().__init__(f"{what} not played: leg {leg + 1} would reach {'an RMS' if limit.kind == 'rms' else 'a peak'}"
                         f" {limit.quantity} of {value:.4g} {limit.unit}{at}{predicted}, beyond {limit.name} = "
                         f"{limit.value:g} {limit.unit} of {limit.source}")

    def summary(self) -> dict:
        return {"play": self.what, "leg": self.leg + 1, "quantity": self.limit.quantity, "kind": self.limit.kind,
                "limit": self.limit.value, "unit": self.limit.unit, "declared_by": self.limit.source,
                "value": self.value, "time_s": self.time}


@dataclass(frozen=True)
class PlayLimits:
    """The limits every play is checked against before it is played: the tightest of each quantity and kind that
    any declaration makes (the design's model file, a rig file, ...), with who declared it."""

    limits: tuple = ()

    @classmethod
    def declared_by(cls, model: Simulator, source: str) -> "PlayLimits":
        """The limits a model declares: ``[legs] max_force, max_stroke, max_rms_force`` and ``[actuators]
        max_current, max_voltage, max_rms_current``."""
        out = []
        coils = model.actuators
        for quantity, (_, peak, rms) in PLAY_QUANTITIES.items():
            holder = coils if quantity in ("current", "voltage") else model
            if holder is None:
                continue
            for kind, attribute in (("peak", peak), ("rms", rms)):
                value = getattr(holder, attribute, None) if attribute else None
                if value is not None:
                    out.append(DeclaredLimit(quantity, kind, float(value), source))
        return cls(tuple(out))

    def __or__(self, other: "PlayLimits") -> "PlayLimits":
        best = {}
        for limit in self.limits + other.limits:
            key = (limit.quantity, limit.kind)
            if key not in best or limit.value < best[key].value:
                best[key] = limit
        return PlayLimits(tuple(best.values()))

    def __bool__(self) -> bool:
        return bool(self.limits)

    def describe(self) -> str:
        return "; ".join(f"{lim.name} = {lim.value:g} {lim.unit} ({lim.source})" for lim in self.limits) or "none"

    def source_of(self, quantity: str, kind: str = "peak") -> str:
        return next((lim.source for lim in self.limits if (lim.quantity, lim.kind) == (quantity, kind)), "")

    def applied_to(self, model: Simulator) -> Simulator:
        """``model`` with these peak limits as its own (what :func:`~microvib.planning.envelope.target_margin` and
        :func:`~microvib.planning.random_drive.check_random_limits` read)."""
        import dataclasses

        peak = {lim.quantity: lim.value for lim in self.limits if lim.kind == "peak"}
        changes = {key: peak[q] for q, key in (("force", "max_force"), ("stroke", "max_stroke")) if q in peak}
        if model.actuators is not None:
            coils = {key: peak[q] for q, key in (("current", "max_current"), ("voltage", "max_voltage")) if q in peak}
            if coils:
                changes["actuators"] = dataclasses.replace(model.actuators, **coils)
        return model.replace(**changes) if changes else model

    def check(self, model: Simulator, time, drive, *, what: str = "the drive") -> dict:
        """Raise :class:`PlayLimitError` where ``drive`` (n, 6) on ``model`` would pass a limit; else return each
        checked quantity's largest peak and RMS over the legs (:func:`predicted_leg_quantities`)."""
        if not self.limits:
            return {}
        quantities = predicted_leg_quantities(model, time, drive, needed={lim.quantity for lim in self.limits})
        out = {}
        for limit in self.limits:
            signal = quantities.get(limit.quantity)
            if signal is None:
                continue
            values = np.max(np.abs(signal), axis=0) if limit.kind == "peak" else np.sqrt(np.mean(signal**2, axis=0))
            leg = int(np.argmax(values))
            out[f"{limit.kind}_{limit.quantity}"] = float(values[leg])
            if values[leg] > limit.value:
                at = float(np.asarray(time)[int(np.argmax(np.abs(signal[:, leg])))]) if limit.kind == "peak" else None
                raise PlayLimitError(limit, leg, float(values[leg]), at, what)
        return out


def predicted_leg_quantities(model: Simulator, time, drive, *, needed=("force", "stroke", "current", "voltage")
                             ) -> dict:
    """Each leg's force [N], stroke [m] and, with coils, current [A] and coil voltage [V] (each (n, 6)) under a
    drive ``drive`` (n, 6) sampled at ``time`` (n,), to the order of the motion (the small-motion model about the
    nominal pose, eqs. 43, 48; the coils' electrics of :mod:`~microvib.mechanics.actuators`).

    A drive of leg forces gives its own force (times ``force_gain``) exactly and the stroke ``J X(w) F``; amplifier
    commands give the coils' currents through their amplifier and, for a voltage amplifier, the back-EMF of the
    legs' motion, ``(K - w^2 M + i w C + i w J^T D J) X = J^T B u``. Computed line by line on the drive's
    spectrum, zero-padded by a quarter so that the record's ends do not wrap into each other.
    """
    from scipy import fft as sp_fft

    from ..mechanics.small_motion import _small_motion_matrices

    t = np.asarray(time, dtype=float)
    u = np.asarray(drive, dtype=float)
    coils = model.actuators
    out = {}
    if coils is None:
        force = u * model.force_gain[None, :]
        out["force"] = force
        if "stroke" not in needed:
            return out
    n = u.shape[0]
    size = sp_fft.next_fast_len(int(n * 1.25) + 16)
    dt = float(t[1] - t[0]) if n > 1 else 1.0
    freqs = np.fft.rfftfreq(size, dt)
    spectrum = np.fft.rfft(force if coils is None else u, size, axis=0)
    M, C, K, J = _small_motion_matrices(model)
    stroke = np.empty_like(spectrum)
    current = np.empty_like(spectrum) if coils is not None else None
    voltage = np.empty_like(spectrum) if coils is not None else None
    for lo in range(0, freqs.size, _LINES_AT_ONCE):
        f = freqs[lo:lo + _LINES_AT_ONCE]
        w = 2 * np.pi * f[:, None, None]
        dynamic = K[None] - w**2 * M[None] + 1j * w * C[None]
        x_in = spectrum[lo:lo + _LINES_AT_ONCE]
        if coils is None:
            X = np.linalg.solve(dynamic, (J.T @ x_in.T).T[..., None])[..., 0]
            stroke[lo:lo + f.size] = X @ J.T
            continue
        G, Kf = coils.amplifier_gain, coils.force_constant
        z = coils.resistance[None] + 1j * 2 * np.pi * f[:, None] * coils.inductance[None]
        if coils.amplifier == "current":
            lag = 1.0 if coils.current_bandwidth is None else 1.0 / (1 + 1j * f[:, None] / coils.current_bandwidth)
            i = lag * G[None] * x_in
            X = np.linalg.solve(dynamic, np.einsum("ji,kj->ki", J, Kf[None] * i)[..., None])[..., 0]
        else:
            back = 1j * w * np.einsum("ji,kj,jl->kil", J, Kf[None] ** 2 / z, J)
            X = np.linalg.solve(dynamic + back, np.einsum("ji,kj->ki", J, Kf[None] * G[None] * x_in / z)[..., None]
                                )[..., 0]
            i = (G[None] * x_in - Kf[None] * 1j * 2 * np.pi * f[:, None] * (X @ J.T)) / z
        legs = X @ J.T
        stroke[lo:lo + f.size] = legs
        current[lo:lo + f.size] = i
        voltage[lo:lo + f.size] = z * i + Kf[None] * 1j * 2 * np.pi * f[:, None] * legs
    back_in_time = lambda s: np.fft.irfft(s, size, axis=0)[:n]          # noqa: E731
    out["stroke"] = back_in_time(stroke)
    if coils is not None:
        out["current"] = back_in_time(current)
        out["voltage"] = back_in_time(voltage)
        out["force"] = out["current"] * coils.force_constant[None, :]
    return out
