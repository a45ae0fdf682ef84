"""Drive iteration: correct a drive from what the machine measured, ``d_{k+1} = d_k + B H^+ (r - y_k)``.

For a tone target the correction is made tone by tone: the measured wrench's
phasors ``y_k`` (least squares at the known frequencies over the steady
window, :mod:`microvib.disturbance.spectrum`) against the target's ``r``; the drive's
own phasors ``d_k`` the same way; ``H`` the response from drive to measured
wrench at each tone (identified, or from a model); and ``H^+`` its inverse,
regularised where ``H`` is ill conditioned (singular values below
``rcond`` of the largest are dropped). The corrected phasors are added to
the drive under its ramps. On a linear machine with ``H`` exact the error
shrinks by ``1 - B`` a step; with ``H`` off by ``E`` (relative) by about
``|1 - B (1 + E)|``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import RequestError
from ..planning.request import raised_cosine_envelope
from ..disturbance.spectrum import band_limited, extract_tones, has_target, series_errors, series_rfft
from ..disturbance.targets import SampledTarget, ToneTable


def check_gain(gain) -> None:
    """``B`` must lie in (0, 1.5]: past 2 a step overshoots even on an exact response."""
    if not (isinstance(gain, (int, float, np.floating)) and np.isfinite(gain) and 0 < gain <= 1.5):
        raise RequestError("gain", f"must lie in (0, 1.5], got {gain!r}")


def check_rcond(rcond) -> None:
    """The inverse's cut-off must lie in [0, 1): 1 or more would drop every singular value."""
    if not (isinstance(rcond, (int, float, np.floating)) and np.isfinite(rcond) and 0 <= rcond < 1):
        raise RequestError("rcond", f"must lie in [0, 1) (a fraction of the largest singular value), got {rcond!r}")


def safe_gains(uncertainty) -> np.ndarray:
    """Each line's share of the step's gain from the relative uncertainty ``e`` of the response there.

    A step with the response off by ``E`` (relative) leaves ``|1 - b (1 + E)|`` of the error; where ``E`` is
    a rotation by ``phi``, ``|E| = 2 sin(phi / 2)``, the best share is ``b = cos(phi) = 1 - e^2 / 2``, which
    leaves ``sin(phi)``; past ``e = sqrt(2)`` (a phase uncertain by 90 deg) no share helps and the line is
    left alone. Returns ``max(0, 1 - e^2 / 2)``.
    """
    e = np.asarray(uncertainty, dtype=float)
    return np.clip(1.0 - 0.5 * np.where(np.isfinite(e), e, np.inf) ** 2, 0.0, 1.0)


#: How many times its expected noise an error's power must exceed to be corrected in full (a shrunk step):
#: on pure noise (``|e|^2 / 2 sigma^2`` exponential) 1 passes 47 % of the noise's norm, 3 passes 14 %; an error
#: 30 times its noise's power is corrected to 90 %.
SHRINK = 3.0
#: A step that leaves more than this fraction of the error has stalled.
STALL_RATIO = 0.9
#: An error within this many standard deviations of the measurement's noise is at its floor.
NOISE_FLOOR_FACTOR = 4.0


def stop_reason(error: float, previous: float | None, floor: float = 0.0) -> tuple[str, str] | None:
    """Whether a loop should stop after a play whose error is ``error`` (the play before: ``previous``).

    Returns None to go on, or ``(kind, message)`` with ``kind``:

    * ``"floor"``: the error did not fall by a tenth and lies within :data:`NOISE_FLOOR_FACTOR` times
      ``floor``, the measurement's noise (a tone's one standard deviation, a series' RMS): the noise, not the
      drive, holds it up;
    * ``"diverges"``: it grew, above the noise floor;
    * ``"stalls"``: it fell by less than a tenth (:data:`STALL_RATIO`), above the noise floor.

    Errors and ``floor`` in one unit (%).
    """
    if previous is None or error <= STALL_RATIO * previous:
        return None
    if error <= NOISE_FLOOR_FACTOR * floor:
        return "floor", (f"the loop stalls at the floor of the measurement's noise: {error:.4g} % after "
                         f"{previous:.4g} %, the noise alone {floor:.2g} % (a tone's one sigma, a series' RMS); "
                         "longer drives average it down")
    if error > previous:
        return "diverges", (f"the loop diverges: the error grew from {previous:.4g} % to {error:.4g} %; lower "
                            "the gain (--gain) or identify the machine again")
    return "stalls", f"the loop stalls at {error:.4g} % (from {previous:.4g} %), above the measurement's noise"


def series_noise_floor_pct(reference, measured, sample_rate: float, band: tuple[float, float],
                           quiet: float = 1e-4, drive=None) -> float:
    """The RMS error [%] that the measurement's noise alone gives a series in ``band``: the worst channel's.

    With ``drive`` given, the white noise's density is read off the whole record's lines where the drive has
    nothing (:func:`microvib.loop.records.quiet_noise_density`): there the measurement is noise and nothing
    else. Without it, or where no line of the drive is quiet, off the lines of the band where the reference
    has less than ``quiet`` of its largest line; those may also hold what the drive made there (a resonance's
    response beside the target's lines: an error, not noise), so that estimate is an upper bound. Either is
    taken as flat across the band and set against the reference's RMS. 0 where no line is quiet.
    """
    r, y = np.asarray(reference, dtype=float), np.asarray(measured, dtype=float)
    n = r.shape[0]
    f = np.fft.rfftfreq(n, 1.0 / sample_rate)
    R, Y = series_rfft(r), series_rfft(y)
    lines = (f >= band[0]) & (f <= band[1])
    targets = has_target(np.sqrt(np.sum(np.abs(R[lines]) ** 2, axis=0)))     # the channels with an error
    density = np.full(r.shape[1], np.nan)
    if drive is not None:
        from .records import quiet_noise_density
        density = quiet_noise_density(np.arange(n) / sample_rate, drive, y)
    worst = 0.0
    for c in range(r.shape[1]):
        power = np.abs(R[lines, c]) ** 2
        if not targets[c]:
            continue
        empty = power < quiet**2 * power.max()
        if np.isfinite(density[c]):
            noise = n * sample_rate * density[c] ** 2 / 2 * np.count_nonzero(lines)   # E|Y|^2 per line, summed
        elif np.count_nonzero(empty) >= 10:
            noise = np.mean(np.abs(Y[lines, c][empty]) ** 2) * np.count_nonzero(lines)
        else:
            continue
        worst = max(worst, float(100 * np.sqrt(noise / power.sum())))
    return worst


def frf_tone_response(frf: dict, frequencies) -> np.ndarray:
    """An identified ``FRF.npz``'s ``H`` at ``frequencies`` (k, 6, 6), interpolated linearly between its lines."""
    f, H = np.asarray(frf["frequency_hz"]), np.asarray(frf["H"])
    frequencies = np.atleast_1d(np.asarray(frequencies, dtype=float))
    if np.any(frequencies < f[0]) or np.any(frequencies > f[-1]):
        raise RequestError("frf", f"covers {f[0]:g}-{f[-1]:g} Hz, not every tone of the target")
    flat = H.reshape(f.size, -1)
    out = np.stack([np.interp(frequencies, f, flat[:, j].real) + 1j * np.interp(frequencies, f, flat[:, j].imag)
                    for j in range(flat.shape[1])], axis=1)
    if not np.all(np.isfinite(out)):
        raise RequestError("frf", "has no estimate at a tone of the target (ill-conditioned lines)")
    return out.reshape(frequencies.size, *H.shape[1:])


@dataclass(frozen=True)
class Correction:
    """One iteration step on a tone target."""

    drive: np.ndarray               #: (n, 6) the corrected drive
    error_pct: np.ndarray           #: (tones, 6) ``|r - y| / |r|`` per tone and channel before the step, NaN where r = 0
    max_error_pct: float            #: the largest vector error over tones and channels with a target [%]
    dropped_singular_values: int    #: how many the regularised inverse left out, over all tones
    noise_floor_pct: float = 0.0    #: the measurement's noise on the worst-measured tone, one sigma over ``|r|`` [%]
    step_phasors: np.ndarray | None = None  #: (tones, 6) the phasors added to the drive, B included


def tone_correction(target: ToneTable, time, drive, measured, response, *, ramp: float, gain: float = 1.0,
                    rcond: float = 1e-3, tone_gains=None, shrink: bool = False) -> Correction:
    """The corrected drive for a tone target.

    Parameters
    ----------
    target : ToneTable
    time : ndarray (n,)
    drive, measured : ndarray (n, 6)
        The drive played and the wrench measured at ``time``.
    response : ndarray (tones, 6, 6), complex
        Drive to measured wrench at each tone.
    ramp : float
        The drive's ramps [s]; the steady window excludes them and the correction is ramped like the drive.
    gain : float
        ``B``, in (0, 1] for a safe step.
    rcond : float
        Singular values below ``rcond`` times the largest are left out of ``H^+``.
    tone_gains : ndarray (tones,), optional
        Each tone's share of ``B`` in [0, 1] (:func:`safe_gains`: less where the response is uncertain).
    shrink : bool
        Correct each error phasor ``e`` by its share clearly above the measurement's noise, ``max(0, 1 - k 2
        sigma^2 / |e|^2)`` with ``k`` = :data:`SHRINK`: a step that corrected the noise would put it into the
        drive.
    """
    check_gain(gain)
    check_rcond(rcond)
    time = np.asarray(time, dtype=float)
    window = (time[0] + ramp, time[-1] - ramp)
    r = target.amplitudes * np.exp(1j * target.phases)                                # (tones, 6)
    y, sigma = extract_tones(time, measured, target.frequencies, window, return_noise=True)
    error = r - y
    with np.errstate(divide="ignore", invalid="ignore"):
        error_pct = np.where(np.abs(r) > 0, 100 * np.abs(error) / np.abs(r), np.nan)
        floor = np.where(np.abs(r) > 0, 100 * sigma[None, :] / np.abs(r), np.nan)
    if shrink:          # what is left of the error once its noise is taken out (its expected |e|^2 is 2 sigma^2)
        with np.errstate(divide="ignore", invalid="ignore"):
            keep_share = np.clip(1.0 - SHRINK * 2.0 * sigma[None, :] ** 2 / np.abs(error) ** 2, 0.0, 1.0)
        error = error * np.nan_to_num(keep_share)
    dropped, delta = 0, np.zeros_like(error)
    for k in range(target.frequencies.size):
        U, s, Vh = np.linalg.svd(response[k])
        keep = s >= rcond * s[0]
        dropped += int(np.count_nonzero(~keep))
        delta[k] = Vh[keep].conj().T @ ((U[:, keep].conj().T @ error[k]) / s[keep])
    shares = np.ones(target.frequencies.size) if tone_gains is None else np.asarray(tone_gains, dtype=float)
    phasors = gain * shares[:, None] * delta
    step = ramped_tones(target.frequencies, phasors, time, ramp)
    finite = error_pct[np.isfinite(error_pct)]
    floor = floor[np.isfinite(floor)]
    return Correction(np.asarray(drive, dtype=float) + step, error_pct, float(finite.max()) if finite.size else 0.0,
                      dropped, float(floor.max()) if floor.size else 0.0, phasors)


def ramped_tones(frequencies, phasors, time, ramp: float) -> np.ndarray:
    """``sum_k Im(P_k e^{i 2 pi f_k t})`` (n, channels) under raised-cosine ramps of ``ramp`` [s] at both ends:
    a tone correction as it is added to a drive of any length (``t`` from the drive's first sample on)."""
    time = np.asarray(time, dtype=float)
    envelope = raised_cosine_envelope(time - time[0], time[-1] - time[0], ramp)[:, None]
    omega = 2 * np.pi * np.asarray(frequencies, dtype=float)
    return envelope * np.imag(np.exp(1j * omega[None, :, None] * time[:, None, None])
                              * np.asarray(phasors)[None]).sum(axis=1)


def through_inverse(target, time, response_at) -> object:
    """The wrench to make so that a measuring chain shows ``target``: ``r_true(f) = M(f)^-1 r(f)``.

    ``response_at(frequencies) -> (k, 6, 6)`` is the chain's response from
    the true wrench to the measured (e.g. a calibrated
    :meth:`~microvib.machine.rig.VirtualRig.measuring_response`). A tone table stays a
    tone table (its phasors through ``M^-1``, channel by channel and across
    channels); any other target is sampled at ``time`` and corrected line by
    line of its discrete Fourier transform (a :class:`SampledTarget`).
    """
    if isinstance(target, ToneTable):
        M = response_at(target.frequencies)
        r = target.amplitudes * np.exp(1j * target.phases)
        true = np.linalg.solve(M, r[:, :, None])[:, :, 0]
        return ToneTable(target.frequencies, np.abs(true), np.angle(true))
    time = np.asarray(time, dtype=float)
    samples = target.wrench(time)
    spectrum = series_rfft(samples)
    f = np.fft.rfftfreq(time.size, time[1] - time[0])
    true = np.linalg.solve(response_at(f), spectrum[:, :, None])[:, :, 0]
    return SampledTarget(time, np.fft.irfft(true, n=time.size, axis=0))


@dataclass(frozen=True)
class SeriesCorrection:
    """One iteration step on a time-series target (a record, a wheel run-up)."""

    drive: np.ndarray               #: (n, 6) the corrected drive
    rms_error_pct: np.ndarray       #: (6,) RMS of r - y over the RMS of r per channel, in the band, before the step
    trac: np.ndarray                #: (6,) time response assurance criterion (r.y)^2 / (r.r y.y) per channel, in the band
    error_spectrum: tuple           #: (frequencies (f,), ``|R - Y|`` amplitude spectrum (f, 6)) before the step
    dropped_singular_values: int

    @property
    def max_rms_error_pct(self) -> float:
        finite = self.rms_error_pct[np.isfinite(self.rms_error_pct)]
        return float(finite.max()) if finite.size else 0.0


def series_correction(time, drive, measured, reference, response_at, *, band: tuple[float, float],
                      gain: float = 1.0, rcond: float = 1e-3, line_gains=None) -> SeriesCorrection:
    """The corrected drive for a time-series target, line by line of the record's discrete Fourier transform.

    ``E(f) = R(f) - Y(f)`` over the whole record, ``D_k+1(f) = D_k(f) + B b(f) H^+(f) E(f)`` for lines in
    ``band`` (the band the response is known in, the target's content), nothing outside it. The record
    should start and end at rest (ramped), as planned drives do, so that the transform's circularity does not
    matter. ``response_at(frequencies) -> (f, 6, 6)`` is drive to measured wrench; ``line_gains(frequencies)
    -> (f,)`` in [0, 1], optional, each line's share ``b`` of ``B`` (:func:`safe_gains`).
    """
    check_gain(gain)
    check_rcond(rcond)
    time = np.asarray(time, dtype=float)
    d, y, r = (np.asarray(a, dtype=float) for a in (drive, measured, reference))
    fs = 1.0 / (time[1] - time[0])
    rms, trac = series_errors(band_limited(r, fs, band), band_limited(y, fs, band))
    n = time.size
    f = np.fft.rfftfreq(n, time[1] - time[0])
    E = series_rfft(r - y)
    lines = np.nonzero((f >= band[0]) & (f <= band[1]) & (f > 0))[0]
    delta = np.zeros_like(E)
    H = response_at(f[lines])
    U, sv, Vh = np.linalg.svd(H)
    keep = sv >= rcond * sv[:, :1]
    dropped = int(np.count_nonzero(~keep))
    inverse_s = np.where(keep, 1.0 / np.where(keep, sv, 1.0), 0.0)
    projected = np.einsum("fji,fj->fi", U.conj(), E[lines]) * inverse_s
    delta[lines] = np.einsum("fji,fj->fi", Vh.conj(), projected)
    if line_gains is not None:
        delta[lines] *= np.clip(np.asarray(line_gains(f[lines]), dtype=float), 0.0, 1.0)[:, None]
    step = np.fft.irfft(gain * delta, n=n, axis=0)
    spectrum = (f, 2 * np.abs(E) / n)
    return SeriesCorrection(d + step, rms, trac, spectrum, dropped)
