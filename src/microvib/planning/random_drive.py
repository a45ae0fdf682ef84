"""Random drives: the drive's spectral matrix for a random target, its time histories, and its limits.

**The drive's matrix.** With ``H(f)`` the response from the six drives to the measured wrench (the calibrated
model's, :meth:`~microvib.machine.rig.VirtualRig.response`), a drive of spectral matrix ``S_d`` gives the wrench
``H S_d H^H``; the target ``S_t`` asks ``S_d = H^+ S_t H^{+H}`` (:func:`drive_cpsd`; ``H^+`` the pseudo-inverse,
singular values below ``rcond`` of the largest dropped).

**Time histories** (:func:`synthesize`). Frames of ``N = fs / df`` samples are drawn line by line as
``X(f) = N sqrt(df / 2) L(f) z(f)``, with ``L L^H = S_d`` (:func:`hermitian_sqrt`) and ``z`` six independent
circular complex Gaussian values of unit variance, so ``E[X X^H] = N^2 df S_d / 2``: the inverse DFT is a periodic
frame of the drive's spectral matrix. Gaussian, not unit phasors of random phase: a frame of unit phasors has a
periodogram that does not scatter, and a Welch estimate of such a drive's response scatters at 0.80 (independent
axes) to 0.92 (mixed axes) times the chi-square law the statistical floor
(:func:`~microvib.disturbance.cross_spectra.noise_rms_db`) assumes, so a systematic error of that size passed as
the floor; with Gaussian lines the estimate scatters as the floor says (``tests/test_random_control.py``, by
Monte Carlo). Consecutive frames overlap by half and are blended by the power-complementary
window ``sin(pi (n + 1/2) / N)``, whose squares add to one at every sample: the record's variance is
stationary, it has no seams, and it is as long as asked. The blend smooths the spectrum by the window's
kernel, about two lines wide; the loop corrects what is left. The signal is Gaussian (a sum of many
independent lines); sigma clipping at ``crest`` times each channel's RMS bounds its peaks, and the count of
clipped samples is kept.

**Limits** (:func:`random_demand`). The legs' force, stroke, current and voltage for a target follow from the
model's demand per unit wrench ``Q(f)`` (:func:`~microvib.planning.envelope.wrench_demand`): their spectral
matrix is ``Q S_t Q^H``, each leg's RMS ``sqrt(sum_f diag(Q S_t Q^H) df)`` and its peak ``crest`` times that.
A target whose peak would pass a limit is refused before any play, naming the leg, the limit and the line
that contributes most.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import LimitError, RequestError
from ..mechanics.model import Simulator
from .envelope import limit_values, wrench_demand

#: The default crest factor: peaks clipped at 3 sigma, as random controllers commonly do.
DEFAULT_CREST = 3.0
LIMIT_UNITS = {"force": "N", "stroke": "m", "current": "A", "voltage": "V"}
#: A channel whose RMS is below this part of the largest channel's has no content: what it holds is rounding
#: (a corrected matrix's zero rows come back at 1e-16 of the others).
ROUNDING = 1e-9


def hermitian_sqrt(S) -> np.ndarray:
    """``L`` (..., n, n) with ``L L^H = S`` for Hermitian positive semi-definite ``S`` (negative eigenvalues
    of rounding set to zero): ``V sqrt(Lambda)``."""
    w, v = np.linalg.eigh(np.asarray(S))
    return v * np.sqrt(np.clip(w, 0.0, None))[..., None, :]


def drive_cpsd(response, target_cpsd, *, rcond: float = 1e-6) -> np.ndarray:
    """``H^+ S_t H^{+H}`` (f, 6, 6): the drive's spectral matrix for a target, through the response
    ``H`` (f, 6, 6) from drive to measured wrench."""
    Hp = np.linalg.pinv(np.asarray(response), rcond=rcond)
    return Hp @ np.asarray(target_cpsd) @ np.conj(np.swapaxes(Hp, -1, -2))


@dataclass(frozen=True)
class RandomDrive:
    """A synthesised random drive: ``time`` (n,) [s], ``drive`` (n, 6), the RMS each channel was drawn to
    (6,), the crest factor and the number of samples clipped per channel (6,)."""

    time: np.ndarray
    drive: np.ndarray
    rms: np.ndarray
    crest: float
    clipped: np.ndarray


def frame_lines(sample_rate: float, resolution: float) -> np.ndarray:
    """The lines of a frame at ``resolution`` [Hz]: ``0, df, ..., fs/2``."""
    n = int(round(sample_rate / resolution))
    if n < 4 or abs(n * resolution - sample_rate) > 1e-6 * sample_rate:
        raise RequestError("resolution", f"{resolution:g} Hz must divide the sample rate {sample_rate:g} Hz into "
                           "frames of at least four samples")
    return np.arange(n // 2 + 1) * resolution


def synthesize(drive_matrix, *, sample_rate: float, resolution: float, duration: float, seed: int,
               crest: float = DEFAULT_CREST, ramp: float = 0.0) -> RandomDrive:
    """A drive whose spectral matrix is ``drive_matrix`` (m, c, c) on :func:`frame_lines` (the module docstring).

    ``duration`` [s] of samples at ``sample_rate`` [Hz]; ``seed`` draws the phases; ``crest`` clips each
    channel at that many of its RMS; ``ramp`` [s] raised-cosine ramps at both ends (a test's start and its
    shutdown).
    """
    lines = frame_lines(sample_rate, resolution)
    S = np.asarray(drive_matrix)
    if S.ndim != 3 or S.shape[0] != lines.size or S.shape[1] != S.shape[2]:
        raise RequestError("drive_matrix", f"must be ({lines.size}, c, c) on the frame's lines, got {S.shape}")
    if not (np.isfinite(crest) and crest >= 1):
        raise RequestError("crest", f"the crest factor must be at least 1 (sigma), got {crest!r}")
    n_frame = 2 * (lines.size - 1)
    hop = n_frame // 2
    n = int(round(duration * sample_rate))
    if n < 2:
        raise RequestError("duration", f"must hold at least two samples, got {duration!r} s")
    c = S.shape[1]
    L = hermitian_sqrt(S)
    L[0] = 0.0                                                       # no DC
    L[-1] = 0.0                                                      # nor a Nyquist line (it carries no phase)
    scale = n_frame * np.sqrt(resolution / 2.0)
    window = np.sin(np.pi * (np.arange(n_frame) + 0.5) / n_frame)
    rng = np.random.default_rng(seed)
    frames = (n + hop) // hop + 1
    out = np.zeros((frames * hop + n_frame, c))
    for k in range(frames):
        z = (rng.standard_normal((lines.size, c)) + 1j * rng.standard_normal((lines.size, c))) / np.sqrt(2.0)
        X = scale * np.einsum("fij,fj->fi", L, z)
        out[k * hop:k * hop + n_frame] += window[:, None] * np.fft.irfft(X, n=n_frame, axis=0)
    drive = out[hop:hop + n]                                          # where two frames overlap from the start
    rms = np.sqrt(np.real(np.einsum("fii->i", S[1:-1])) * resolution)
    empty = rms <= ROUNDING * max(float(np.max(rms)), np.finfo(float).tiny)
    drive[:, empty] = 0.0                                             # a channel without content: its rounding
    rms = np.where(empty, 0.0, rms)
    limit = crest * rms
    clipped = np.count_nonzero(np.abs(drive) > limit, axis=0)
    drive = np.clip(drive, -limit, limit)
    if ramp > 0:
        from .request import raised_cosine_envelope
        time = np.arange(n) / sample_rate
        drive = drive * raised_cosine_envelope(time, time[-1], ramp)[:, None]
    return RandomDrive(np.arange(n) / sample_rate, drive, rms, float(crest), clipped)


@dataclass(frozen=True)
class RandomDemand:
    """A random target's demands on the legs: ``rms[limit]`` (6,) and ``peak[limit]`` = crest x RMS, each limit's
    ``margin`` (the factor in ASD, power, by which the target could grow: ``(limit / peak)^2``), and the smallest
    margin's limit, leg and line."""

    rms: dict
    peak: dict
    margin: dict
    binding: tuple


def random_demand(model: Simulator, frequencies, cpsd, *, crest: float = DEFAULT_CREST) -> RandomDemand:
    """The demands of a wrench of spectral matrix ``cpsd`` (m, 6, 6) at ``frequencies`` (m,) [Hz] on the legs
    of ``model`` (the module docstring)."""
    f = np.asarray(frequencies, dtype=float)
    df = float(np.mean(np.diff(f))) if f.size > 1 else 1.0
    Q = wrench_demand(model, f)
    limits = limit_values(model)
    rms, peak, margin = {}, {}, {}
    binding = (None, None, None, np.inf)
    for name, q in Q.items():
        per_line = np.real(np.einsum("fla,fab,flb->fl", q, cpsd, np.conj(q)))    # (f, legs) diag(Q S Q^H)
        rms[name] = np.sqrt(np.clip(per_line, 0, None).sum(axis=0) * df)
        peak[name] = crest * rms[name]
        if name in limits:
            with np.errstate(divide="ignore"):
                m = (limits[name] / peak[name]) ** 2
            margin[name] = m
            leg = int(np.argmin(m))
            if m[leg] < binding[3]:
                binding = (name, leg, float(f[int(np.argmax(per_line[:, leg]))]), float(m[leg]))
    return RandomDemand(rms, peak, margin, binding)


def check_random_limits(model: Simulator, frequencies, cpsd, *, crest: float = DEFAULT_CREST,
                        what: str = "the target") -> RandomDemand:
    """:func:`random_demand`, refused with :class:`LimitError` where a peak would pass a limit."""
    demand = random_demand(model, frequencies, cpsd, crest=crest)
    name, leg, line, margin = demand.binding
    if name is not None and margin < 1:
        limit = limit_values(model)[name]
        raise LimitError(f"{what} needs a {name} peak of {demand.peak[name][leg]:.3g} {LIMIT_UNITS[name]} on leg "
                         f"{leg + 1} ({crest:g} x its RMS {demand.rms[name][leg]:.3g}), above the limit {limit:.3g} "
                         f"{LIMIT_UNITS[name]}; the line at {line:g} Hz contributes most. Lower the target by "
                         f"{-10 * np.log10(margin):.1f} dB or the crest factor")
    return demand
