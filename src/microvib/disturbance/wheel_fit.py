"""A wheel's disturbance model fitted from its force-table records: harmonics, modes and floor.

Steps (each with its own module's derivation):

1. segments of one speed and their spectra in the wheel's frame (:mod:`.wheel_spectra`);
2. **the floor and the modes**, first from the floors alone: every segment's PSD with its narrow peaks cut
   (:mod:`.wheel_mode_fit`); the model's floor at every speed is then known, modes included;
3. **harmonics over the whole ladder** (:mod:`.wheel_ladder`): every channel's orders searched in the wheel's
   angle across all segments at once, against that floor, with a stated false-alarm chance
   (``FALSE_HARMONIC`` per channel); a harmonic found in one channel sought in the others at its order
   (``FALSE_CHANNEL`` each); orders of different channels that agree within three standard errors are one
   harmonic. Each harmonic's phasor in every segment by least squares at its known frequency (constant speed,
   :func:`~microvib.disturbance.spectrum.extract_tones`) or in the wheel's angle (a run,
   :func:`~microvib.disturbance.order_tracking.track_orders`), all harmonics together; a rotating channel's
   amplitude is its forward circular component ``(P_2 - i P_1) / 2``; its standard error per quadrature
   ``sqrt(S / T)`` with ``S`` the floor's PSD at the tone (over ``sqrt 2`` for a rotating channel's two axes,
   times :func:`tracking_noise_factor` for a run). Segments where two harmonics lie closer than
   ``CROWDED`` of a resolution cell are left out of both;
4. **the modes again, with the harmonics**: the floors with every harmonic's lines cut and the harmonics'
   amplitudes where they stand out, fitted together, both transmissions of the whirls tried
   (:func:`~.wheel_mode_fit.fit_modes`); then one more search, on what the harmonics found leave
   (a harmonic hidden beside a stronger one), and the modes once more if it finds any;
5. **coefficients**: ``|P_j| ~ Rice(C Omega_j^2 |T_c(h nu_j, nu_j)|, sigma_j)`` over every segment, ``C`` its
   maximum-likelihood value with its standard error (:func:`~.wheel_ladder.rice_fit`), and the ladder SNR
   ``C sqrt(sum m_j^2 / sigma_j^2)``. The purely empirical ``C`` (no modes) is kept beside it. Phases
   relative to the harmonic's strongest channel are the circular mean over speeds of the phasors with the
   modes' phase taken out.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import stats

from .order_tracking import track_orders
from .spectrum import extract_tones
from .wheel import CHANNEL_AXES, CHANNEL_NAMES, Harmonics, SpeedProfile, WheelModel
from .wheel_ladder import FALSE_CHANNEL, FALSE_HARMONIC, OrderSpectra, rice_fit, search_cells, search_orders, \
    weighted_exponential_sf
from .wheel_mode_fit import fit_modes
from .wheel_modes import amplification
from .wheel_floors import CUT_LINES, FloorModel, band_floors, branch_spectra, floors_of, harmonic_lines, steady, \
    strong_lines
from .wheel_spectra import segments_of, spectrum, welch_length

MIN_SEGMENTS = 3
#: Two harmonics closer in a segment than this share of its resolution cell ``1 / revolutions`` are fitted
#: together there, but their phasors in that segment are not used.
CROWDED = 0.75
#: Orders of two channels that agree within this many combined standard errors are one harmonic.
SAME_ORDER_SIGMAS = 3.0
#: A harmonic's share of segments where it stands this many standard errors out is its ``confidence``.
SEGMENT_SNR = 3.0

__all__ = ["CHANNEL_AXES", "FittedHarmonic", "WheelFit", "fit_wheel", "tracking_noise_factor"]


@dataclass
class FittedHarmonic:
    """One harmonic found in the records, and its fit per channel (SI, as :class:`~.wheel.Harmonics`)."""

    order: float
    order_sigma: float
    confidence: float                                        # share of its segments where it stands 3 sigma out
    segments: int                                            # how many
    coefficient: dict = field(default_factory=dict)          # channel -> C
    coefficient_sigma: dict = field(default_factory=dict)    # channel -> standard error of C
    empirical: dict = field(default_factory=dict)            # channel -> C of the purely empirical fit
    phase: dict = field(default_factory=dict)                # channel -> rad, relative
    amplitude: dict = field(default_factory=dict)            # channel -> (b,) measured amplitudes (NaN: none)
    amplitude_sigma: dict = field(default_factory=dict)      # channel -> (b,)
    reduced_chi2: dict = field(default_factory=dict)         # channel -> misfit of the Rice law per segment
    snr: dict = field(default_factory=dict)                  # channel -> ladder SNR
    false_alarm: dict = field(default_factory=dict)          # channel -> chance noise alone gives its statistic
    searched: tuple = ()                                     # channels whose own search found it


@dataclass
class WheelFit:
    """Everything the fit found, with what it could not explain (see :func:`fit_wheel`)."""

    speeds_hz: np.ndarray
    sources: list
    band: tuple
    harmonics: list
    mode_fit: object
    channels: list
    frequency: np.ndarray            # (m,) Welch lines [Hz]
    psd: dict                        # channel -> (b, m) measured PSD per axis
    floor_psd: dict                  # floor series (an axial channel, a rotating one's "+" and "-") -> (b, m') peaks cut
    findings: list
    seconds: float = 0.0
    thresholds: dict = field(default_factory=dict)    # channel -> false-alarm threshold per order of its search
    floor_frequency: np.ndarray = None                # (m',) the lines of floor_psd [Hz] (finer than frequency's)

    @property
    def modes(self):
        return self.mode_fit.modes

    def model(self, *, speed_rpm: float | None = None, axis=(0.0, 0.0, 1.0), position=(0.0, 0.0, 0.0),
              mount_point=(0.0, 0.0, 0.0), empirical: bool = False) -> WheelModel:
        """The fitted wheel as a :class:`~.wheel.WheelModel` at ``speed_rpm`` (the middle measured speed by default);
        ``empirical`` drops the modes and takes the purely empirical coefficients."""
        channels = {}
        for name in self.channels:
            rows = [(h.order, (h.empirical if empirical else h.coefficient)[name], h.phase.get(name, 0.0))
                    for h in self.harmonics if name in h.coefficient]
            channels[name] = (Harmonics(*(np.array(v, dtype=float) for v in zip(*rows))) if rows
                              else Harmonics.empty())
        omega = 2 * np.pi * (speed_rpm / 60 if speed_rpm is not None else float(np.median(self.speeds_hz)))
        lo, hi = 2 * np.pi * float(self.speeds_hz.min()), 2 * np.pi * float(self.speeds_hz.max())
        return WheelModel(channels, SpeedProfile(omega, omega), np.asarray(axis, float), np.asarray(position, float),
                          np.asarray(mount_point, float), () if empirical else self.modes,
                          None if empirical else self.mode_fit.floor, (lo, hi))

    def modelled_psd(self, channel: str, j: int, empirical: bool = False):
        """The model's floor PSD per axis of ``channel`` at segment ``j`` on :attr:`frequency` (tones apart)."""
        floor = self.mode_fit.floor
        modes = () if empirical else self.modes
        return floor.at(channel, self.frequency, modes, self.speeds_hz[j]) ** 2

    def band_rms(self, channel: str, empirical: bool = False):
        """``(measured, modelled)`` RMS (b,) of ``channel`` over the band at each speed, its axes together:
        the measured from the PSD, the modelled from the fitted tones and floor."""
        f = self.frequency
        df = f[1] - f[0]
        inside = (f >= self.band[0]) & (f <= self.band[1])
        axes = len(CHANNEL_AXES[channel])
        measured = np.sqrt(axes * np.sum(self.psd[channel][:, inside], axis=1) * df)
        model = np.zeros(self.speeds_hz.size)
        for j, nu in enumerate(self.speeds_hz):
            tones = 0.0
            for h in self.harmonics:
                if channel in h.coefficient and self.band[0] <= h.order * nu <= self.band[1]:
                    c = h.empirical[channel] if empirical else h.coefficient[channel]
                    a = 1.0 if empirical else abs(amplification(self.modes, channel, h.order * nu, nu))
                    tones += axes * (c * (2 * np.pi * nu) ** 2 * a) ** 2 / 2
            floor = axes * np.sum(self.modelled_psd(channel, j, empirical)[inside]) * df
            model[j] = np.sqrt(tones + floor)
        return measured, model


def tracking_noise_factor(n: int = 4096) -> float:
    """How much more noise an order-tracked phasor carries than a steady tone fit over the same samples.

    :func:`~microvib.disturbance.order_tracking.track_orders` fits each order's envelope as a quadratic in time,
    Hann-weighted, and takes its value at the block's middle. With the sine and cosine averaging to a half, the
    variance of that value is the weighted least-squares sandwich ``n [(T'WT)^-1 T'W^2T (T'WT)^-1]_00`` (columns
    ``T = 1, tau, tau^2``) times a steady fit's: its square root is about 1.70.
    """
    tau = (np.arange(n) + 0.5) / n - 0.5
    w = 0.5 - 0.5 * np.cos(2 * np.pi * (np.arange(n) + 0.5) / n)
    t = np.stack([np.ones(n), tau, tau**2], axis=1)
    inv = np.linalg.inv(t.T @ (w[:, None] * t))
    return float(np.sqrt(n * (inv @ t.T @ ((w**2)[:, None] * t) @ inv)[0, 0]))


def _phasors(seg, orders):
    """``(phasors (k, 6) referred to the wheel's angle, the samples they make (n, 6))`` of the harmonics ``orders``
    in a segment: at their frequencies (steady) or in angle (a run)."""
    local = np.nan_to_num(seg.local)
    t = seg.time - seg.time[0]
    if steady(seg):
        p = extract_tones(t, local, orders * seg.speed_hz, return_noise=False)
        arg = 2 * np.pi * np.outer(t, orders * seg.speed_hz)
        made = np.sin(arg) @ p.real + np.cos(arg) @ p.imag
        return p * np.exp(-1j * orders * seg.angle[0])[:, None], made
    speed = np.gradient(seg.angle, seg.time)
    track = track_orders(seg.time, local, seg.angle, speed, orders, speed_step=np.ptp(speed) * 1.01 + 1e-9)
    p = track.phasors[0]
    # what they make, each as its phasor at the middle speed scaled as Omega^2 across the segment
    scale = (speed / track.speed[0]) ** 2
    arg = np.outer(seg.angle, orders)
    made = (scale[:, None] * np.sin(arg)) @ np.nan_to_num(p.real) + (scale[:, None] * np.cos(arg)) @ np.nan_to_num(
        p.imag)
    return p, made


def _channel_phasor(p, channel):
    axes = CHANNEL_AXES[channel]
    return (p[..., axes[1]] - 1j * p[..., axes[0]]) / 2 if len(axes) == 2 else p[..., axes[0]]


def _merge(detections, resolution):
    """One harmonic per order: detections of different channels within ``SAME_ORDER_SIGMAS`` combined standard
    errors, or closer than ``CROWDED`` of the finest ``resolution`` (no segment could fit them apart), are one.
    ``detections``: channel -> [(order, sigma, p, ...)]. Returns ``[(order, sigma, {channel: p})]`` ascending."""
    rows = sorted((o, s, c, p) for c, found in detections.items() for o, s, p, *_ in found)
    merged = []
    for order, sigma, channel, p in rows:
        last = merged[-1] if merged else None
        if (last is not None and channel not in last[2]
                and abs(order - last[0]) < max(SAME_ORDER_SIGMAS * np.hypot(sigma, last[1]), CROWDED * resolution)):
            w1, w2 = 1 / last[1] ** 2, 1 / sigma**2
            last[0] = (w1 * last[0] + w2 * order) / (w1 + w2)
            last[1] = float(1 / np.sqrt(w1 + w2))
            last[2][channel] = p
        else:
            merged.append([order, sigma, {channel: p}])
    return [tuple(m) for m in merged]


class _Ladder:
    """The harmonics' phasors in every segment and what each channel holds of them."""

    def __init__(self, segments, orders, band):
        self.segments, self.orders = segments, np.asarray(orders, dtype=float)
        speeds = np.array([s.speed_hz for s in segments])
        revolutions = np.array([abs(s.angle[-1] - s.angle[0]) / (2 * np.pi) for s in segments])
        self.phasors = np.full((len(segments), self.orders.size, 6), np.nan + 0j)
        self.made = []
        for j, seg in enumerate(segments):
            inside = (self.orders * seg.speed_hz >= band[0]) & (self.orders * seg.speed_hz <= band[1])
            made = np.zeros_like(np.nan_to_num(seg.local))
            if np.any(inside):
                p, m = _phasors(seg, self.orders[inside])
                self.phasors[j, inside] = p
                if m is not None:
                    made = m
            self.made.append(made)
            # two harmonics closer than CROWDED of a cell: their phasors here are not used
            gap = np.abs(self.orders[:, None] - self.orders[None, :]) * revolutions[j]
            np.fill_diagonal(gap, np.inf)
            crowded = np.any(gap < CROWDED, axis=1)
            self.phasors[j, crowded] = np.nan
        self.speeds, self.duration = speeds, np.array([s.duration for s in segments])
        self.noise_factor = np.array([1.0 if steady(s) else tracking_noise_factor() for s in segments])

    def residual(self):
        """Each segment's samples less what the harmonics found make there (steady segments; runs as they are)."""
        return [np.nan_to_num(s.local) - m for s, m in zip(self.segments, self.made)]

    def channel(self, i, channel, floor_model):
        """``(amplitudes (b,), sigmas (b,), m (b,) for C = 1)`` of harmonic ``i`` in ``channel``."""
        f = self.orders[i] * self.speeds
        amp = np.abs(_channel_phasor(self.phasors[:, i], channel))
        psd = np.array([floor_model.psd(channel, np.atleast_1d(f[j]), j)[0] for j in range(self.speeds.size)])
        sigma = self.noise_factor * np.sqrt(psd / self.duration) / np.sqrt(len(CHANNEL_AXES[channel]))
        m = np.array([floor_model.gain(channel, np.atleast_1d(f[j]), j)[0] for j in range(self.speeds.size)])
        return amp, sigma, m


def _presence(amp, sigma, m):
    """The chance that noise alone gives harmonic amplitudes ``amp`` this large, weighting each segment by the
    SNR the model expects there (:mod:`.wheel_ladder`): ``|P|^2 / 2 sigma^2`` is a unit exponential in noise."""
    ok = np.isfinite(amp) & (sigma > 0) & (m > 0)
    if np.sum(ok) < MIN_SEGMENTS:
        return 1.0
    lam = (m[ok] / sigma[ok]) ** 2 / 2
    w = lam / lam.sum()
    z = amp[ok] ** 2 / (2 * sigma[ok] ** 2)
    return float(weighted_exponential_sf([np.sum(w * z)], w[:, None])[0])


def fit_wheel(records, *, axis=(0.0, 0.0, 1.0), centre=(0.0, 0.0, 0.0), band=None, speed_step_hz=None,
              progress=None) -> WheelFit:
    """Fit a wheel's model to its records (:class:`~microvib.files.wheel_records.WheelRecord`).

    Parameters
    ----------
    axis, centre : array_like (3,)
        The spin axis and the wheel's centre in the table's frame [m].
    band : (float, float), optional
        Frequencies fitted [Hz]; by default from half the lowest speed's fundamental to 0.4 of the sample rate.
    speed_step_hz : float, optional
        Width of a run's speed segments [rev/s] (its span over 20 by default).
    progress : callable, optional
        Called with a line of text at each step.
    """
    import time as _time

    say = progress or (lambda _msg: None)
    t0 = _time.perf_counter()
    segments = segments_of(records, axis, centre, speed_step_hz=speed_step_hz)
    rate = records[0].rate
    nperseg = welch_length(min(s.time.size for s in segments))
    spectra = [spectrum(s, nperseg) for s in segments]
    freq = spectra[0].frequency
    if band is None:           # from half the lowest fundamental (the Welch window's low lines are no floor)
        band = (max(0.5 * min(s.speed_hz for s in segments), 8 * freq[1]), 0.4 * rate)
    band = (float(band[0]), float(band[1]))
    speeds = np.array([s.speed_hz for s in segments])
    say(f"{len(segments)} segments at {60 * speeds.min():.0f}-{60 * speeds.max():.0f} rpm, "
        f"{freq[1]:.3g} Hz lines, band {band[0]:.3g}-{band[1]:.4g} Hz")
    channels = [c for c in CHANNEL_NAMES if not np.all(np.isnan(spectra[0].psd[:, CHANNEL_AXES[c][0]]))]
    df = freq[1] - freq[0]
    # the floors at twice the resolution where the records allow (two averages or more): a mode's sharp peak,
    # smeared by a Welch window's width, would otherwise be fitted wider than it is; in bands the estimate is as
    # steady as at the coarser lines
    shortest = min(s.time.size for s in segments)
    fine_n = 2 * nperseg if shortest >= 3 * nperseg else nperseg
    fine_spectra = [spectrum(s, fine_n) for s in segments] if fine_n != nperseg else spectra
    ffreq, fdof = fine_spectra[0].frequency, fine_spectra[0].dof
    ratio = fine_n // nperseg

    def fine_lines(lines):
        return [np.unique(np.concatenate([ratio * a + k for k in range(-(ratio // 2), ratio // 2 + 1)])) if a.size
                else a for a in lines]

    # 2. the floor and the modes from the floors alone
    branches = branch_spectra(segments, fine_n, channels)
    strong = fine_lines(strong_lines(segments, spectra, band))
    cut = ratio * CUT_LINES                 # the same width in hertz at either resolution
    _, floors = floors_of(fine_spectra, branches, channels, strong, cut)
    psd = {c: np.stack([np.mean(sp.psd[:, CHANNEL_AXES[c]], axis=1) for sp in spectra]) for c in channels}
    centres, widths, band_floor, weights = band_floors(ffreq, floors, band, fdof, speeds.size)
    say("fitting the modes and the floor")
    mode_fit = fit_modes(speeds, centres, band_floor, weights, band, spans=widths)
    say(f"{len(mode_fit.modes)} modes in the floor, reduced chi-square {mode_fit.reduced_chi2:.3g}")

    def search(data, exclude, window="hann"):
        model = FloorModel(mode_fit, speeds, band, ffreq, floors)
        spectra_o = OrderSpectra(segments, channels, data, window)
        return {c: search_orders(spectra_o, c, model.psd, model.gain, band, min_segments=MIN_SEGMENTS,
                                 exclude=exclude.get(c, ()), progress=say) for c in channels}

    def ladder_of(found):
        """Harmonics from detections: the ladder's phasors and each channel's presence."""
        merged = _merge(found, 1.0 / max(abs(s.angle[-1] - s.angle[0]) / (2 * np.pi) for s in segments))
        ladder = _Ladder(segments, [o for o, _, _ in merged], band)
        model = FloorModel(mode_fit, speeds, band, ffreq, floors)
        entries = []
        for i, (order, sigma, searched) in enumerate(merged):
            for c in channels:
                amp, sd, m = ladder.channel(i, c, model)
                p = _presence(amp, sd, m)
                if p < (threshold if c in searched else FALSE_CHANNEL):
                    entries.append((i, c, p))
        return merged, ladder, entries

    threshold = FALSE_HARMONIC / search_cells(speeds, [abs(s.angle[-1] - s.angle[0]) / (2 * np.pi) for s in segments],
                                              band, MIN_SEGMENTS)
    say("searching every channel's orders over the ladder")
    found = search(None, {})
    merged, ladder, entries = ladder_of(found)
    say(f"{len(merged)} harmonics, {len(entries)} harmonic-channel entries")

    def refit_modes(start):
        lines = harmonic_lines(segments, ladder.orders, ffreq)
        lines = [np.union1d(a, b) for a, b in zip(lines, strong)]
        _, fl = floors_of(fine_spectra, branches, channels, lines, cut)
        ce, wd, bf, wt = band_floors(ffreq, fl, band, fdof, speeds.size)
        model = FloorModel(mode_fit, speeds, band, ffreq, floors)
        tones = []
        for i, c, _ in entries:
            amp, sd, _ = ladder.channel(i, c, model)
            tones.append((c, ladder.orders[i], amp, sd))
        return fit_modes(speeds, ce, bf, wt, band, tones=tones, modes=start, spans=wd), fl

    mode_fit, floors = refit_modes(mode_fit.modes)
    say(f"modes refitted with the harmonics' crossings: {len(mode_fit.modes)}, whirls as "
        f"'{_transmission(mode_fit)}', reduced chi-square {mode_fit.reduced_chi2:.3g}")
    # 4. once more on what the harmonics found leave
    more = search(ladder.residual(), {c: [o for o, _, s in merged if c in s] for c in channels}, "tukey")
    if any(more.values()):
        for c in channels:
            found[c] = list(found[c]) + list(more[c])
        merged, ladder, entries = ladder_of(found)
        say(f"{sum(len(v) for v in more.values())} more beside the stronger ones: {len(merged)} harmonics, "
            f"{len(entries)} entries")
        mode_fit, floors = refit_modes(mode_fit.modes)
    # 5. coefficients through the modes
    model = FloorModel(mode_fit, speeds, band, ffreq, floors)
    modes = mode_fit.modes
    harmonics = {}
    omega2 = (2 * np.pi * speeds) ** 2
    for i, c, p in entries:
        order, sigma_order, searched = merged[i]
        amp, sd, m = ladder.channel(i, c, model)
        coef, coef_sd, snr, _ = rice_fit(amp, m, sd)
        coef_sd = _with_modes(coef, coef_sd, mode_fit, c, order, speeds, m, sd)
        emp, *_ = rice_fit(amp, omega2, sd)
        chi2 = _rice_chi2(amp, coef * m, sd)
        h = harmonics.setdefault(i, FittedHarmonic(order, sigma_order, 0.0, 0, searched=tuple(sorted(searched))))
        h.coefficient[c], h.coefficient_sigma[c], h.snr[c], h.false_alarm[c] = coef, coef_sd, snr, p
        h.empirical[c], h.reduced_chi2[c] = emp, chi2
        h.amplitude[c], h.amplitude_sigma[c] = amp, sd
        inside = np.isfinite(amp)
        stand = amp[inside] > SEGMENT_SNR * sd[inside]
        h.segments = max(h.segments, int(np.sum(stand)))
        h.confidence = max(h.confidence, float(np.mean(stand)) if stand.size else 0.0)
    for i, h in harmonics.items():
        f = h.order * speeds
        ref = max(h.snr, key=h.snr.get)
        q = _channel_phasor(ladder.phasors[:, i], ref) / amplification(modes, ref, f, speeds)
        for c in h.coefficient:
            p = _channel_phasor(ladder.phasors[:, i], c) / amplification(modes, c, f, speeds)
            rel = p * np.conj(q)
            rel = rel[np.isfinite(rel)]
            h.phase[c] = float(np.angle(np.sum(rel / np.maximum(np.abs(rel), 1e-300))))
    out = [harmonics[i] for i in sorted(harmonics)]
    findings = _findings(out, mode_fit, speeds, band, df)
    return WheelFit(speeds, sorted({s.source for s in segments}), band, out, mode_fit, channels, freq, psd,
                    floors, findings, _time.perf_counter() - t0, {c: threshold for c in channels}, ffreq)


def _rice_chi2(amp, mean_amp, sd):
    """The misfit per segment of the amplitudes ``amp`` to the Rice law of ``mean_amp`` and ``sd``: the mean of
    ``((|P| - E|P|) / std|P|)^2`` (1 where the law holds); beyond an SNR of 30 the law is the normal one."""
    ok = np.isfinite(amp) & (sd > 0) & np.isfinite(mean_amp)
    if not np.any(ok):
        return float("nan")
    b = mean_amp[ok] / sd[ok]
    near = b < 30
    mean = np.where(near, 0.0, mean_amp[ok])
    std = np.where(near, 1.0, sd[ok])
    if np.any(near):
        law = stats.rice(b=np.maximum(b[near], 1e-9), scale=sd[ok][near])
        mean[near], std[near] = law.mean(), law.std()
    return float(np.mean(((amp[ok] - mean) / std) ** 2))


def _with_modes(coef, coef_sd, mode_fit, channel, order, speeds, m, sd):
    """``C``'s standard error with the modes' own uncertainty added: ``C`` scales as the inverse of the
    transmissibility it is seen through, averaged over the segments with the weights of its fit
    (``m_j^2 / sigma_j^2``). A harmonic above every mode at every speed knows its ``C`` only as well as the
    modes' transmission far above them (``|1 - sum g|``) is known."""
    cov = mode_fit.covariance
    if cov is None or cov.size == 0 or not np.all(np.isfinite(cov)):
        return coef_sd
    ok = np.isfinite(m) & (sd > 0) & (m > 0)
    if not np.any(ok):
        return coef_sd
    w = (m[ok] / sd[ok]) ** 2
    grad = mode_fit.log_gain_gradient(channel, order * speeds[ok], speeds[ok])
    g = -(w @ grad) / np.sum(w)
    return float(np.sqrt(coef_sd**2 + coef**2 * max(float(g @ cov @ g), 0.0)))


def _transmission(mode_fit):
    kinds = {m.transmission for m in mode_fit.modes if m.kind in ("forward_whirl", "backward_whirl")}
    return "/".join(sorted(kinds)) or "no whirl"


def _findings(harmonics, mode_fit, speeds, band, df):
    """What the fit cannot find or could not explain, in words."""
    out = [f"harmonics are searched over all speeds at once with a false-alarm chance of {FALSE_HARMONIC:g} per "
           f"channel ({FALSE_CHANNEL:g} per harmonic on the other channels); two harmonics of one channel closer "
           f"than a resolution cell of the fastest segment ({1 / (speeds.max() * 1):.3g} Hz / speed) are one"]
    for m in mode_fit.modes:
        crossing = [h.order for h in harmonics if np.any(np.abs(h.order * speeds / m.frequency_at(speeds) - 1)
                                                         < 2 * m.damping)]
        if not crossing:
            out.append(f"{m.kind.replace('_', ' ')} mode at {m.frequency:.4g} Hz: no harmonic crosses it within the "
                       "measured speeds; its damping and share are the floor's alone")
    if not mode_fit.modes:
        out.append("no mode found in the floor: the model is the empirical one")
    if mode_fit.transmission_chi2 and len(mode_fit.transmission_chi2) > 1:
        text = ", ".join(f"{k} {v:.4g}" for k, v in mode_fit.transmission_chi2.items())
        out.append(f"the whirls were fitted both ways they may transmit (reduced chi-square {text}): "
                   f"'{_transmission(mode_fit)}' kept")
    if mode_fit.floor_chi2 > 2:
        out.append(f"the floor's fit leaves a reduced chi-square of {mode_fit.floor_chi2:.3g}: structure in the "
                   "floor that the modes and the smooth baseline do not explain")
    return out
