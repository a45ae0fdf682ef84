"""A smooth bias in a measured spectrum told from the averaging's scatter: band means of the error and their floor.

A line of a Welch estimate scatters as ``chi^2_nu / nu`` (:mod:`~microvib.disturbance.cross_spectra`). A control
error smooth across frequency, a gain the model has 0.3 dB wrong over the band, hides in that scatter line by
line: at ``nu = 200`` the averaging alone gives 0.43 dB RMS per line and the 0.3 dB adds to it in quadrature,
0.53 dB, 1.22 times the floor. The mean of ``W`` neighbouring lines does not hide it.

**The mean of W lines' ratios.** With ``r_j = m_j / t_j`` each line's measured ASD over its target and ``rho_k``
the estimate's correlation at lines ``k`` apart (:func:`~microvib.disturbance.cross_spectra.line_correlation`),
the mean of ``W`` consecutive ratios has variance ``(2 / nu) sum_{j,l} rho_{|j-l|} / W^2``. It scatters, to the
same mean and variance (Satterthwaite's approximation), as ``chi^2_{nu_W} / nu_W`` with::

    nu_W = nu W^2 / sum_{j,l=1..W} rho_{|j-l|}

(:func:`band_dof`; ``nu_W ~ nu W / 1.9`` for a Hann window at half overlap), so its dB error's RMS from the
averaging alone is ``noise_rms_db(nu_W)``.

**The test** (:func:`bias_test`). Per axis, the dB errors ``s_b`` of the means over ``B`` bands of ``W``
consecutive lines (the last band takes the remainder), each over its floor ``sigma_b = noise_rms_db(nu_W)``:
with no bias ``T = sum_b (s_b / sigma_b)^2`` is about ``chi^2_B`` (the bands barely overlap in correlation).
An axis whose ``T`` passes the ``chi^2_B`` quantile at ``1 - false_rate / axes`` has a bias beyond the floor:
the loop corrects it and does not call the play the floor. The bias's RMS is estimated as
``sqrt(max(0, mean(s_b^2 - sigma_b^2)))``.

**After a correction** the drive holds the noise of the estimate it was corrected from: a band corrected by the
power ``b`` of an error measured with floor ``sigma_b`` is left ``b sigma_b`` off (RMS) by that estimate's
averaging alone, whatever the loop does, and the next play's band means scatter by ``sqrt(sigma_b^2 + (b
sigma_b')^2)``. The test takes that into its floor (``corrected_db``): it asks for a bias beyond what the
averaging of this play and of the one the drive came from explain. (At ``nu = 200`` and ``W = 16`` that
residue is about 0.1 dB, a quarter of a line's floor.)

**Moving means** (:func:`moving_mean`) smooth a correction the same way: a centred mean over ``W`` lines,
shorter at the band's edges, with its floor line by line from its own count (:func:`moving_floor_db`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats

from .cross_spectra import SpectralComparison, noise_rms_db
from .spectral_target import CHANNELS

#: The lines a band mean takes at most; fewer where the target has fewer than eight bands of them.
BIAS_LINES = 16
#: The chance that a play with no bias on any axis is said to have one.
BIAS_FALSE_RATE = 0.01


def band_width(lines: int, most: int = BIAS_LINES) -> int:
    """The lines per band: ``most``, or fewer so that ``lines`` make at least eight bands (at least one)."""
    return int(max(1, min(most, lines // 8)))


def band_dof(dof: float, correlation, width: int) -> float:
    """``nu_W`` of the mean of ``width`` consecutive lines' ratios (the module docstring)."""
    rho = np.asarray(correlation, dtype=float)
    lag = np.abs(np.subtract.outer(np.arange(width), np.arange(width)))
    r = np.where(lag < rho.size, rho[np.minimum(lag, rho.size - 1)], 0.0)
    return float(dof * width ** 2 / np.sum(r))


def moving_mean(values, width: int) -> tuple[np.ndarray, np.ndarray]:
    """The centred mean of ``values`` (m, ...) over ``width`` lines along the first axis, shorter at the edges,
    and each line's count of lines (m,)."""
    v = np.asarray(values)
    m = v.shape[0]
    half = (width - 1) // 2
    lo = np.clip(np.arange(m) - half, 0, m)
    hi = np.clip(np.arange(m) + (width - 1 - half) + 1, 0, m)
    c = np.concatenate([np.zeros((1,) + v.shape[1:], v.dtype), np.cumsum(v, axis=0)])
    count = hi - lo
    return (c[hi] - c[lo]) / count.reshape((m,) + (1,) * (v.ndim - 1)), count


def moving_floor_db(dof: float, correlation, count) -> np.ndarray:
    """The floor [dB RMS] of each moving mean of ``count`` (m,) lines."""
    floors = {int(k): noise_rms_db(band_dof(dof, correlation, int(k))) for k in np.unique(count)}
    return np.array([floors[int(k)] for k in count])


@dataclass(frozen=True)
class BiasTest:
    """A play's test for a bias smooth across frequency, per axis (the module docstring)."""

    width: int                       #: lines per band
    bands: int
    statistic: np.ndarray            #: ``T`` per axis (6,); nan on axes without a target
    threshold: float                 #: the ``chi^2_B`` quantile ``T`` is compared with
    band_floor_db: float             #: ``sigma_b`` of a whole band [dB RMS]
    band_rms_db: np.ndarray          #: the RMS over the bands of ``s_b`` per axis (6,) [dB]
    bias_rms_db: np.ndarray          #: the bias's estimated RMS per axis (6,) [dB]

    @property
    def significant(self) -> np.ndarray:
        """The axes with a bias beyond the floor (6,)."""
        return np.nan_to_num(self.statistic) > self.threshold

    def summary(self) -> dict:
        on = np.isfinite(self.statistic)
        return {"bias_lines": self.width, "bias_bands": self.bands, "bias_threshold": self.threshold,
                "band_noise_db": self.band_floor_db,
                "band_rms_db": float(np.nanmax(self.band_rms_db)) if np.any(on) else float("nan"),
                "bias_rms_db": float(np.nanmax(self.bias_rms_db)) if np.any(on) else float("nan"),
                "biased_axes": [CHANNELS[i] for i in np.flatnonzero(self.significant)],
                "bias_statistic": {CHANNELS[i]: float(self.statistic[i]) for i in np.flatnonzero(on)},
                "bias_rms_db_axes": {CHANNELS[i]: float(self.bias_rms_db[i]) for i in np.flatnonzero(on)}}


def bias_test(comparison: SpectralComparison, *, width: int | None = None, false_rate: float = BIAS_FALSE_RATE,
              corrected_db=None) -> BiasTest:
    """Test each axis of ``comparison`` for a bias smooth across frequency (the module docstring).

    ``corrected_db`` (6,) [dB RMS]: the band-scale error a drive corrected from an earlier play's estimate holds
    from that estimate's own averaging (the module docstring); it adds to each band's floor in quadrature.
    """
    t = np.real(np.diagonal(comparison.target, axis1=1, axis2=2))
    m = np.real(np.diagonal(comparison.measured, axis1=1, axis2=2))
    active = comparison.active
    lines = t.shape[0]
    w = band_width(lines) if width is None else int(width)
    bands = max(1, lines // w)
    edges = [b * w for b in range(bands)] + [lines]
    s = np.full((bands, 6), np.nan)
    sigma = np.zeros(bands)
    for b in range(bands):
        part = slice(edges[b], edges[b + 1])
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(t[part] > 0, m[part] / np.where(t[part] > 0, t[part], 1.0), np.nan)
        s[b] = 10 * np.log10(np.maximum(np.nanmean(np.where(active, ratio, 1.0), axis=0), np.finfo(float).tiny))
        sigma[b] = noise_rms_db(band_dof(comparison.dof, comparison.correlation, edges[b + 1] - edges[b]))
    floor2 = sigma[:, None] ** 2 + (np.zeros(6) if corrected_db is None else np.asarray(corrected_db) ** 2)
    statistic = np.where(active, np.sum(s ** 2 / floor2, axis=0), np.nan)
    threshold = float(stats.chi2.ppf(1 - false_rate / max(int(np.sum(active)), 1), bands))
    band_rms = np.where(active, np.sqrt(np.mean(s ** 2, axis=0)), np.nan)
    bias = np.where(active, np.sqrt(np.clip(np.mean(s ** 2 - sigma[:, None] ** 2, axis=0), 0.0, None)), np.nan)
    return BiasTest(w, bands, statistic, threshold, float(np.sqrt(np.mean(sigma ** 2))), band_rms, bias)
