"""Welch estimates of a 6x6 spectral matrix, their statistics, and the figures of merit of random control.

**The estimate.** A record ``x`` (n, c) is cut into segments of ``N = fs / df`` samples, ``hop`` apart, each
with its mean removed and tapered by a window ``w``; with ``X_k`` the DFT of segment ``k``,

    S(f) = 2 / (fs sum w^2) * mean_k X_k(f) X_k(f)^H          (one-sided; the DC and Nyquist lines not doubled)

Welch's (1967) estimate, with the sign convention of :mod:`microvib.disturbance.spectral_target`
(:func:`scipy.signal.csd` gives its conjugate, which the tests compare against).

**Its statistics.** At a line away from DC, each ASD of the estimate is ``S chi^2_nu / nu``. With ``K``
overlapped segments the equivalent degrees of freedom are (Percival and Walden 1993, eq. 292b)

    nu = 2 K / (1 + 2 sum_{m=1}^{K-1} (1 - m/K) rho(m)),   rho(m) = (sum_n w_n w_{n+m hop})^2 / (sum_n w_n^2)^2

(``nu ~ 1.89 K`` for a Hann window at half overlap). A line's dB error ``10 log10(chi^2_nu / nu)`` from the
averaging alone then has a known distribution: :func:`chi2_band_db` gives its two-sided interval, and
:func:`noise_rms_db` its RMS, ``10 / ln 10 sqrt(psi'(nu/2) + (psi(nu/2) - ln(nu/2))^2)``. An error within
them is what the averaging allows, not the control's.

**Figures of merit** (:func:`compare_spectra`), those of the field's controllers, so results compare: per
channel the RMS dB error over the lines, the largest absolute dB error and the fractions of lines within +-1.5 and
+-3 dB; the trace (sum of the ASDs) error; and the coherence and the phase between axes against the target.
A coherence estimate scatters too: :func:`coherence_sigma` (Bendat and Piersol) says by how much, and
:func:`coherence_band` how far the largest of many lines strays by averaging alone; the summary gives both
the largest error and that band.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal, special, stats

from ..errors import RequestError
from .spectral_target import CHANNELS, SpectralTarget, coherence_of

#: Segments processed at once (bounds the memory of long records: 6 channels x 256 segments of 20 000 samples).
SEGMENTS_AT_ONCE = 256
#: Coherence below which a pair's phase is not compared (a phase of incoherent axes is noise).
PHASE_COHERENCE = 0.1
#: The default two-sided probability of the statistical band.
BAND_PROBABILITY = 0.99
#: Lags of a comparison's line correlation kept (beyond them a Hann window's is below 1e-4).
CORRELATION_LAGS = 4


@dataclass(frozen=True)
class SpectralEstimate:
    """A Welch estimate of a record's spectral matrix.

    Attributes
    ----------
    frequencies : ndarray (m,) [Hz]
    cpsd : ndarray (m, c, c) complex, ``E[X X^H]`` per hertz, one-sided.
    dof : float
        The equivalent degrees of freedom of each ASD line (the module docstring).
    segments : int
    window : str
    overlap : float
        The segments' overlap, a fraction of their length.
    """

    frequencies: np.ndarray
    cpsd: np.ndarray
    dof: float
    segments: int
    window: str
    overlap: float

    @property
    def asd(self) -> np.ndarray:
        return np.real(np.diagonal(self.cpsd, axis1=1, axis2=2))

    def at(self, frequencies) -> np.ndarray:
        """The matrix at the given lines (n, c, c), which must be lines of this estimate (to 1e-6 Hz)."""
        f = np.asarray(frequencies, dtype=float)
        index = np.rint(f / (self.frequencies[1] - self.frequencies[0])).astype(int)
        if np.any(index >= self.frequencies.size) or np.max(np.abs(self.frequencies[np.clip(
                index, 0, self.frequencies.size - 1)] - f)) > 1e-6:
            raise RequestError("resolution", "the target's lines are not lines of the estimate: the target's "
                               "resolution must be the estimate's")
        return self.cpsd[index]


def effective_dof(window, hop: int, segments: int) -> float:
    """Equivalent degrees of freedom of a Welch ASD of ``segments`` segments of ``window``, ``hop`` apart."""
    w = np.asarray(window, dtype=float)
    n, power = w.size, float(np.sum(w ** 2))
    total = 0.0
    for m in range(1, segments):
        shift = m * hop
        if shift >= n:
            break
        rho = (np.dot(w[:n - shift], w[shift:]) / power) ** 2
        total += (1 - m / segments) * rho
    return 2.0 * segments / (1.0 + 2.0 * total)


def line_correlation(window, hop: int, segments: int, lags: int) -> np.ndarray:
    """The correlation ``rho_k`` (lags + 1,) of a Welch estimate's ASD at lines ``k`` apart, from 0 to ``lags``,
    for a spectrum smooth over a few lines: with the DFT values complex Gaussian, ``cov(|X|^2, |Y|^2) = |E X Y*|^2``,
    so::

        rho_k = sum_d (K - |d|) |R_d(k)|^2 / sum_d (K - |d|) |R_d(0)|^2,   R_d(k) = sum_n w_n w_{n + d hop} e^{-2 pi i k n / N}

    over the ``K`` segments' offsets ``d`` (the argument that gives :func:`effective_dof`, carried to two lines;
    ``rho_1 = 0.44``, ``rho_2 = 0.03`` for a Hann window alone)."""
    w = np.asarray(window, dtype=float)
    n = w.size
    k = np.arange(lags + 1)
    phase = np.exp(-2j * np.pi * np.outer(k, np.arange(n)) / n)
    total = np.zeros(lags + 1)
    for d in range(-(segments - 1), segments):
        shift = abs(d) * hop
        if shift >= n:
            continue
        product = np.zeros(n)
        product[:n - shift] = w[:n - shift] * w[shift:]
        total += (segments - abs(d)) * np.abs(phase @ product) ** 2
    return total / total[0]


class RunningWelch:
    """A Welch estimate kept as a record arrives (a controller's running average): :meth:`add` samples,
    :meth:`estimate` at any time from the whole segments so far. ``welch_cpsd`` is this on a whole record."""

    def __init__(self, channels: int, sample_rate: float, *, resolution: float, window: str = "hann",
                 overlap: float = 0.5):
        if not (np.isfinite(resolution) and resolution > 0):
            raise RequestError("resolution", f"must be positive, got {resolution!r}")
        if not 0 <= overlap < 1:
            raise RequestError("overlap", f"must lie in [0, 1), got {overlap!r}")
        n = int(round(sample_rate / resolution))
        if n < 4 or abs(n * resolution - sample_rate) > 1e-6 * sample_rate:
            raise RequestError("resolution", f"{resolution:g} Hz is not the sample rate {sample_rate:g} Hz over a "
                               "whole number of samples (at least four)")
        self.sample_rate, self.resolution, self.window_name, self.overlap = float(sample_rate), resolution, window, overlap
        self.n, self.hop = n, max(1, int(round(n * (1 - overlap))))
        self.window = signal.get_window(window, n)
        self.total = np.zeros((n // 2 + 1, channels, channels), dtype=complex)
        self.segments = 0
        self._pending = np.zeros((0, channels))          # samples from the next segment's start on

    def add(self, samples) -> None:
        """Append samples (k, c) and average the segments they complete."""
        x = np.asarray(samples, dtype=float)
        if x.ndim != 2 or x.shape[1] != self.total.shape[1]:
            raise RequestError("record", f"must be (samples, {self.total.shape[1]}), got shape {x.shape}")
        if not np.all(np.isfinite(x)):
            raise RequestError("record", "is not finite everywhere")
        buffer = np.concatenate([self._pending, x])
        whole = (buffer.shape[0] - self.n) // self.hop + 1 if buffer.shape[0] >= self.n else 0
        if whole > 0:
            view = np.lib.stride_tricks.sliding_window_view(buffer, self.n, axis=0)[::self.hop][:whole]   # (K, c, n)
            for first in range(0, whole, SEGMENTS_AT_ONCE):
                seg = view[first:first + SEGMENTS_AT_ONCE]
                seg = (seg - seg.mean(axis=2, keepdims=True)) * self.window
                X = np.fft.rfft(seg, axis=2)                                      # (K, c, m)
                self.total += np.einsum("kif,kjf->fij", X, np.conj(X))
            self.segments += whole
        self._pending = buffer[whole * self.hop:]

    def estimate(self) -> SpectralEstimate:
        if self.segments == 0:
            raise RequestError("resolution", f"{self.resolution:g} Hz needs segments of {self.n / self.sample_rate:g} "
                               "s, longer than the record")
        S = self.total / (self.sample_rate * np.sum(self.window ** 2) * self.segments)
        S[1:-1 if self.n % 2 == 0 else None] *= 2.0                              # one-sided
        f = np.arange(S.shape[0]) * self.sample_rate / self.n
        return SpectralEstimate(f, S, effective_dof(self.window, self.hop, self.segments), self.segments,
                                str(self.window_name), float(self.overlap))


def welch_cpsd(record, sample_rate: float, *, resolution: float, window: str = "hann", overlap: float = 0.5
               ) -> SpectralEstimate:
    """The Welch estimate of the spectral matrix of ``record`` (n, c) sampled at ``sample_rate`` [Hz], at
    lines ``resolution`` [Hz] apart (the module docstring)."""
    x = np.asarray(record, dtype=float)
    if x.ndim != 2:
        raise RequestError("record", f"must be (samples, channels), got shape {x.shape}")
    running = RunningWelch(x.shape[1], sample_rate, resolution=resolution, window=window, overlap=overlap)
    running.add(x)
    return running.estimate()


def chi2_band_db(dof: float, probability: float = BAND_PROBABILITY) -> tuple[float, float]:
    """The two-sided interval [dB] of one ASD line's error from averaging alone: ``10 log10(chi^2_nu / nu)``
    between its ``(1 - p)/2`` and ``(1 + p)/2`` quantiles."""
    lo, hi = stats.chi2.ppf([(1 - probability) / 2, (1 + probability) / 2], dof)
    return float(10 * np.log10(lo / dof)), float(10 * np.log10(hi / dof))


def noise_rms_db(dof: float) -> float:
    """The RMS [dB] of one ASD line's error from averaging alone (the module docstring)."""
    a = dof / 2.0
    return float(10 / np.log(10) * np.sqrt(special.polygamma(1, a) + (special.digamma(a) - np.log(a)) ** 2))


def coherence_noise(dof: float, probability: float = BAND_PROBABILITY) -> float:
    """The coherence an estimate shows, at ``probability``, between two uncorrelated channels from averaging
    alone: ``gamma^2`` of ``n = dof / 2`` independent averages is Beta(1, n - 1) distributed, so this is
    ``1 - (1 - p)^(1 / (n - 1))`` (Bendat and Piersol, Random Data, sec. 9.2.3)."""
    n = max(dof / 2.0, 1.0 + 1e-9)
    return float(1.0 - (1.0 - probability) ** (1.0 / (n - 1.0)))


def coherence_sigma(target_coherence, dof: float) -> np.ndarray:
    """The standard deviation of an estimated coherence of true value ``gamma^2`` from ``n = dof / 2``
    averages: ``sqrt(2) |gamma| (1 - gamma^2) / sqrt(n)`` (Bendat and Piersol, Random Data, eq. 9.82, its
    relative error times ``gamma^2``), and ``1 / n`` (the Beta(1, n - 1) law's) where that is larger, near 0
    and 1."""
    g2 = np.clip(np.asarray(target_coherence, dtype=float), 0.0, 1.0)
    n = max(dof / 2.0, 1.0)
    return np.maximum(np.sqrt(2.0 * g2) * (1.0 - g2) / np.sqrt(n), 1.0 / n)


def coherence_band(target_coherence, dof: float, count: int, probability: float = BAND_PROBABILITY) -> np.ndarray:
    """How far ``count`` coherence estimates stray from their true values ``gamma^2`` from averaging alone, all
    within it at ``probability``: each at ``q = probability^(1/count)``, the Beta law's quantile
    ``1 - (1 - q)^(1/(n - 1))`` where ``gamma^2 = 0`` and ``z_q`` :func:`coherence_sigma` elsewhere (the larger
    of the two near 0), ``n = dof / 2``."""
    q = probability ** (1.0 / max(int(count), 1))
    n = max(dof / 2.0, 1.0 + 1e-9)
    zero = 1.0 - (1.0 - q) ** (1.0 / (n - 1.0))
    return np.maximum(stats.norm.ppf(0.5 + 0.5 * q) * coherence_sigma(target_coherence, dof) * (
        np.asarray(target_coherence) > 0), zero)


def dof_for_band(half_width_db: float, lines: int, probability: float = 0.95) -> float:
    """The degrees of freedom at which ``lines`` independent ASD lines all lie within ``+-half_width_db`` of the
    truth with ``probability`` (from averaging alone): the averaging a +-1.5 dB specification asks."""
    per_line = probability ** (1.0 / max(lines, 1))
    lo, hi = 1.0, 1e7
    for _ in range(80):
        mid = np.sqrt(lo * hi)
        a, b = chi2_band_db(mid, per_line)
        if max(-a, b) > half_width_db:
            lo = mid
        else:
            hi = mid
    return float(hi)


def dof_for_coherence(tolerance: float, target_coherence, count: int, probability: float = 0.95) -> float:
    """The degrees of freedom at which ``count`` coherence estimates of true values ``target_coherence`` all
    lie within ``tolerance`` with ``probability`` (:func:`coherence_band`)."""
    g2 = np.atleast_1d(np.asarray(target_coherence, dtype=float))
    lo, hi = 2.0, 1e9
    for _ in range(80):
        mid = np.sqrt(lo * hi)
        if np.max(coherence_band(g2, mid, count, probability)) > tolerance:
            lo = mid
        else:
            hi = mid
    return float(hi)


def _db_ratio(measured, target) -> np.ndarray:
    """``10 log10(measured / target)`` [dB]; nan where the target is zero (a measured zero is the smallest float)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(target > 0, 10 * np.log10(np.maximum(measured, np.finfo(float).tiny)
                                                  / np.where(target > 0, target, 1)), np.nan)


@dataclass(frozen=True)
class SpectralComparison:
    """A measured spectral matrix against its target, line by line (:func:`compare_spectra`).

    Attributes
    ----------
    frequencies : ndarray (m,) [Hz]
    target, measured : ndarray (m, 6, 6) complex
    dof : float
        The estimate's equivalent degrees of freedom.
    """

    frequencies: np.ndarray
    target: np.ndarray
    measured: np.ndarray
    dof: float
    correlation: tuple = (1.0,)      #: its ASD's correlation at lines 0, 1, ... apart (:func:`line_correlation`)

    @property
    def active(self) -> np.ndarray:
        """The axes the target has content on (6,)."""
        return np.real(np.diagonal(self.target, axis1=1, axis2=2)).max(axis=0) > 0

    @property
    def db_error(self) -> np.ndarray:
        """Each line's ASD error ``10 log10(measured / target)`` (m, 6); nan where the target's ASD is zero."""
        return _db_ratio(np.real(np.diagonal(self.measured, axis1=1, axis2=2)),
                         np.real(np.diagonal(self.target, axis1=1, axis2=2)))

    @property
    def trace_db_error(self) -> np.ndarray:
        """Each line's error of the trace, the sum of the ASDs (m,). [dB]"""
        return _db_ratio(np.real(np.trace(self.measured, axis1=1, axis2=2)),
                         np.real(np.trace(self.target, axis1=1, axis2=2)))

    @property
    def coherence_error(self) -> np.ndarray:
        """Measured minus target coherence (m, 6, 6), at the lines where the target has both axes (0 elsewhere)."""
        t = np.real(np.diagonal(self.target, axis1=1, axis2=2)) > 0
        e = coherence_of(self.measured) - coherence_of(self.target)
        return np.where(t[:, :, None] & t[:, None, :], e, 0.0)

    @property
    def phase_error_deg(self) -> np.ndarray:
        """Measured minus target phase (m, 6, 6), wrapped to (-180, 180], where the target's coherence is at
        least :data:`PHASE_COHERENCE`; nan elsewhere. [deg]"""
        g2 = coherence_of(self.target)
        e = np.degrees(np.angle(self.measured * np.conj(self.target)))
        return np.where(g2 >= PHASE_COHERENCE, e, np.nan)

    def summary(self) -> dict:
        """The figures of merit: per channel and over all, and the statistical floor they compare with."""
        e = self.db_error
        active = self.active
        channels = {}
        for i, name in enumerate(CHANNELS):
            if not active[i]:
                continue
            v = e[:, i][np.isfinite(e[:, i])]
            channels[name] = {"rms_db": float(np.sqrt(np.mean(v ** 2))), "max_abs_db": float(np.max(np.abs(v))),
                              "within_1_5_db": float(np.mean(np.abs(v) <= 1.5)),
                              "within_3_db": float(np.mean(np.abs(v) <= 3.0))}
        values = e[:, active]
        values = values[np.isfinite(values)]
        trace = self.trace_db_error[np.isfinite(self.trace_db_error)]
        pairs = np.triu(np.ones((6, 6), bool), 1) & active[:, None] & active[None, :]
        coherence = np.abs(self.coherence_error[:, pairs])
        band = coherence_band(coherence_of(self.target)[:, pairs], self.dof, coherence.size)
        phase = np.abs(self.phase_error_deg[:, pairs])
        low, high = chi2_band_db(self.dof)
        return {
            "channels": channels,
            "rms_db": float(max(c["rms_db"] for c in channels.values())) if channels else float("nan"),
            "max_abs_db": float(np.max(np.abs(values))) if values.size else float("nan"),
            "within_1_5_db": float(np.mean(np.abs(values) <= 1.5)) if values.size else float("nan"),
            "within_3_db": float(np.mean(np.abs(values) <= 3.0)) if values.size else float("nan"),
            "trace_rms_db": float(np.sqrt(np.mean(trace ** 2))) if trace.size else float("nan"),
            "max_coherence_error": float(np.max(coherence)) if coherence.size else 0.0,
            "coherence_noise_band": float(np.max(band)) if band.size else 0.0,
            "coherence_beyond_band": float(np.max(coherence - band)) if band.size else 0.0,
            "max_phase_error_deg": float(np.nanmax(phase)) if np.any(np.isfinite(phase)) else 0.0,
            "dof": float(self.dof),
            "noise_rms_db": noise_rms_db(self.dof),
            "band_db": [low, high],
            "band_probability": BAND_PROBABILITY,
            "coherence_noise": coherence_noise(self.dof),
        }

    def table(self) -> str:
        """The summary as text, one row per channel."""
        s = self.summary()
        rows = [f"{'channel':8s} {'RMS dB':>8s} {'max |dB|':>9s} {'<=1.5 dB':>9s} {'<=3 dB':>7s}"]
        for name, c in s["channels"].items():
            rows.append(f"{name:8s} {c['rms_db']:8.3f} {c['max_abs_db']:9.3f} {100 * c['within_1_5_db']:8.1f}% "
                        f"{100 * c['within_3_db']:6.1f}%")
        rows.append(f"trace RMS {s['trace_rms_db']:.3f} dB; coherence error <= {s['max_coherence_error']:.3f} "
                    f"(the averaging alone: {s['coherence_noise_band']:.3f} over these lines); "
                    f"phase error <= {s['max_phase_error_deg']:.1f} deg; averaging alone: {s['noise_rms_db']:.3f} dB "
                    f"RMS, {s['band_db'][0]:+.2f}/{s['band_db'][1]:+.2f} dB and a coherence of "
                    f"{s['coherence_noise']:.3f} between uncorrelated axes at {100 * s['band_probability']:g} % "
                    f"({s['dof']:.0f} dof)")
        return "\n".join(rows)


def compare_spectra(target: SpectralTarget, estimate: SpectralEstimate) -> SpectralComparison:
    """The estimate at the target's lines against the target, with its lines' correlation
    (:func:`line_correlation`, :data:`CORRELATION_LAGS` of them)."""
    m = estimate.frequencies.size
    n = 2 * (m - 1)                                      # the segment's length (an odd one's differs by a sample)
    hop = max(1, int(round(n * (1 - estimate.overlap))))
    rho = line_correlation(signal.get_window(estimate.window, n), hop, estimate.segments, CORRELATION_LAGS)
    return SpectralComparison(target.frequencies, target.cpsd, estimate.at(target.frequencies), estimate.dof,
                              tuple(float(r) for r in rho))
