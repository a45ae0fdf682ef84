"""A fitted wheel against a record it was not fitted to: the model's tones, or a simulator's, against the record's.

The record (:class:`~microvib.files.wheel_records.WheelRecord`, constant speed) is in the table's frame about its
origin. Its tones are fitted at the wheel's harmonic frequencies (:func:`~.spectrum.extract_tones`), each with
its own standard error from the record's floor around it (:func:`local_tone_noise`: near a mode the floor is many
times its mean, and so is a tone's uncertainty there). The wheel's angle at the record's start is unknown, so
amplitudes are compared, not phases. For a simulator's measurement the record is first carried onto the
simulator as the wheel model places it: forces and moments about the wheel's centre on the wheel's axes, then
onto {B}'s axes (the wheel frame built the same way from each spin axis) and about the mount point,
``M_O = M_centre + (position - O) x F``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .spectrum import extract_tones
from .wheel import SpeedProfile, wheel_tone_table
from .wheel_spectra import to_wheel_frame, wheel_frame


@dataclass(frozen=True)
class ToneCheck:
    """Per tone ``frequencies`` (k,) and axis (6): the record's amplitude and its standard error, and the other's."""

    frequencies: np.ndarray
    record: np.ndarray           # (k, 6)
    record_sigma: np.ndarray     # (k, 6) each tone's standard error per quadrature, from the floor around it
    other: np.ndarray            # (k, 6)

    def rows(self, min_snr: float = 10.0):
        """``(f, axis, record, sigma, other, error %)`` where the record's tone stands ``min_snr`` sigmas out."""
        out = []
        for k, f in enumerate(self.frequencies):
            for c in range(6):
                a, s = self.record[k, c], self.record_sigma[k, c]
                if np.isfinite(a) and a > min_snr * s:
                    out.append((float(f), c, float(a), float(s), float(self.other[k, c]),
                                float(100 * (self.other[k, c] / a - 1))))
        return out


def local_tone_noise(time, signal, frequencies, lines: int = 12):
    """Each tone's standard error per quadrature (k, 6) in a record ``signal`` (n, 6) of ``time`` (n,): ``sqrt(S / T)``
    with ``S`` the mean Welch PSD over ``lines`` lines either side of it, the tones' own lines left out; where the
    floor is flat this is the least-squares fit's own error, near a mode it is the mode's."""
    from scipy import signal as sps

    time, signal = np.asarray(time, float), np.nan_to_num(np.asarray(signal, float))
    fs, duration = 1.0 / (time[1] - time[0]), time[-1] - time[0]
    nperseg = int(2 ** np.floor(np.log2(max(time.size / 4, 64))))
    f, p = sps.welch(signal, fs=fs, window="hann", nperseg=nperseg, noverlap=nperseg // 2, axis=0)
    df = f[1] - f[0]
    centre = np.round(np.asarray(frequencies, float) / df).astype(int)
    cut = np.zeros(f.size, bool)
    for k in centre:
        cut[max(k - 3, 0):k + 4] = True
    out = np.empty((centre.size, signal.shape[1]))
    for n, k in enumerate(centre):
        around = np.arange(max(k - lines - 3, 0), min(k + lines + 4, f.size))
        around = around[~cut[around]]
        if around.size == 0:
            around = np.arange(max(k - 3 * lines, 0), min(k + 3 * lines, f.size))
        out[n] = np.sqrt(np.mean(p[around], axis=0) / duration)
    return out


def model_at_speed(model, speed_rpm: float):
    """``model`` at constant ``speed_rpm``; ValueError outside the speeds it was measured over."""
    omega = speed_rpm * np.pi / 30
    if model.speed_range is not None and not model.speed_range[0] * (1 - 1e-9) <= omega <= model.speed_range[1] * (
            1 + 1e-9):
        lo, hi = (v * 30 / np.pi for v in model.speed_range)
        raise ValueError(f"{speed_rpm:g} rpm is outside the measured range {lo:g}-{hi:g} rpm of this fitted wheel")
    return replace(model, speed=SpeedProfile(omega, omega))


def record_in_simulator(record, *, spin_axis, centre, model):
    """The record's wrench (n, 6) carried onto the simulator where ``model`` places the wheel (module's formula)."""
    local = to_wheel_frame(record.wrench, spin_axis, centre)
    frame = wheel_frame(model.axis)                       # rows e1, e2, e3 in {B}
    force, moment = local[:, :3] @ frame, np.nan_to_num(local[:, 3:]) @ frame
    moment = moment + np.cross(model.position - model.mount_point, force)
    return np.concatenate([force, moment], axis=1)


def check_model(record, model, *, spin_axis, centre) -> ToneCheck:
    """The wheel model's tones at the record's speed, in the table's frame, against the record's."""
    rpm = float(np.mean(record.speed)) * 30 / np.pi
    on_table = replace(model_at_speed(model, rpm), axis=np.asarray(spin_axis, float),
                       position=np.asarray(centre, float), mount_point=np.zeros(3))
    tones = wheel_tone_table(on_table)
    wrench = np.nan_to_num(record.wrench)
    measured = extract_tones(record.time, wrench, tones.frequencies)
    sigma = local_tone_noise(record.time, wrench, tones.frequencies)
    other = tones.amplitudes.copy()
    if not record.has_axial_moment:
        measured[:, 5], other[:, 5] = np.nan, np.nan
    return ToneCheck(tones.frequencies, np.abs(measured), sigma, other)


def check_simulator(record, model, time, measured, *, spin_axis, centre, window=None) -> ToneCheck:
    """A simulator's measured wrench (n, 6) in {B} about the mount point against the record carried there."""
    rpm = float(np.mean(record.speed)) * 30 / np.pi
    tones = wheel_tone_table(model_at_speed(model, rpm))
    carried = record_in_simulator(record, spin_axis=spin_axis, centre=centre, model=model)
    ref = extract_tones(record.time, carried, tones.frequencies)
    sigma = local_tone_noise(record.time, carried, tones.frequencies)
    got = extract_tones(time, measured, tones.frequencies, window=window)
    ref = np.abs(ref)
    if not record.has_axial_moment:
        ref[:, 5] = np.nan
    return ToneCheck(tones.frequencies, ref, sigma, np.abs(got))
