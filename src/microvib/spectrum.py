"""Tone extraction and target comparison (the paper's Table 5).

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

from dataclasses import dataclass

import numpy as np
from numpy.polynomial import legendre
from scipy.signal import get_window

from .targets import CHANNELS, ToneTable

POLY_DEGREE = 4


def extract_tones(time, signal, frequencies, window=None, return_noise: bool = False) -> np.ndarray:
    """Phasors of known tones in ``signal``, shape (k, channels), complex.

    Parameters
    ----------
    time : ndarray, shape (n,)
        [s]
    signal : ndarray, shape (n, channels)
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
        largest = np.empty_like(ta)
        largest[:, :3] = ta[:, :3].max(axis=1, keepdims=True)
        largest[:, 3:] = ta[:, 3:].max(axis=1, keepdims=True)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where((ta == 0) & (largest > 0), 100 * np.abs(self.achieved) / largest, np.nan)

    @property
    def vector_error_pct(self) -> np.ndarray:
        """``|achieved - target| / |target|`` in %: amplitude and phase together."""
        ta = np.abs(self.target)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(ta > 0, 100 * np.abs(self.achieved - self.target) / ta, np.nan)

    def summary(self) -> dict:
        def worst(a):
            return float(np.nanmax(np.abs(a))) if np.any(np.isfinite(a)) else 0.0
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


def amplitude_spectrum(time, signal, window="hann"):
    """One-sided amplitude spectrum scaled so that a sine of amplitude A peaks at A.

    Returns
    -------
    freqs : ndarray, shape (m,)
        [Hz]
    amplitude : ndarray, shape (m, channels)
    """
    time = np.asarray(time, dtype=float)
    signal = np.atleast_2d(np.asarray(signal, dtype=float).T).T
    n = time.size
    win = get_window(window, n, fftbins=True)
    spec = np.fft.rfft(signal * win[:, None], axis=0)
    amplitude = 2 * np.abs(spec) / np.sum(win)
    return np.fft.rfftfreq(n, time[1] - time[0]), amplitude
