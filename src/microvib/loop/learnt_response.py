"""The response learnt from the plays: each line's 6x6 response, refined by every drive played at it.

Every play of a target is an excitation at the target's own lines (a tone table's frequencies, a series'
lines of the discrete Fourier transform in its band). On a linear machine the measured phasor of a line is
``y = H u + n``: the drive's phasor ``u`` (known exactly, it is what was sent) through the true response
``H`` (hold, delay, mechanics, chain, whatever the model lacks) plus the measurement's noise ``n``. So each
play is one more equation for ``H`` at each of its lines, and the loop can learn the response where the
target needs it from its own plays, whether or not any model explains the machine. This is what sine
control and time-waveform replication do (they refine the response they step with as they play); here it
is made a posterior, so that the step knows how far to trust it.

The estimate, per line and per measured channel ``i`` (the row ``h_i`` of ``H``, ``y_i = u^T h_i``), is the
Gaussian posterior of Bayesian linear regression::

    h_i ~ CN(h0_i, v0 I)                         the prior: the calibrated model, or the identified response
    y_i^(p) = u_p^T h_i + n,  n ~ CN(0, s_i^2)   each play p (its drive u_p, its noise s_i)

    Lambda_i = I / v0 + sum_p conj(u_p) u_p^T / s_i^2,   m_i = Lambda_i^-1 (h0_i / v0 + sum_p conj(u_p) y_i^(p) / s_i^2)

with ``v0 = (e0 |H0|_2)^2 / 6`` (a prior relative uncertainty ``e0`` of the matrix norm spread over its
entries). Along the directions the plays have driven, the posterior is the measurement's (a secant, or
Broyden, update, made with every play at once and weighed by the noise); in the others it is the prior.

The step at a line, ``delta = b H^+ e`` for its error ``e``, is judged by what the posterior says of it:
the predicted error after the whole step, ``e - H delta``, has the variance ``sum_i delta^T C_i
conj(delta)`` (``C_i = Lambda_i^-1``), or ``eps^2 |e|^2``. The share of the step that minimises the expected
error is then ``b = 1 / (1 + eps^2)`` (Wiener); it is never below :data:`MIN_SHARE`, so that a line whose
response is unknown is still driven, and the play that follows teaches the posterior its response along
the step: no line's gain is zero for good.
"""

from __future__ import annotations

import numpy as np

from ..disturbance.spectrum import series_rfft

#: The smallest share of a step at any line: an uncertain line still moves, and its next play teaches the
#: posterior the response along the step (a step of this share with its phase wholly wrong grows the error
#: by at most this fraction).
MIN_SHARE = 0.25
#: A line's prior relative uncertainty is at least this (no model is better than a part in a thousand).
MIN_PRIOR_UNCERTAINTY = 1e-3


class LearntResponse:
    """Each line's response ``H`` (L, 6, 6) with its posterior from a prior and the plays so far.

    Parameters
    ----------
    frequencies : ndarray (L,)
        The lines [Hz] (a tone table's, or a record's DFT lines in a band).
    prior : ndarray (L, 6, 6), complex
        The prior mean: drive to measured wrench.
    prior_uncertainty : ndarray (L,)
        Its relative uncertainty (of the matrix norm) per line.
    """

    def __init__(self, frequencies, prior, prior_uncertainty):
        self.frequencies = np.atleast_1d(np.asarray(frequencies, dtype=float))
        self.prior = np.asarray(prior, dtype=complex)
        L = self.frequencies.size
        if self.prior.shape != (L, 6, 6):
            raise ValueError(f"the prior is {self.prior.shape}, not ({L}, 6, 6)")
        e0 = np.maximum(np.nan_to_num(np.asarray(prior_uncertainty, dtype=float), nan=1.0, posinf=1.0),
                        MIN_PRIOR_UNCERTAINTY)
        norm = np.linalg.norm(self.prior, ord=2, axis=(1, 2))
        scale = np.where(norm > 0, norm, 1.0)
        self.prior_variance = (e0 * scale) ** 2 / 6.0                                  # (L,)
        self.plays = 0
        self._normal = np.zeros((L, 6, 6, 6), dtype=complex)   # [l, i] sum conj(u) u^T / s_i^2
        self._right = np.zeros((L, 6, 6), dtype=complex)       # [l, i] sum conj(u) y_i / s_i^2
        self._cache = None

    def add(self, drive, measured, noise_variance) -> None:
        """One play's phasors at the lines: ``drive`` (L, 6) sent, ``measured`` (L, 6), and each measured
        phasor's noise variance ``E|n|^2`` (L, 6) or (6,)."""
        u = np.asarray(drive, dtype=complex)
        y = np.asarray(measured, dtype=complex)
        var = np.broadcast_to(np.asarray(noise_variance, dtype=float), y.shape)
        floor = 1e-30 + 1e-12 * np.max(np.abs(y)) ** 2
        w = 1.0 / np.maximum(var, floor)                                               # (L, 6)
        outer = np.conj(u)[:, :, None] * u[:, None, :]                                 # (L, 6, 6)
        self._normal += w[:, :, None, None] * outer[:, None, :, :]
        self._right += w[:, :, None] * np.conj(u)[:, None, :] * y[:, :, None]
        self.plays += 1
        self._cache = None

    def _posterior(self):
        if self._cache is None:
            L = self.frequencies.size
            eye = np.eye(6)[None, None]
            precision = self._normal + eye / self.prior_variance[:, None, None, None]
            covariance = np.linalg.inv(precision)                                     # (L, 6, 6, 6)
            # the mean as the prior plus the data's correction, solved (not through the inverse: along a
            # direction played with little noise the precision is many decades above the prior's)
            residual = self._right - np.einsum("lijk,lik->lij", self._normal, self.prior)
            mean = self.prior + np.linalg.solve(precision, residual[..., None])[..., 0]
            covariance = 0.5 * (covariance + np.conj(np.swapaxes(covariance, -1, -2)))
            self._cache = (mean.reshape(L, 6, 6), covariance)
        return self._cache

    @property
    def mean(self) -> np.ndarray:
        """The posterior mean (L, 6, 6): the response the step uses."""
        return self._posterior()[0]

    def step(self, error, *, rcond: float = 1e-3):
        """The whole step ``H^+ e`` (L, 6) for the errors ``e`` (L, 6), and each line's share ``b`` (L,) and
        relative uncertainty ``eps`` (L,) of the error the step would leave (the module docstring)."""
        H, C = self._posterior()
        e = np.asarray(error, dtype=complex)
        U, s, Vh = np.linalg.svd(H)
        keep = s >= rcond * s[:, :1]
        inverse_s = np.where(keep, 1.0 / np.where(keep, s, 1.0), 0.0)
        delta = np.einsum("lji,lj->li", Vh.conj(), np.einsum("lji,lj->li", U.conj(), e) * inverse_s)
        variance = np.real(np.einsum("lj,lijk,lk->l", delta, C, np.conj(delta)))
        size = np.sum(np.abs(e) ** 2, axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            eps = np.where(size > 0, np.sqrt(np.maximum(variance, 0.0) / size), 0.0)
        share = np.maximum(1.0 / (1.0 + eps**2), MIN_SHARE)
        return delta, share, eps

    def relative_uncertainty(self) -> np.ndarray:
        """Each line's posterior relative uncertainty of the matrix as a whole (L,): the prior's where no play
        has driven it, far less along the directions played."""
        H, C = self._posterior()
        total = np.real(np.trace(C, axis1=-2, axis2=-1)).sum(axis=1)                 # sum over rows and entries
        norm = np.linalg.norm(H, ord=2, axis=(1, 2))
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(norm > 0, np.sqrt(total) / norm, np.inf)


def tone_record(time, drive, measured, frequencies, ramp: float):
    """A tone play as data: the drive's and the measurement's phasors (k, 6) at ``frequencies`` over the steady
    window (``ramp`` [s] in from each end), and each measured phasor's noise variance ``E|n|^2`` (6,)."""
    from ..disturbance.spectrum import extract_tones
    time = np.asarray(time, dtype=float)
    window = (time[0] + ramp, time[-1] - ramp)
    u = extract_tones(time, drive, frequencies, window)
    y, sigma = extract_tones(time, measured, frequencies, window, return_noise=True)
    return u, y, 2.0 * sigma**2             # a complex phasor's E|n|^2: two components of sigma^2


def series_record(time, drive, measured, band):
    """A series play as data: its DFT lines in ``band`` (L,), the drive's and the measurement's transforms
    there (L, 6), each line's noise variance ``E|n|^2`` (6,), and the mask of the lines in the record's
    ``rfft`` (the white noise's density read off the quiet lines, :func:`~.records.quiet_noise_density`)."""
    from .records import quiet_noise_density
    time = np.asarray(time, dtype=float)
    n = time.size
    fs = 1.0 / (time[1] - time[0])
    f = np.fft.rfftfreq(n, 1.0 / fs)
    lines = (f >= band[0]) & (f <= band[1]) & (f > 0)
    U, Y = series_rfft(drive)[lines], series_rfft(measured)[lines]
    density = quiet_noise_density(time, drive, measured)
    if np.all(np.isfinite(density)):
        var = n * fs * density**2 / 2                  # E|Y|^2 of white noise of one-sided density S
    else:                                              # nothing quiet to read it from: a part in a thousand
        var = (1e-3 * np.sqrt(np.mean(np.abs(Y) ** 2, axis=0))) ** 2
    return f[lines], U, Y, var, lines
