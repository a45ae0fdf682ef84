"""Tone extraction and target comparison (the paper's Table 5), and time series against their reference.

Tone extraction method
----------------------
Over the steady window (ramps excluded), each channel is fitted by linear
least squares with ``sum_k [a_k sin(2 pi f_k t) + b_k cos(2 pi f_k t)]`` at
the target's known frequencies plus Legendre polynomials of degree 0..4 in
time (they absorb the rest-to-rest correction, which lies below ``2/T`` Hz).
The phasor of tone ``k`` is ``P = a_k + i b_k``, so that the fitted tone is
``|P| sin(2 pi f t + arg P)``, the same convention as the tone table. Known
frequencies make the fit exact for any window length; no FFT bin or window
leakage enters. The amplitude spectrum for plots is separate
(:func:`amplitude_spectrum`).
"""

from __future__ import annotations

import hashlib
import threading
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
from numpy.polynomial import legendre
from scipy.signal import get_window

from .targets import CHANNELS, UNITS, ToneTable

POLY_DEGREE = 4
#: Series at least this long have their transforms kept by :func:`series_rfft` (a shorter one's costs less
#: than its digest).
RFFT_KEEP_FROM = 20_000
#: The most bytes of transforms :func:`series_rfft` keeps, the oldest dropped first.
RFFT_KEPT_BYTES = 128 * 2**20
_kept_rfft: OrderedDict = OrderedDict()
_kept_rfft_lock = threading.Lock()


def series_rfft(x) -> np.ndarray:
    """``np.fft.rfft(x, axis=0)`` of a series ``x`` (n, c), read-only.

    A loop analyses each play's drive, measurement and error in several places (the measurement's noise
    floor, the learnt response, a step's Wiener weights, the comparison with the target). On a run-up
    campaign (8 s at 20 kHz: 160 001 samples, a prime length, which pocketfft transforms by Bluestein's
    algorithm) 81 transforms were of 20 distinct series. So the transforms of long series are kept, found by
    what the series holds (a SHA-1 digest of its bytes, with its shape), up to :data:`RFFT_KEPT_BYTES`: each
    is computed once, and is the same array of numbers it would have been.
    """
    x = np.ascontiguousarray(x, dtype=float)
    if x.shape[0] < RFFT_KEEP_FROM:
        X = np.fft.rfft(x, axis=0)
        X.setflags(write=False)
        return X
    key = (x.shape, hashlib.sha1(memoryview(x).cast("B"), usedforsecurity=False).digest())
    with _kept_rfft_lock:
        if key in _kept_rfft:
            _kept_rfft.move_to_end(key)
            return _kept_rfft[key]
    X = np.fft.rfft(x, axis=0)
    X.setflags(write=False)
    with _kept_rfft_lock:
        _kept_rfft[key] = X
        while sum(v.nbytes for v in _kept_rfft.values()) > RFFT_KEPT_BYTES:
            _kept_rfft.popitem(last=False)
    return X


def extract_tones(time, signal, frequencies, window=None, return_noise: bool = False) -> np.ndarray:
    """Phasors of known tones in ``signal``, shape (k, channels), complex.

    Parameters
    ----------
    time : ndarray, shape (n,)
        [s]
    signal : ndarray, shape (n, k)
    frequencies : ndarray, shape (k,)
        [Hz]
    window : (float, float), optional
        Time span fitted [s]; all of ``time`` by default.
    return_noise : bool
        Also return each channel's amplitude uncertainty (channels,): the residual's RMS times
        ``sqrt(2 / n)``, one standard deviation of a tone's amplitude fitted in white noise over ``n`` samples.
    """
    time = np.asarray(time, dtype=float)
    signal = np.asarray(signal, dtype=float)
    if window is not None:
        keep = (time >= window[0]) & (time <= window[1])
        time, signal = time[keep], signal[keep]
    freqs = np.atleast_1d(frequencies)
    if time.size < 2 * freqs.size + POLY_DEGREE + 2:
        raise ValueError(f"only {time.size} samples in the fit window; too few for {freqs.size} tones")
    arg = 2 * np.pi * freqs[None, :] * time[:, None]
    span = time[-1] - time[0]
    x = 2 * (time - time[0]) / span - 1 if span > 0 else np.zeros_like(time)
    poly = legendre.legvander(x, POLY_DEGREE)
    design = np.concatenate([np.sin(arg), np.cos(arg), poly], axis=1)
    coef, *_ = np.linalg.lstsq(design, signal, rcond=None)
    k = freqs.size
    if return_noise:
        residual = signal - design @ coef
        dof = max(time.size - design.shape[1], 1)
        sigma = np.sqrt(np.sum(residual**2, axis=0) / dof)
        return coef[:k] + 1j * coef[k:2 * k], sigma * np.sqrt(2.0 / time.size)
    return coef[:k] + 1j * coef[k:2 * k]


@dataclass(frozen=True)
class ToneComparison:
    """Target against achieved tones, per tone and channel."""

    frequencies: np.ndarray   #: (k,) [Hz]
    target: np.ndarray        #: (k, 6) complex target phasors
    achieved: np.ndarray      #: (k, 6) complex achieved phasors
    window: tuple             #: fit window [s]

    @property
    def difference_pct(self) -> np.ndarray:
        """(achieved - target) / target amplitude in %, NaN where the target is zero, shape (k, 6)."""
        ta = np.abs(self.target)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(ta > 0, 100 * (np.abs(self.achieved) - ta) / ta, np.nan)

    @property
    def phase_error_deg(self) -> np.ndarray:
        """Achieved minus target phase in degrees, in (-180, 180], NaN where the target is zero."""
        err = np.angle(self.achieved * np.conj(self.target), deg=True)
        return np.where(np.abs(self.target) > 0, err, np.nan)

    @property
    def leakage_pct(self) -> np.ndarray:
        """Achieved amplitude where the target is zero, in % of the largest target of the same kind at that
        frequency: a force channel's against the largest force, a moment channel's against the largest moment
        (N against N, N m against N m). NaN where the target is not zero or no channel of that kind has one."""
        ta = np.abs(self.target)
        largest = same_kind_largest(ta)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where((ta == 0) & (largest > 0), 100 * np.abs(self.achieved) / largest, np.nan)

    @property
    def vector_error_pct(self) -> np.ndarray:
        """``|achieved - target| / |target|`` in %: amplitude and phase together."""
        ta = np.abs(self.target)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(ta > 0, 100 * np.abs(self.achieved - self.target) / ta, np.nan)

    def summary(self) -> dict:
        worst = _worst
        tones = []
        for k, f in enumerate(self.frequencies):
            for c, name in enumerate(CHANNELS):
                tones.append({
                    "frequency_hz": float(f), "channel": name,
                    "target": float(np.abs(self.target[k, c])), "achieved": float(np.abs(self.achieved[k, c])),
                    "difference_pct": _none_if_nan(self.difference_pct[k, c]),
                    "phase_error_deg": _none_if_nan(self.phase_error_deg[k, c]),
                    "leakage_pct": _none_if_nan(self.leakage_pct[k, c]),
                })
        return {"max_difference_pct": worst(self.difference_pct), "max_phase_error_deg": worst(self.phase_error_deg),
                "max_leakage_pct": worst(self.leakage_pct), "max_vector_error_pct": worst(self.vector_error_pct),
                "window_s": list(self.window), "tones": tones}

    def table(self) -> str:
        """Text table in the layout of the paper's Table 5, with phase errors and leakage."""
        head = f"{'f [Hz]':>8} {'':>10}" + "".join(f"{c:>11}" for c in CHANNELS)
        lines = [head]
        rows = (("target", np.abs(self.target), "{:11.4g}"), ("achieved", np.abs(self.achieved), "{:11.4g}"),
                ("diff %", self.difference_pct, "{:11.5f}"), ("phase deg", self.phase_error_deg, "{:11.5f}"),
                ("leak %", self.leakage_pct, "{:11.5f}"))
        for k, f in enumerate(self.frequencies):
            for i, (label, values, fmt) in enumerate(rows):
                cells = "".join(f"{'-':>11}" if not np.isfinite(v) else fmt.format(v) for v in values[k])
                lines.append(f"{(f'{f:g}' if i == 0 else ''):>8} {label:>10}" + cells)
        s = self.summary()
        lines.append(f"max |diff| {s['max_difference_pct']:.3g} %, max |phase error| {s['max_phase_error_deg']:.3g} deg, "
                     f"max leakage {s['max_leakage_pct']:.3g} % (window {self.window[0]:g}-{self.window[1]:g} s)")
        return "\n".join(lines)


def _none_if_nan(v):
    return None if not np.isfinite(v) else float(v)


def compare_tones(target: ToneTable, time, wrench, *, ramp: float) -> ToneComparison:
    """Compare an achieved wrench with a tone-table target over the steady window.

    Parameters
    ----------
    time : ndarray, shape (n,)
        [s], t = 0 at the first drive sample.
    wrench : ndarray, shape (n, 6)
        [N, N m]
    ramp : float
        Length of the ramps to exclude at each end. [s]
    """
    window = (float(time[0] + ramp), float(time[-1] - ramp))
    achieved = extract_tones(time, wrench, target.frequencies, window)
    return ToneComparison(target.frequencies, target.amplitudes * np.exp(1j * target.phases), achieved, window)


def series_errors(reference, measured) -> tuple[np.ndarray, np.ndarray]:
    """``(rms_error_pct (6,), trac (6,))`` of ``measured`` against ``reference`` (n, 6), channel by channel.

    TRAC, the time response assurance criterion, is ``(r . y)^2 / ((r . r)(y . y))``: 1 for a measurement of
    the reference's shape, whatever its scale; the RMS error carries the scale.
    """
    r, y = np.asarray(reference, dtype=float), np.asarray(measured, dtype=float)
    rr, yy, ry = np.sum(r * r, axis=0), np.sum(y * y, axis=0), np.sum(r * y, axis=0)
    has = has_target(np.sqrt(rr))
    with np.errstate(divide="ignore", invalid="ignore"):
        rms = np.where(has, 100 * np.sqrt(np.sum((r - y) ** 2, axis=0) / rr), np.nan)
        trac = np.where(has & (yy > 0), ry**2 / (rr * yy), np.nan)
    return rms, trac


#: A channel whose target is below this fraction of the largest target of its kind has none (its content is
#: the rounding of a file or a simulation, not a wrench to make): it shows leakage, not an error.
NO_TARGET = 1e-6


def same_kind_largest(size) -> np.ndarray:
    """(..., 6): each channel's largest target of the same kind, forces against forces, moments against
    moments (any other channel count: against all)."""
    size = np.asarray(size, dtype=float)
    if size.shape[-1] != 6:
        return np.repeat(size.max(axis=-1, keepdims=True), size.shape[-1], axis=-1)
    return np.concatenate([np.repeat(size[..., :3].max(axis=-1, keepdims=True), 3, axis=-1),
                           np.repeat(size[..., 3:].max(axis=-1, keepdims=True), 3, axis=-1)], axis=-1)


def has_target(size) -> np.ndarray:
    """Where a channel's target ``size`` (an amplitude or an RMS, (..., 6)) is a target: above
    :data:`NO_TARGET` of the largest of its kind."""
    size = np.asarray(size, dtype=float)
    return (size > 0) & (size > NO_TARGET * same_kind_largest(size))


def band_limited(signal, sample_rate: float, band: tuple[float, float]) -> np.ndarray:
    """``signal`` (n, c) with its discrete Fourier transform's lines outside ``band`` [Hz] set to zero.

    Errors of a time series are measured in the band it is controlled in, as time waveform replication does:
    outside it the measurement holds the noise of the whole acquisition band, which no drive can correct.
    """
    x = np.asarray(signal, dtype=float)
    f = np.fft.rfftfreq(x.shape[0], 1.0 / sample_rate)
    X = series_rfft(x).copy()
    X[(f < band[0]) | (f > band[1])] = 0.0
    return np.fft.irfft(X, n=x.shape[0], axis=0)



def content_band(reference, sample_rate: float, fraction: float = 1e-8,
                 within: tuple[float, float] | None = None) -> tuple[float, float]:
    """The band ``(lo, hi)`` [Hz] that holds all but ``fraction`` of ``reference``'s energy (n, c).

    The default leaves out at most 1e-8 of the energy, so the target left outside moves an RMS error by at
    most 0.01 %: the band a time series is compared in when none is given. With ``within`` (lo, hi) the band
    is cut to it (where a response is known); ValueError if nothing is left.
    """
    R = np.abs(series_rfft(reference)) ** 2
    energy = np.cumsum(R.sum(axis=1))
    if energy[-1] <= 0:
        raise ValueError("the reference is zero: it has no band")
    f = np.fft.rfftfreq(np.shape(reference)[0], 1.0 / sample_rate)
    lo = float(f[np.searchsorted(energy, 0.5 * fraction * energy[-1])])
    hi = float(f[min(np.searchsorted(energy, (1 - 0.5 * fraction) * energy[-1]), f.size - 1)])
    if within is None:
        return lo, hi
    cut = (max(lo, float(within[0])), min(hi, float(within[1])))
    if cut[0] >= cut[1]:
        raise ValueError(f"the target's content ({lo:g}-{hi:g} Hz) lies outside {within[0]:g}-{within[1]:g} Hz")
    return cut


@dataclass(frozen=True)
class SeriesComparison:
    """A measured time series against its reference (a sampled target, a wheel run-up), channel by channel.

    Both are limited to ``band`` over the whole record (ramps included, as they were planned) and compared
    over ``window``, the steady part.
    """

    band: tuple                 #: (lo, hi) [Hz]
    window: tuple               #: compared span [s]
    rms_error_pct: np.ndarray   #: (6,) RMS of r - y over the RMS of r, NaN where r is zero
    trac: np.ndarray            #: (6,) (r.y)^2 / (r.r y.y)
    target_rms: np.ndarray      #: (6,) RMS of r [N, N m]
    leakage_pct: np.ndarray     #: (6,) RMS of y where r is no target, over the largest target RMS of its kind
    frequencies: np.ndarray     #: (f,) lines of the error spectrum [Hz], in the band
    error_amplitude: np.ndarray     #: (f, 6) ``|R - Y|`` as an amplitude spectrum (a sine of amplitude A shows A)
    target_amplitude: np.ndarray    #: (f, 6) ``|R|`` the same way

    def summary(self, max_lines: int = 400) -> dict:
        """A JSON-ready dict; the error spectrum thinned to at most ``max_lines`` lines (each the largest of
        its group, so no peak is lost)."""
        groups = max(1, -(-self.frequencies.size // max_lines))
        n = self.frequencies.size // groups * groups
        if n == 0:
            freq, err = self.frequencies, self.error_amplitude
        else:
            shaped = self.error_amplitude[:n].reshape(-1, groups, 6)
            pick = np.argmax(shaped.max(axis=2), axis=1) + np.arange(shaped.shape[0]) * groups
            freq, err = self.frequencies[pick], self.error_amplitude[pick]
        return {"kind": "time series", "band_hz": list(self.band), "window_s": list(self.window),
                "max_rms_error_pct": _worst(self.rms_error_pct), "min_trac": _least(self.trac),
                "channels": [{"channel": c, "target_rms": float(self.target_rms[i]),
                              "rms_error_pct": _none_if_nan(self.rms_error_pct[i]),
                              "trac": _none_if_nan(self.trac[i]),
                              "leakage_pct": _none_if_nan(self.leakage_pct[i])} for i, c in enumerate(CHANNELS)],
                "max_leakage_pct": _worst(self.leakage_pct),
                "error_spectrum": {"frequency_hz": freq.tolist(), "amplitude": err.tolist(),
                                   "units": list(UNITS)}}

    def table(self) -> str:
        lines = [f"{'channel':>8} {'target RMS':>12} {'RMS error %':>12} {'TRAC':>10} {'leak %':>8} "
                 f"{'largest error line':>26}"]
        for i, (c, u) in enumerate(zip(CHANNELS, UNITS)):
            e, t, leak = self.rms_error_pct[i], self.trac[i], self.leakage_pct[i]
            k = int(np.argmax(self.error_amplitude[:, i])) if self.frequencies.size else None
            peak = (f"{self.error_amplitude[k, i]:.3g} {u} at {self.frequencies[k]:.4g} Hz" if k is not None
                    else "-")
            lines.append(f"{c:>8} {self.target_rms[i]:>10.4g} {u:<3}"[:24].ljust(24)
                         + (f"{e:>10.4g}" if np.isfinite(e) else f"{'-':>10}")
                         + (f"{t:>11.6f}" if np.isfinite(t) else f"{'-':>11}")
                         + (f"{leak:>9.4g}" if np.isfinite(leak) else f"{'-':>9}") + f"  {peak:>24}")
        lines.append(f"max RMS error {_worst(self.rms_error_pct):.3g} %, min TRAC {_least(self.trac):.6f}, "
                     f"max leakage {_worst(self.leakage_pct):.3g} % "
                     f"(band {self.band[0]:.4g}-{self.band[1]:.4g} Hz, window {self.window[0]:g}-{self.window[1]:g} s)")
        return "\n".join(lines)


def _worst(a) -> float:
    a = np.asarray(a, dtype=float)
    return float(np.nanmax(np.abs(a))) if np.any(np.isfinite(a)) else 0.0


def _least(a) -> float:
    a = np.asarray(a, dtype=float)
    return float(np.nanmin(a)) if np.any(np.isfinite(a)) else 1.0


def compare_series(time, reference, measured, *, band: tuple[float, float], ramp: float) -> SeriesComparison:
    """Compare a measured series with its reference (n, 6), both at ``time``, in ``band`` [Hz].

    The band limit is applied to the whole record, the errors are taken over the steady part (``ramp`` [s]
    left out at each end); the error spectrum is that of the whole record's difference.
    """
    time = np.asarray(time, dtype=float)
    r, y = np.asarray(reference, dtype=float), np.asarray(measured, dtype=float)
    fs = 1.0 / (time[1] - time[0])
    window = (float(time[0] + ramp), float(time[-1] - ramp))
    steady = (time >= window[0]) & (time <= window[1])
    f = np.fft.rfftfreq(time.size, 1.0 / fs)
    lines = (f >= band[0]) & (f <= band[1])
    R, Y = series_rfft(r), series_rfft(y)        # one transform each: band limit and spectrum
    r_band = np.fft.irfft(np.where(lines[:, None], R, 0.0), n=time.size, axis=0)[steady]
    y_band = np.fft.irfft(np.where(lines[:, None], Y, 0.0), n=time.size, axis=0)[steady]
    rms, trac = series_errors(r_band, y_band)
    target_rms, achieved_rms = np.sqrt(np.mean(r_band**2, axis=0)), np.sqrt(np.mean(y_band**2, axis=0))
    largest = same_kind_largest(target_rms)
    with np.errstate(divide="ignore", invalid="ignore"):
        leakage = np.where(~has_target(target_rms) & (largest > 0), 100 * achieved_rms / largest, np.nan)
    scale = 2.0 / time.size
    error, target = scale * np.abs(R - Y)[lines], scale * np.abs(R)[lines]
    return SeriesComparison((float(band[0]), float(band[1])), window, rms, trac, target_rms, leakage, f[lines],
                            error, target)


def amplitude_spectrum(time, signal, window="hann"):
    """One-sided amplitude spectrum scaled so that a sine of amplitude A peaks at A.

    Returns
    -------
    freqs : ndarray, shape (m,)
        [Hz]
    amplitude : ndarray, shape (m, k)
    """
    time = np.asarray(time, dtype=float)
    signal = np.atleast_2d(np.asarray(signal, dtype=float).T).T
    n = time.size
    win = get_window(window, n, fftbins=True)
    spec = np.fft.rfft(signal * win[:, None], axis=0)
    amplitude = 2 * np.abs(spec) / np.sum(win)
    return np.fft.rfftfreq(n, time[1] - time[0]), amplitude
