"""What a force table measures under a wheel whose model is known: synthetic records for fits and checks.

A wheel ``model`` whose ``mount_point`` is the table's origin and whose ``axis`` and ``position`` are the
spin axis and the wheel's centre in the table's frame gives, through
:meth:`~microvib.disturbance.wheel.WheelModel.wrench`, the deterministic part of the table's record: the
harmonics through the modes' transmissibility. Its broadband floor is added as Gaussian noise with the floor's
ASD through the modes at the record's speed (:class:`~microvib.disturbance.wheel_modes.BroadbandFloor`): on an
axial channel its own; on a rotating channel as ``x_1 + i x_2``, its part that rotates forward through the
forward branch and its part that rotates backward through the backward branch (an isotropic source, each axis
the mean of the two), then carried to the table's origin as the tones are. Randomness comes only from the
``rng`` given.

This is the model's own formula: a fit checked on these records proves only that it inverts it. The wheel
integrated in an engine (:mod:`microvib.machine.wheel_engine`), which this synthesis is checked against, is
the truth a fit is validated on.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .wheel import CHANNEL_AXES, SpeedProfile

#: Length of the blocks over which a run-up's floor is coloured at one speed. [s]
FLOOR_BLOCK_S = 1.0


def _coloured(n, fs, asd_of_f, rng):
    """``n`` samples of Gaussian noise whose one-sided ASD is ``asd_of_f(f)`` (frequency-domain shaping of
    white noise: a unit-variance white sequence has one-sided PSD ``2 / fs``)."""
    spectrum = np.fft.rfft(rng.standard_normal(n))
    f = np.fft.rfftfreq(n, 1.0 / fs)
    return np.fft.irfft(spectrum * asd_of_f(f) * np.sqrt(fs / 2.0), n)


def _rotating(n, fs, asd_plus, asd_minus, rng):
    """``(n, 2)`` axes of an isotropic source whose part rotating forward has the two-sided ASD ``asd_plus(f)`` and
    the part rotating backward ``asd_minus(f)`` (``f > 0``): complex white noise ``z`` (two-sided PSD ``2 / fs``)
    shaped on its positive and negative frequencies."""
    spectrum = np.fft.fft(rng.standard_normal(n) + 1j * rng.standard_normal(n))
    f = np.fft.fftfreq(n, 1.0 / fs)
    shape = np.where(f >= 0, asd_plus(np.abs(f)), asd_minus(np.abs(f))) * np.sqrt(fs / 2.0)
    z = np.fft.ifft(spectrum * shape)
    return np.stack([z.real, z.imag], axis=1)


def _floor_block(model, n, fs, speed_hz, rng):
    """(n, 6) floor in the wheel frame's axes ``e1, e2, e3`` (forces then moments) at one speed."""
    out = np.zeros((n, 6))
    if model.floor is None:
        return out
    for channel, columns in CHANNEL_AXES.items():
        if channel not in model.floor.asd:
            continue
        if len(columns) == 2:
            out[:, columns] = _rotating(
                n, fs, lambda f, ch=channel: model.floor.at(ch, f, model.modes, speed_hz, "+"),
                lambda f, ch=channel: model.floor.at(ch, f, model.modes, speed_hz, "-"), rng)
        else:
            out[:, columns[0]] = _coloured(n, fs, lambda f, ch=channel: model.floor.at(ch, f, model.modes, speed_hz),
                                           rng)
    return out


def _to_table(model, local):
    """Wheel-frame forces and moments (n, 6) at the wheel's centre, as a wrench about the table's origin."""
    e = np.stack(model.frame(), axis=1)            # columns e1, e2, e3
    force, moment = local[:, :3] @ e.T, local[:, 3:] @ e.T
    moment = moment + np.cross(model.position - model.mount_point, force)
    return np.concatenate([force, moment], axis=1)


def floor_noise(model, time, rng) -> np.ndarray:
    """The wheel's broadband floor at ``time`` (n,) [s] as a wrench about the table's origin, (n, 6).

    At constant speed it is coloured at that speed; over a run-up, in blocks of :data:`FLOOR_BLOCK_S`
    cross-faded with sine windows (whose squares sum to one, so the variance stays even).
    """
    time = np.asarray(time, dtype=float)
    n, fs = time.size, 1.0 / (time[1] - time[0])
    if not model.is_run_up:
        return _to_table(model, _floor_block(model, n, fs, abs(model.speed.end) / (2 * np.pi), rng))
    hop = max(int(round(FLOOR_BLOCK_S * fs / 2)), 8)
    length = 2 * hop
    window = np.sin(np.pi * (np.arange(length) + 0.5) / length)
    local = np.zeros((n + length, 6))
    for start in range(-hop, n, hop):
        middle = min(max(start + hop, 0), n - 1)
        block = _floor_block(model, length, fs, abs(model.speed.speed(time[middle])) / (2 * np.pi), rng)
        lo = start + hop
        local[lo:lo + length] += window[:, None] * block
    return _to_table(model, local[hop:hop + n])


def tachometer(angle) -> np.ndarray:
    """A once-per-revolution pulse train (1 for the first 5 % of each revolution, else 0) at wheel ``angle``."""
    return (np.mod(np.asarray(angle, dtype=float), 2 * np.pi) < 0.05 * 2 * np.pi).astype(float)


def measure(model, *, duration: float, rate: float, rng, speed_rpm: float | None = None,
            run_up: tuple | None = None):
    """``(time (n,), wrench (n, 6), speed (n,) [rad/s], angle (n,) [rad])`` of the table's record.

    Either ``speed_rpm`` (constant) or ``run_up = (start_rpm, end_rpm)`` over ``duration``. Each
    record starts at a random wheel angle, as a real one does.
    """
    rpm = 2 * np.pi / 60.0
    if (speed_rpm is None) == (run_up is None):
        raise ValueError("give speed_rpm or run_up")
    profile = (SpeedProfile(speed_rpm * rpm, speed_rpm * rpm) if speed_rpm is not None
               else SpeedProfile(run_up[0] * rpm, run_up[1] * rpm, duration))
    model = replace(model, speed=profile)
    time = np.arange(int(round(duration * rate))) / rate
    offset = rng.uniform(0, 2 * np.pi)
    shifted = replace(model, channels={k: replace(h, phases=h.phases + h.orders * offset)
                                       for k, h in model.channels.items()})
    wrench = shifted.wrench(time) + floor_noise(model, time, rng)
    return time, wrench, profile.speed(time), profile.angle(time) + offset
