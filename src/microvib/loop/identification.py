"""System identification: an excitation for all six legs at once, and the 6x6 frequency response it measures.

Excitation
----------
:func:`random_excitation` gives each leg its own band-limited Gaussian noise
(independent generators, so the legs are uncorrelated), flat in ``[lo, hi]``
Hz, scaled to an RMS ``level`` per leg, under raised-cosine ramps. Its peak is
about four times the RMS; it must stay within the model's limits (checked
by the writer, as for every drive).

Frequency response
------------------
:func:`estimate_frf` is the H1 estimator of multiple-input testing: over
Hann-windowed blocks with half overlap, the cross-spectral matrices
``G_uu = sum U U^H`` (6 x 6) and ``G_yu = sum Y U^H`` give
``H1 = G_yu G_uu^-1`` line by line, the response from drive to measured
wrench. H1 is unbiased by noise on the outputs (the measurement's); noise
on the inputs would bias it low, which a rig's drive (known exactly) does
not have. Each output's multiple coherence ``gamma_i^2 = (G_yu G_uu^-1
G_uy)_ii / G_yy,ii`` says how much of it the six inputs explain; the
random error of ``|H|`` is about ``sqrt((1 - gamma^2) / (2 n_d gamma^2))``
for ``n_d`` blocks and one input; with six, element ``H_ij`` has the
variance ``G_nn,i [G_uu^-1]_jj / (n_d - 6)`` (``G_nn`` the unexplained part
of the output), reported as ``standard_error``.
The condition number of ``G_uu`` per line says whether the six inputs were
independent enough there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal

from ..errors import MicrovibError, RequestError
from ..planning.request import PlanRequest, raised_cosine_envelope


#: Copies of an (n, 6) float array that making an excitation holds at once (noise, spectrum, envelope, ...).
EXCITATION_COPIES = 8
#: The most memory an excitation may take to make [bytes] (4 GiB: some 10 minutes at 20 kHz).
MAX_EXCITATION_BYTES = 4 * 2**30


def _available_memory() -> int | None:
    """Free physical memory [bytes], where the system says (None elsewhere)."""
    import os
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return None


def random_excitation(*, sample_rate: float, duration: float, band: tuple[float, float], level, ramp: float,
                      seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Six uncorrelated band-limited random signals ``(time (n,), drive (n, 6))`` with RMS ``level`` per leg.

    ``level`` is one value or six, in the drive's unit (N for leg forces, V
    for amplifier commands). The noise is shaped in the frequency domain
    (flat in ``band``, zero elsewhere) and ramped in and out over ``ramp``.
    """
    request = PlanRequest(sample_rate, duration, ramp)
    lo, hi = (float(b) for b in band)
    if not 0 <= lo < hi < 0.5 * sample_rate:
        raise RequestError("band", f"must satisfy 0 <= lo < hi < {0.5 * sample_rate:g} Hz, got {band!r}")
    level = np.broadcast_to(np.asarray(level, dtype=float), (6,))
    if not np.all(np.isfinite(level)) or np.any(level <= 0):
        raise RequestError("level", f"must be positive, got {level.tolist()}")
    if not (isinstance(seed, (int, np.integer)) and seed >= 0):
        raise RequestError("seed", f"must be a whole number >= 0, got {seed!r}")
    needed = request.samples * 6 * 8 * EXCITATION_COPIES
    available = _available_memory()
    if needed > MAX_EXCITATION_BYTES or (available is not None and needed > 0.5 * available):
        raise RequestError("duration", f"{duration:g} s at {sample_rate:g} Hz is {request.samples} samples, which "
                                       f"would take about {needed / 2**30:.1f} GiB to make in memory (at most "
                                       f"{MAX_EXCITATION_BYTES / 2**30:g} GiB, and half of what is free"
                                       + (f", {available / 2**30:.1f} GiB" if available else "")
                                       + "): shorten it, or lower the rate")
    t = request.time_grid()
    if 2 * ramp >= t[-1]:
        raise RequestError("ramp", f"two ramps of {ramp:g} s leave nothing of a {t[-1]:g} s excitation")
    f = np.fft.rfftfreq(t.size, 1.0 / sample_rate)
    inside = (f >= lo) & (f <= hi) & (f > 0)
    if np.count_nonzero(inside) < 2:
        raise RequestError("band", f"{lo:g}-{hi:g} Hz holds {np.count_nonzero(inside)} lines of a {t[-1]:g} s "
                                   f"excitation (their spacing is {f[1]:.3g} Hz): widen the band or lengthen the "
                                   "excitation")
    rng = np.random.default_rng(seed)
    spectrum = rng.standard_normal((t.size // 2 + 1, 6)) + 1j * rng.standard_normal((t.size // 2 + 1, 6))
    spectrum[~inside] = 0.0
    noise = np.fft.irfft(spectrum, n=t.size, axis=0)
    envelope = raised_cosine_envelope(t, t[-1], ramp)
    steady = envelope >= 1.0
    noise *= level / np.sqrt(np.mean(noise[steady] ** 2, axis=0))
    return t, noise * envelope[:, None]


@dataclass(frozen=True)
class FrequencyResponse:
    """A measured MIMO frequency response, per line.

    Attributes
    ----------
    frequency_hz : ndarray (f,)
    H : ndarray (f, outputs, inputs), complex
        Output per input (wrench per leg force [N/N, N m/N] or per command [N/V, N m/V]).
    coherence : ndarray (f, outputs)
        Multiple coherence of each output, in [0, 1].
    condition : ndarray (f,)
        Condition number of the inputs' cross-spectral matrix.
    relative_error : ndarray (f, outputs)
        The largest standard error of an output's row over the row's largest ``|H|``.
    standard_error : ndarray (f, outputs, inputs)
        Random error of each element (one standard deviation), same units as ``H``.
    blocks : int
    resolution_hz : float
    """

    frequency_hz: np.ndarray
    H: np.ndarray
    coherence: np.ndarray
    condition: np.ndarray
    relative_error: np.ndarray
    standard_error: np.ndarray
    blocks: int
    resolution_hz: float

    def as_arrays(self) -> dict:
        """The fields as arrays (the keys of an ``FRF.npz`` file)."""
        return {"frequency_hz": self.frequency_hz, "H": self.H, "coherence": self.coherence,
                "condition": self.condition, "relative_error": self.relative_error,
                "standard_error": self.standard_error,
                "blocks": np.array(self.blocks), "resolution_hz": np.array(self.resolution_hz)}


#: Half-overlapped Hann blocks count as about this many times fewer independent ones.
BLOCK_OVERLAP_FACTOR = 1.1


def blocks_needed(drives: int) -> int:
    """The fewest half-overlapped blocks that identify ``drives`` drives: ``ceil(1.1 (q + 1))``, so that the
    error estimate keeps ``n_d / 1.1 - q`` degrees of freedom, at least one."""
    return int(np.ceil(BLOCK_OVERLAP_FACTOR * (drives + 1)))


def estimate_frf(time, drive, measured, *, resolution: float, window: tuple[float, float] | None = None
                 ) -> FrequencyResponse:
    """H1 estimate of the response from ``drive`` (n, 6) to ``measured`` (n, k) over ``window`` [s].

    ``resolution`` [Hz] sets the block length ``1 / resolution``; blocks are
    Hann-windowed with half overlap. See the module docstring.
    """
    time = np.asarray(time, dtype=float)
    u, y = np.asarray(drive, dtype=float), np.asarray(measured, dtype=float)
    if window is not None:
        keep = (time >= window[0]) & (time <= window[1])
        time, u, y = time[keep], u[keep], y[keep]
    fs = 1.0 / (time[1] - time[0])
    if not (isinstance(resolution, (int, float, np.floating)) and np.isfinite(resolution) and resolution > 0):
        raise RequestError("resolution", f"must be a positive number of Hz, got {resolution!r}")
    n = int(round(fs / resolution))
    if n < 8 or n > time.size:
        raise RequestError("resolution", f"{resolution!r} Hz needs blocks of {n} samples; the record has "
                                         f"{time.size} at {fs:g} Hz")
    step = n // 2
    starts = range(0, time.size - n + 1, step)
    needed = blocks_needed(u.shape[1])
    if len(starts) < needed:
        # H1 of q drives inverts their q x q spectral matrix, of rank at most the blocks averaged; its error
        # counts n_d / 1.1 - q degrees of freedom (below), at least one
        raise RequestError("resolution", f"{resolution!r} Hz gives {len(starts)} half-overlapped blocks of "
                                         f"{n / fs:.3g} s in the {time.size / fs:.3g} s of the record used; an "
                                         f"estimate from {u.shape[1]} drives needs at least {needed}: a longer "
                                         f"excitation or a coarser resolution")
    win = signal.get_window("hann", n)
    U = np.stack([np.fft.rfft(u[s:s + n] * win[:, None], axis=0) for s in starts])      # (b, f, 6)
    Y = np.stack([np.fft.rfft(y[s:s + n] * win[:, None], axis=0) for s in starts])      # (b, f, k)
    Guu = np.einsum("bfi,bfj->fij", U, U.conj())
    Gyu = np.einsum("bfi,bfj->fij", Y, U.conj())
    Gyy = np.einsum("bfi,bfi->fi", Y, Y.conj()).real
    f = np.fft.rfftfreq(n, 1.0 / fs)
    condition = np.linalg.cond(Guu)
    H = np.full(Gyu.shape, np.nan, dtype=complex)
    ok = np.isfinite(condition) & (condition < 1e12)
    H[ok] = np.linalg.solve(np.swapaxes(Guu[ok], 1, 2), np.swapaxes(Gyu[ok], 1, 2)).swapaxes(1, 2)  # Gyu Guu^-1
    explained = np.einsum("fij,fij->fi", H, Gyu.conj()).real                       # (H Guy)_ii
    blocks = len(starts)
    with np.errstate(divide="ignore", invalid="ignore"):
        coherence = np.clip(np.where(Gyy > 0, explained / Gyy, 0.0), 0.0, 1.0)
        # the random error of each element: var(H_ij) = G_nn,i [G_uu^-1]_jj / (n_d - q), with the output's
        # unexplained part G_nn,i = (1 - gamma_i^2) G_yy,ii and q = 6 inputs (Bendat and Piersol, ch. 9);
        # half-overlapped Hann blocks count as about n_d / 1.1 independent ones
        inverse_diag = np.full((f.size, u.shape[1]), np.nan)
        inverse_diag[ok] = np.real(np.diagonal(np.linalg.inv(Guu[ok]), axis1=1, axis2=2))
        independent = max(blocks / BLOCK_OVERLAP_FACTOR - u.shape[1], 1.0)
        standard_error = np.sqrt(np.maximum((1 - coherence) * Gyy, 0.0)[:, :, None] * inverse_diag[:, None, :]
                                 / independent)
        relative = standard_error.max(axis=2) / np.abs(H).max(axis=2)
    if not np.all(np.isfinite(Gyy)) or not np.any(np.all(np.isfinite(H), axis=(1, 2))):
        raise MicrovibError("the measurement's spectrum is not finite: a value in it is far beyond any wrench")
    return FrequencyResponse(f, H, coherence, condition, relative, standard_error, blocks, fs / n)
