"""The response a loop's step is computed with, and how far it can be trusted.

The step (:mod:`.steps`) divides the error by a response: the calibrated model's where the calibration is
trusted, else the identified response inside its band and the design's outside it
(:func:`step_response`); its gain is cut where that response is uncertain (:func:`step_uncertainty`).
"""

from __future__ import annotations

import numpy as np

from .calibration import MODE_MARGIN


def step_uncertainty(loop, frequencies, calibration, frf) -> np.ndarray:
    """The relative uncertainty of the step's response at ``frequencies`` (f,).

    With a calibration: its posterior spread and, where the identified response has the line, how far the
    model is from it beyond three of its standard errors. Without one (the step then uses the identified
    response): three of the identified response's relative standard errors inside its band, 1 (half the
    gain) outside it, where only the design answers, and at least 1 (the response's own size) below
    MODE_MARGIN times the highest suspension mode, where the response's blocks smear the modes.
    """
    f = np.atleast_1d(np.asarray(frequencies, dtype=float))
    fs = loop.settings.sample_rate
    lines = np.all(np.isfinite(frf.H), axis=(1, 2)) & (frf.frequency_hz > 0) if frf is not None else None
    if calibration is None:
        e = np.ones(f.size)
        if frf is not None and np.count_nonzero(lines) > 2:
            fl = frf.frequency_hz[lines]
            norm = np.linalg.norm(frf.H[lines], ord=2, axis=(1, 2))
            noise = np.linalg.norm(np.nan_to_num(frf.standard_error[lines]), ord=2, axis=(1, 2))
            inside = (f >= fl[0]) & (f <= fl[-1])
            e[inside] = np.interp(f[inside], fl, 3 * noise / norm)
        # near the suspension modes the identified response's blocks smear them: uncertain by its own size
        # there, until the plays teach it (:mod:`.learnt_response`)
        low = f < MODE_MARGIN * loop.highest_mode
        e[low] = np.maximum(e[low], 1.0)
        return e
    e = calibration.response_spread(f, fs)
    if frf is not None and np.count_nonzero(lines) > 2:
        fl = frf.frequency_hz[lines]
        H = calibration.rig.response(fl, fs)
        norm = np.linalg.norm(H, ord=2, axis=(1, 2))
        gap = np.linalg.norm(frf.H[lines] - H, ord=2, axis=(1, 2))
        noise = np.linalg.norm(np.nan_to_num(frf.standard_error[lines]), ord=2, axis=(1, 2))
        excess = np.maximum(gap - 3 * noise, 0.0) / norm
        inside = (f >= fl[0]) & (f <= fl[-1])
        e[inside] = np.maximum(e[inside], np.interp(f[inside], fl, excess))
    return e

def step_response(loop, calibration, trusted: bool, frf):
    """``response_at(f) -> (f, 6, 6)`` for the step: the calibrated model's, or where it is not trusted
    the identified response inside its band and the design's outside (``loop`` a
    :class:`~microvib.loop.closed_loop.ClosedLoop`)."""
    fs = loop.settings.sample_rate
    if trusted and calibration is not None:
        return lambda f: calibration.rig.response(f, fs)
    lines = np.all(np.isfinite(frf.H), axis=(1, 2)) & (frf.frequency_hz > 0)
    fl, Hl = frf.frequency_hz[lines], frf.H[lines]

    def response_at(f):
        f = np.atleast_1d(np.asarray(f, dtype=float))
        out = loop.design_rig.response(f, fs)
        inside = (f >= fl[0]) & (f <= fl[-1])
        if np.any(inside) and fl.size > 1:
            flat = Hl.reshape(fl.size, -1)
            interp = np.stack([np.interp(f[inside], fl, flat[:, j].real)
                               + 1j * np.interp(f[inside], fl, flat[:, j].imag) for j in range(36)], axis=1)
            out[inside] = interp.reshape(-1, 6, 6)
        return out
    return response_at
