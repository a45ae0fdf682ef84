"""Zero-order hold: pre-compensating a drive for a DAC that holds each sample.

The hold is one kind of drive path (:mod:`microvib.machine.drive_path`, where its response is written once);
this is its compensation alone, for ``plan --zoh``.
"""

from __future__ import annotations

import numpy as np

from ..machine.drive_path import DrivePath, zero_order_hold_response

__all__ = ["compensate_zero_order_hold", "zero_order_hold_response"]


def compensate_zero_order_hold(forces: np.ndarray, sample_rate: float) -> np.ndarray:
    """Pre-distort a drive for hardware that holds each sample (a DAC's zero-order hold).

    A zero-order hold passes a tone at ``f`` with gain ``sinc(f/fs)`` and a
    lag of half a sample, ``H(f) = sinc(f/fs) exp(-i pi f/fs)``; dividing the
    drive's spectrum by ``H`` makes the held signal's baseband content equal
    the plan (:meth:`microvib.machine.drive_path.DrivePath.compensate`).

    Parameters
    ----------
    forces : ndarray, shape (n, 6)
        [N]
    sample_rate : float
        [Hz]
    """
    return DrivePath("zoh").compensate(forces, sample_rate)
