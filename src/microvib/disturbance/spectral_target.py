"""Random targets: the 6x6 cross-spectral density matrix of the base wrench over frequency.

A random vibration specification gives, at each frequency line ``f``, the matrix

    S(f)[i, j] = lim 2 E[X_i(f) conj(X_j(f))] / T        (one-sided, per hertz)

of the wrench channels ``[Fx, Fy, Fz, Mx, My, Mz]`` [N^2/Hz, N N m/Hz, (N m)^2/Hz]. Its diagonal is each axis'
auto-spectral density (ASD); off the diagonal, ``|S_ij|^2 / (S_ii S_jj)`` is the ordinary (magnitude-squared)
coherence ``gamma^2_ij`` of axes ``i`` and ``j``, and ``arg S_ij`` the phase by which axis ``i`` leads axis ``j``
(the convention of ``S = E[x x^H]``; :func:`scipy.signal.csd` ``(x, y)`` is its conjugate, ``E[conj(X) Y]``).
A physical target is Hermitian and positive semi-definite at every line, so no ASD is negative and no coherence
exceeds 1: :class:`SpectralTarget` refuses anything else, naming the line and the axes.

Shaker specifications give ASDs at breakpoints, joined by straight lines on log-log axes (a slope in dB/octave);
:func:`from_breakpoints` does that, with coherences and phases between axes interpolated linearly in log
frequency (uncorrelated axes by default). The wheel's own spectra (its broadband floor, its speed-averaged
harmonics) are in :mod:`microvib.disturbance.wheel_psd`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import MicrovibError, RequestError
from .targets import CHANNELS, UNITS

#: Relative tolerance of the physicality checks: an eigenvalue below ``-TOLERANCE`` times the line's largest, a
#: Hermitian defect or a coherence above 1 beyond it, is refused (rounding of a file's digits passes).
TOLERANCE = 1e-6


def _pair(i: int, j: int) -> str:
    return f"{CHANNELS[i]}-{CHANNELS[j]}"


def check_cpsd(frequencies, cpsd, *, what: str = "the target") -> None:
    """Refuse a spectral matrix that is not physical, naming the first offending line and axes.

    ``frequencies`` (m,) [Hz], positive, increasing and uniformly spaced; ``cpsd`` (m, 6, 6) complex, finite,
    Hermitian, with a non-negative diagonal, coherences at most 1 and no negative eigenvalue (each to
    :data:`TOLERANCE` of the line's largest ASD).
    """
    f = np.asarray(frequencies, dtype=float)
    S = np.asarray(cpsd)
    if f.ndim != 1 or f.size < 2:
        raise MicrovibError(f"{what}: needs at least two frequency lines, got {f.size}")
    if S.shape != (f.size, 6, 6):
        raise MicrovibError(f"{what}: the spectral matrix has shape {S.shape}, not ({f.size}, 6, 6)")
    if not np.all(np.isfinite(f)) or f[0] <= 0:
        raise MicrovibError(f"{what}: the frequencies must be positive and finite (first {f[0]:g} Hz)")
    df = np.diff(f)
    if np.any(df <= 0) or np.ptp(df) > 1e-6 * df.mean():
        k = int(np.argmax(np.abs(df - df.mean())))
        raise MicrovibError(f"{what}: the lines must be uniformly spaced and increasing; the spacing at "
                            f"{f[k]:g} Hz is {df[k]:g} Hz, the mean {df.mean():g} Hz")
    bad = ~np.isfinite(S)
    if np.any(bad):
        k, i, j = np.argwhere(bad)[0]
        raise MicrovibError(f"{what}: the value at {f[k]:g} Hz, {_pair(i, j)} is not finite")
    diag = np.real(np.diagonal(S, axis1=1, axis2=2))
    scale = np.maximum(diag.max(axis=1), np.finfo(float).tiny)            # (m,) the line's largest ASD
    negative = diag < -TOLERANCE * scale[:, None]
    if np.any(negative):
        k, i = np.argwhere(negative)[0]
        raise MicrovibError(f"{what}: the ASD of {CHANNELS[i]} at {f[k]:g} Hz is negative ({diag[k, i]:.3g} "
                            f"{UNITS[i]}^2/Hz)")
    asymmetry = np.abs(S - np.conj(np.swapaxes(S, 1, 2))) > TOLERANCE * scale[:, None, None]
    if np.any(asymmetry):
        k, i, j = np.argwhere(asymmetry)[0]
        raise MicrovibError(f"{what}: not Hermitian at {f[k]:g} Hz: {_pair(i, j)} is not the conjugate of "
                            f"{_pair(j, i)}")
    d = np.clip(diag, 0.0, None)
    with np.errstate(divide="ignore", invalid="ignore"):
        coherence = np.abs(S) ** 2 / (d[:, :, None] * d[:, None, :])
    over = np.nan_to_num(coherence, nan=0.0, posinf=np.inf) > 1 + 1e3 * TOLERANCE
    if np.any(over):
        k, i, j = np.argwhere(over)[0]
        value = coherence[k, i, j]
        raise MicrovibError(f"{what}: the coherence of {_pair(i, j)} at {f[k]:g} Hz is {value:.4g}, above 1"
                            + (" (a cross term where an ASD is zero)" if not np.isfinite(value) else ""))
    lowest = np.linalg.eigvalsh(0.5 * (S + np.conj(np.swapaxes(S, 1, 2))))[:, 0]
    negative = lowest < -TOLERANCE * scale * 6
    if np.any(negative):
        k = int(np.argmax(negative))
        w, v = np.linalg.eigh(S[k])
        axes = [CHANNELS[a] for a in np.argsort(-np.abs(v[:, 0]))[:3]]
        raise MicrovibError(f"{what}: not positive semi-definite at {f[k]:g} Hz: an eigenvalue is {w[0]:.3g} "
                            f"(the line's largest ASD {scale[k]:.3g}); the coherences and phases between "
                            f"{', '.join(axes)} contradict each other")


@dataclass(frozen=True)
class SpectralTarget:
    """A random target: the base wrench's one-sided cross-spectral density matrix at uniformly spaced lines.

    Attributes
    ----------
    frequencies : ndarray (m,)
        The lines, uniformly spaced, positive. [Hz]
    cpsd : ndarray (m, 6, 6) complex
        ``S[k, i, j] = E[X_i conj(X_j)]`` per hertz (the module docstring). [N^2/Hz, N N m/Hz, (N m)^2/Hz]
    """

    frequencies: np.ndarray
    cpsd: np.ndarray

    def __post_init__(self):
        check_cpsd(self.frequencies, self.cpsd)
        f = np.array(self.frequencies, dtype=float)
        S = np.array(self.cpsd, dtype=complex)
        S = 0.5 * (S + np.conj(np.swapaxes(S, 1, 2)))                     # exactly Hermitian
        for a in (f, S):
            a.setflags(write=False)
        object.__setattr__(self, "frequencies", f)
        object.__setattr__(self, "cpsd", S)

    @property
    def resolution(self) -> float:
        """The line spacing. [Hz]"""
        return float(np.mean(np.diff(self.frequencies)))

    @property
    def band(self) -> tuple[float, float]:
        """The first and the last line. [Hz]"""
        return float(self.frequencies[0]), float(self.frequencies[-1])

    @property
    def max_frequency(self) -> float:
        return float(self.frequencies[-1])

    @property
    def asd(self) -> np.ndarray:
        """Each axis' auto-spectral density (m, 6). [N^2/Hz, (N m)^2/Hz]"""
        return np.real(np.diagonal(self.cpsd, axis1=1, axis2=2)).copy()

    @property
    def rms(self) -> np.ndarray:
        """Each axis' RMS over the band (6,): ``sqrt(sum ASD df)``. [N, N m]"""
        return np.sqrt(self.asd.sum(axis=0) * self.resolution)

    def coherence(self) -> np.ndarray:
        """The ordinary coherence ``|S_ij|^2 / (S_ii S_jj)`` (m, 6, 6); 0 where an ASD is zero."""
        return coherence_of(self.cpsd)

    def phase_deg(self) -> np.ndarray:
        """``arg S_ij`` (m, 6, 6), the phase by which axis ``i`` leads axis ``j``. [deg]"""
        return np.degrees(np.angle(self.cpsd))

    def scaled_db(self, level_db: float) -> "SpectralTarget":
        """The target at ``level_db`` (an ASD level, ``10 log10`` of the power ratio: -6 dB halves the RMS)."""
        return SpectralTarget(self.frequencies, self.cpsd * 10.0 ** (level_db / 10.0))

    def on_lines(self, frequencies) -> np.ndarray:
        """The matrix at other lines (n, 6, 6), each entry's magnitude interpolated log-log and its phase
        linearly (0 outside the band), for a drive's frame whose lines are not the target's."""
        f = np.asarray(frequencies, dtype=float)
        out = np.zeros((f.size, 6, 6), dtype=complex)
        inside = (f >= self.frequencies[0] - 1e-9) & (f <= self.frequencies[-1] + 1e-9)
        x, xp = np.log(np.clip(f[inside], self.frequencies[0], self.frequencies[-1])), np.log(self.frequencies)
        tiny = np.finfo(float).tiny
        for i in range(6):
            for j in range(i, 6):
                v = self.cpsd[:, i, j]
                magnitude = np.exp(np.interp(x, xp, np.log(np.maximum(np.abs(v), tiny))))
                magnitude[magnitude <= 2 * tiny] = 0.0
                phase = np.interp(x, xp, np.unwrap(np.angle(v)))
                out[inside, i, j] = magnitude * np.exp(1j * phase)
                out[inside, j, i] = np.conj(out[inside, i, j])
        return out


def coherence_of(cpsd) -> np.ndarray:
    """The ordinary coherence of a spectral matrix (m, n, n): ``|S_ij|^2 / (S_ii S_jj)``, 0 where an ASD is 0."""
    S = np.asarray(cpsd)
    d = np.real(np.diagonal(S, axis1=-2, axis2=-1))
    denominator = d[..., :, None] * d[..., None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(denominator > 0, np.abs(S) ** 2 / np.where(denominator > 0, denominator, 1.0), 0.0)


def _log_log(f, f_points, values, *, name: str) -> np.ndarray:
    """``values`` at breakpoints interpolated on log-log axes onto ``f``; a zero breakpoint gives zero between
    its neighbours only where both are zero (a spectrum switched off), else the error names it."""
    values = np.asarray(values, dtype=float)
    if np.all(values == 0):
        return np.zeros_like(f)
    if np.any(values <= 0):
        k = int(np.argmax(values <= 0))
        raise RequestError(name, f"an ASD at a breakpoint must be positive on log-log axes (or the axis all zero); "
                           f"{values[k]:g} at {f_points[k]:g} Hz")
    return np.exp(np.interp(np.log(f), np.log(f_points), np.log(values)))


def from_breakpoints(frequencies, asd, *, resolution: float, coherence=None, phase_deg=None) -> SpectralTarget:
    """A target from breakpoints, interpolated as shaker specifications are.

    Parameters
    ----------
    frequencies : array (b,)
        The breakpoints, increasing, positive. [Hz]
    asd : array (b, 6)
        Each axis' ASD at the breakpoints; an axis all zero has no content. [N^2/Hz, (N m)^2/Hz]
    resolution : float
        The target's line spacing; the lines are the multiples of it within the breakpoints. [Hz]
    coherence, phase_deg : dict, optional
        ``{(i, j): values (b,)}`` for axis pairs ``i < j`` (indices into ``Fx..Mz``): the ordinary coherence
        ``gamma^2`` and the phase by which ``i`` leads ``j`` [deg] at the breakpoints, interpolated linearly in
        log frequency. Pairs not given are uncorrelated.
    """
    fb = np.asarray(frequencies, dtype=float)
    A = np.asarray(asd, dtype=float)
    if fb.ndim != 1 or fb.size < 2 or np.any(np.diff(fb) <= 0) or fb[0] <= 0 or not np.all(np.isfinite(fb)):
        raise RequestError("frequency_hz", "the breakpoints must be at least two, positive and increasing")
    if A.shape != (fb.size, 6) or not np.all(np.isfinite(A)):
        raise RequestError("asd", f"must be finite, one value per breakpoint and axis ({fb.size}, 6), got {A.shape}")
    if not (np.isfinite(resolution) and resolution > 0):
        raise RequestError("resolution", f"must be positive, got {resolution!r}")
    lines = np.arange(np.ceil(fb[0] / resolution - 1e-9), np.floor(fb[-1] / resolution + 1e-9) + 1) * resolution
    if lines.size < 2:
        raise RequestError("resolution", f"{resolution:g} Hz leaves fewer than two lines in {fb[0]:g}-{fb[-1]:g} Hz")
    S = np.zeros((lines.size, 6, 6), dtype=complex)
    for i in range(6):
        S[:, i, i] = _log_log(lines, fb, A[:, i], name=f"asd {CHANNELS[i]}")
    x, xp = np.log(lines), np.log(fb)
    pairs = set(coherence or {}) | set(phase_deg or {})
    for (i, j) in sorted(pairs):
        if not (0 <= i < j < 6):
            raise RequestError("coherence", f"a pair of axes must be (i, j) with 0 <= i < j < 6, got {(i, j)}")
        g2 = np.asarray((coherence or {}).get((i, j), np.zeros(fb.size)), dtype=float)
        ph = np.asarray((phase_deg or {}).get((i, j), np.zeros(fb.size)), dtype=float)
        for name, v in ((f"coherence {_pair(i, j)}", g2), (f"phase {_pair(i, j)}", ph)):
            if v.shape != fb.shape or not np.all(np.isfinite(v)):
                raise RequestError(name, f"needs one finite value per breakpoint ({fb.size})")
        if np.any((g2 < 0) | (g2 > 1)):
            k = int(np.argmax((g2 < 0) | (g2 > 1)))
            raise RequestError(f"coherence {_pair(i, j)}", f"must lie in [0, 1]; {g2[k]:g} at {fb[k]:g} Hz")
        cross = np.sqrt(np.interp(x, xp, g2) * np.real(S[:, i, i] * S[:, j, j])) * np.exp(1j * np.radians(
            np.interp(x, xp, ph)))
        S[:, i, j], S[:, j, i] = cross, np.conj(cross)
    return SpectralTarget(lines, S)
