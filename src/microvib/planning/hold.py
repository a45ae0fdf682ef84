"""Zero-order hold: pre-compensating a drive for a DAC that holds each sample."""

from __future__ import annotations

import numpy as np


def zero_order_hold_response(frequencies, sample_rate: float) -> np.ndarray:
    """A zero-order hold's response ``H(f) = sinc(f/fs) exp(-i pi f/fs)`` at ``frequencies`` [Hz]: the gain
    ``sinc`` and a lag of half a sample."""
    f = np.asarray(frequencies, dtype=float)
    return np.sinc(f / sample_rate) * np.exp(-1j * np.pi * f / sample_rate)


def compensate_zero_order_hold(forces: np.ndarray, sample_rate: float) -> np.ndarray:
    """Pre-distort a drive for hardware that holds each sample (a DAC's zero-order hold).

    A zero-order hold passes a tone at ``f`` with gain ``sinc(f/fs)`` and a
    lag of half a sample, ``H(f) = sinc(f/fs) exp(-i pi f/fs)``; dividing the
    drive's spectrum by ``H`` makes the held signal's baseband content equal
    the plan. The drive starts and ends at rest, so the FFT's periodic
    extension adds no jump.

    Parameters
    ----------
    forces : ndarray, shape (n, 6)
        [N]
    sample_rate : float
        [Hz]
    """
    n = forces.shape[0]
    spectrum = np.fft.rfft(forces, axis=0)
    f = np.fft.rfftfreq(n, 1.0 / sample_rate)
    return np.fft.irfft(spectrum / zero_order_hold_response(f, sample_rate)[:, None], n=n, axis=0)
