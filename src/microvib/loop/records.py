"""Played records as data for the calibration: the low band in time, and tones as phasors.

The identified response (:mod:`microvib.loop.identification`) is blind where its
blocks are too short: at 5 Hz resolution a suspension mode with 1 % damping
(a half-power bandwidth ``2 zeta f`` of 0.1-0.35 Hz) is smeared, so the
calibration leaves it out below :data:`microvib.loop.calibration.MODE_MARGIN`
times the highest mode. A run-up through the modes needs them. Every play
starts from rest, so the record itself is data without leakage, if it is
compared in time with the model's response from rest:

* :func:`low_band_record`: drive and measurement through the same causal
  low-pass (Butterworth, :data:`LOW_PASS_ORDER` poles at ``cutoff_hz``),
  decimated to about ten samples per period of the cut-off. The model's
  prediction (:meth:`LowBandRecord.predict`) runs the small-motion state
  space (:func:`microvib.mechanics.small_motion.state_space`) on the low-passed drive
  exactly between samples (:class:`microvib.mechanics.lti.DiscreteLTI`), from rest,
  so a record that ends while the modes still ring is compared as it is.
  The drive path and the chain's analog filters, short-lived and common to
  all channels, act on the drive in the frequency domain (the drive starts
  and ends at rest), the chain's gains on the output. The noise is read
  off the measurement's spectrum where the drive has nothing
  (:func:`quiet_noise_density`).
* :func:`tone_phasors`: a tone play's drive and measurement as phasors at
  the tones over the steady window, with the fit's own noise.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import signal

from ..mechanics.lti import DiscreteLTI
from ..mechanics.small_motion import state_space
from ..disturbance.spectrum import extract_tones, series_rfft

#: Poles of the records' low-pass.
LOW_PASS_ORDER = 12
#: Samples per period of the cut-off after decimation.
SAMPLES_PER_CUTOFF = 10
#: A line of the drive's spectrum below this fraction of its largest carries no drive (a quiet line).
QUIET = 1e-4


def quiet_noise_density(time, drive, measured, lines: tuple[float, float] | None = None) -> np.ndarray:
    """Each measured channel's white-noise density (one-sided, amplitude) [unit/sqrt(Hz)] (6,).

    Read off the lines of the record's spectrum where every drive channel is below :data:`QUIET` of its
    largest line (nothing the drive made), within ``lines`` [Hz] when given; the median of ``|Y|^2`` there,
    robust to the few lines that carry leakage, over its white-noise expectation ``n fs S / 2 ln 2``.
    """
    time = np.asarray(time, dtype=float)
    fs = 1.0 / (time[1] - time[0])
    n = time.size
    f = np.fft.rfftfreq(n, 1.0 / fs)
    D, Y = np.abs(series_rfft(drive)), series_rfft(measured)
    quiet = np.all(D < QUIET * D.max(axis=0, keepdims=True), axis=1) & (f > 0) & (f < 0.45 * fs)
    if lines is not None:
        quiet &= (f >= lines[0]) & (f <= lines[1])
    if np.count_nonzero(quiet) < 20:
        return np.full(Y.shape[1], np.nan)
    # |Y|^2 of white noise is exponential with mean n fs S / 2; its median is ln 2 times the mean
    return np.sqrt(2 * np.median(np.abs(Y[quiet]) ** 2, axis=0) / (np.log(2) * n * fs))


@dataclass(frozen=True)
class LowBandRecord:
    """A played record's low band: drive and measurement low-passed alike and decimated.

    Attributes
    ----------
    sample_rate : float
        The decimated rate [Hz].
    full_rate : float
        The record's own rate [Hz] (the drive path's hold is the full rate's).
    cutoff_hz : float
    drive : ndarray (n, 6)
        The low-passed drive, decimated.
    measured : ndarray (n, 6)
        The low-passed measurement, decimated.
    sigma : ndarray (6,)
        Each channel's noise after the low-pass, one standard deviation per independent sample, [N, N m].
    weight : float
        ``sqrt(2 cutoff / sample_rate)``: the decimated samples are correlated over ``sample_rate / (2
        cutoff)`` of them, so each counts for that fraction of an independent one in a sum of squares.
    """

    sample_rate: float
    full_rate: float
    cutoff_hz: float
    drive: np.ndarray
    measured: np.ndarray
    sigma: np.ndarray
    weight: float
    _shaped: dict = field(default_factory=dict, repr=False, compare=False)

    def _drive_through(self, rig):
        """The low-passed drive through the path and the chain's common filters and latency, and the same
        over ``sinc^2`` (the states' input), cached by what shapes it (a fit varies the mechanics far more
        often than the path and the chain)."""
        analog, digital = rig._chains(self.full_rate)
        key = (rig.path, analog.mount_frequency, analog.mount_damping_ratio, analog.anti_alias_hz,
               analog.anti_alias_order, None if analog.natural_frequency is None else
               (float(np.mean(analog.natural_frequency)), float(np.mean(analog.damping_ratio))),
               digital.latency_samples)
        if key not in self._shaped:
            fs = self.sample_rate
            n = self.drive.shape[0]
            pad = int(np.ceil((abs(rig.path.delay) + 0.5) * fs))
            padded = np.concatenate([self.drive, np.zeros((pad, self.drive.shape[1]))])
            f = np.fft.rfftfreq(padded.shape[0], 1.0 / fs)
            common = (rig.path.response(f, self.full_rate) * np.mean(analog.analog_response(f), axis=1)
                      * np.exp(-2j * np.pi * f * digital.latency_samples / self.full_rate))
            spectrum = np.fft.rfft(padded, axis=0) * common[:, None]
            shaped = np.fft.irfft(spectrum, n=padded.shape[0], axis=0)[:n]
            # DiscreteLTI takes its input as linear between samples, whose content at f is the samples' times
            # sinc^2(f / fs): the states get the drive over sinc^2, the feedthrough the samples themselves
            states_input = np.fft.irfft(spectrum / np.sinc(f / fs)[:, None] ** 2, n=padded.shape[0], axis=0)[:n]
            if len(self._shaped) > 64:
                self._shaped.clear()
            self._shaped[key] = (shaped, states_input)
        return self._shaped[key]

    def predict(self, rig) -> np.ndarray:
        """What ``rig`` (a :class:`~microvib.machine.rig.VirtualRig`: machine, path, chain) measures of the low-passed
        drive, (n, 6): its small-motion response from rest, read at the decimated samples."""
        shaped, states_input = self._drive_through(rig)
        gain = np.broadcast_to(np.asarray(rig.force_gain, dtype=float), (6,))

        def wrench():
            A, B, C, D = state_space(rig.machine)
            return (DiscreteLTI(A, B * gain, C, step=1.0 / self.sample_rate).simulate(states_input)
                    + shaped @ (D * gain).T)
        # the machine's part once per machine and shaped drive (a fit's chain columns vary only the chain); the
        # value holds the record and the shaped drive, so their ids cannot be reused while it is kept
        key = ("low_band_wrench", id(self), id(states_input), gain.tobytes())
        _, _, machine_part = rig.machine.derived(key, lambda: (self, states_input, wrench()))
        return machine_part @ rig.chain_gains().T

    def residual(self, rig) -> np.ndarray:
        """``(prediction - measured) / sigma`` times :attr:`weight`, flattened (n * 6,)."""
        return ((self.predict(rig) - self.measured) * (self.weight / self.sigma)).ravel()


def low_band_record(time, drive, measured, *, cutoff_hz: float) -> LowBandRecord:
    """A record's low band for the calibration (the module docstring). ``drive`` (n, 6), ``measured`` (n, 6)
    at uniform ``time`` from rest."""
    time = np.asarray(time, dtype=float)
    fs = 1.0 / (time[1] - time[0])
    step = max(1, int(fs // (SAMPLES_PER_CUTOFF * cutoff_hz)))
    sos = signal.butter(LOW_PASS_ORDER, cutoff_hz, fs=fs, output="sos")
    d = signal.sosfilt(sos, np.asarray(drive, dtype=float), axis=0)[::step]
    y = signal.sosfilt(sos, np.asarray(measured, dtype=float), axis=0)[::step]
    density = quiet_noise_density(time, drive, measured)
    # the low-pass's noise bandwidth: int |L|^2 df
    w, h = signal.sosfreqz(sos, worN=16384, fs=fs)
    bandwidth = float(np.sum(np.abs(h) ** 2) * (w[1] - w[0]))
    sigma = density * np.sqrt(bandwidth)
    rate = fs / step
    return LowBandRecord(rate, fs, float(cutoff_hz), d, y, sigma, float(np.sqrt(min(1.0, 2 * cutoff_hz / rate))))


@dataclass(frozen=True)
class TonePhasors:
    """A tone play as phasors at its tones: ``measured = H(f) drive`` plus noise.

    Attributes
    ----------
    frequencies : ndarray (k,)
    drive : ndarray (k, 6) complex
    measured : ndarray (k, 6) complex
    sigma : ndarray (6,)
        One standard deviation of each measured phasor's real and imaginary part.
    sample_rate : float
        The play's rate [Hz].
    """

    frequencies: np.ndarray
    drive: np.ndarray
    measured: np.ndarray
    sigma: np.ndarray
    sample_rate: float

    def residual(self, rig) -> np.ndarray:
        """``(H drive - measured) / sigma``, real and imaginary parts, flattened (2 k 6,)."""
        H = rig.response(self.frequencies, self.sample_rate)
        r = (np.einsum("kij,kj->ki", H, self.drive) - self.measured) / self.sigma
        return np.concatenate([r.real.ravel(), r.imag.ravel()])


def tone_phasors(time, drive, measured, frequencies, window) -> TonePhasors:
    """A tone play's phasors at ``frequencies`` over ``window`` [s] (:func:`~microvib.disturbance.spectrum.extract_tones`)."""
    time = np.asarray(time, dtype=float)
    D = extract_tones(time, drive, frequencies, window)
    Y, sigma = extract_tones(time, measured, frequencies, window, return_noise=True)
    floor = 1e-9 * max(float(np.abs(Y).max()), 1e-30)       # a noiseless record: a rounding-level floor
    return TonePhasors(np.asarray(frequencies, dtype=float), D, Y, np.maximum(sigma, floor), 1.0 / (time[1] - time[0]))
