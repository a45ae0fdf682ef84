"""The wheel's structural modes and broadband floor, fitted to the floors of its records and to the harmonics
where they cross the modes, all together.

The floor of channel ``c`` at speed ``nu`` is modelled as ``B_c(f)^2 G_c(f, nu)^2``: a smooth baseline ``B_c``
(log-log linear between a few breakpoints), the source's spectrum, through the modes' floor gain ``G_c``
(:func:`~microvib.disturbance.wheel_modes.floor_gain`). Each harmonic's amplitude at speed ``nu`` is
``C Omega^2 |T_c(h nu, nu)|``. Steps:

1. the baseline alone, a robust fit to the median of the floors over speed, points that stand above it
   (the modes) clipped;
2. the modes found from what stands above the baseline, segment by segment (peaks of at least
   ``MIN_PEAK_DB``): a translation mode is a peak at one frequency at most speeds; a rocking mode is a
   pair of branches ``f_forward(nu), f_backward(nu)`` with ``f_forward f_backward = f0^2``, found by a
   search over ``f0`` and the gyroscopic ratio ``a`` that counts the peaks each pair explains;
3. every parameter at once by weighted least squares: the log floor in bands (each band's weight from the
   Welch estimate's degrees of freedom) and the harmonics' amplitudes where they stand out (each with its
   standard error; every harmonic's ``C`` solved for each trial, variable projection). A harmonic that sweeps
   through a mode measures its damping and its share of the channel directly; the floor, at every speed,
   its frequency. The whirls are fitted both ways they may transmit (``"mount"`` and ``"rotor"``,
   :mod:`.wheel_modes`) and the one with the smaller chi-square is kept. Standard errors are from the
   Jacobian, scaled by the reduced chi-square where it exceeds one.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field, replace

import numpy as np
from scipy import optimize

from .wheel_channels import ROTATING_CHANNELS
from .wheel_mode_search import MATCH, MAX_DAMPING, baseline_at, find_modes, initial_baseline
from .wheel_modes import WHIRLS, BroadbandFloor, WheelMode, amplification

#: A gain below this passes nothing the data can show: the channel is dropped from the mode.
MIN_GAIN = 1e-3
#: Breakpoints of each channel's baseline.
BASELINE_KNOTS = 8
#: A harmonic's amplitude enters the mode fit in segments where it stands this many standard errors out.
TONE_SNR = 4.0
#: Gains tried for each mode on each channel before the local search: a share below one puts a notch above the
#: mode (``1 - (1 - g) r^2 = 0``), which a local search cannot move across the band to where it belongs.
GAIN_GRID = (0.03, 0.1, 0.2, 0.4, 0.7, 1.0)
#: The largest share a mode is given on a channel: a passive mount carries at most the whole of the source
#: through a mode (the rigid rotor's own transmissibility is a share of one, :mod:`.wheel_rotor`; a stiff path
#: beside the mount makes it less). Left free above one (it was 20, with 1.5 and 3 in the grid), a narrow
#: ladder's fit stopped in a worse minimum: the demonstration wheel from 14 records at 900-3000 rpm gave its
#: radial mode a share of 1.76 (reduced chi-square 1.65), its 5.88 harmonic 38 % low; bounded, a share of
#: 0.999 and that harmonic 1.8 % low, at a smaller chi-square (1.605).
MAX_GAIN = 1.0
#: A fitted mode must change the fit by this much chi-square (its gains this many standard errors) to be kept.
MIN_MODE_SIGMAS = 4.0
#: Points across a band whose mean the model's PSD is compared with.
SUB_POINTS = 4
#: Weight of the baseline's first differences (its log ASD at neighbouring knots), in the same units: without
#: it a mode's share and the source's slope trade (``1 + g rho`` and ``g rho`` differ only below the mode, by
#: ``1 + 2 i zeta r``), and a steep source under a large share fits the floor as well as a flat one.
FLATNESS = 3.0
#: Weight of the baseline's second differences (its log ASD at neighbouring knots), in units of one standard
#: error of a band: the source's spectrum is smooth, and must not bend to mimic a mode's roll-off.
SMOOTHNESS = 30.0


@dataclass(frozen=True)
class ModeFit:
    """Fitted modes and floor, with standard errors (``sigma`` keyed like the parameters) and the fit's chi-square."""

    modes: tuple
    floor: BroadbandFloor
    sigma: list          # per mode: {"frequency", "damping", "gyroscopic", "gains": {...}} standard errors
    reduced_chi2: float
    floor_sigma: dict = None    # channel -> (knots,) relative standard error of the floor's ASD at its breakpoints
    transmission_chi2: dict = field(default_factory=dict)   # whirls' transmission -> reduced chi-square
    floor_chi2: float = float("nan")     # the floor's part alone
    tone_chi2: float = float("nan")      # the harmonics' part alone
    packed: np.ndarray = None            # the modes' fitted parameters (log f0, a, log zeta, log gains, ...)
    layout: list = None                  # how they unpack (before the weak gains were dropped)
    covariance: np.ndarray = None        # their covariance

    def log_gain_gradient(self, channel, frequency, speed_hz):
        """``d log |T_c(f, nu)| / d theta`` (k, p) at ``frequency`` and ``speed_hz`` (k,) for the packed
        parameters ``theta``: how the modes' uncertainty moves what a harmonic is seen through."""
        f, nu = np.atleast_1d(frequency), np.atleast_1d(speed_hz)
        if self.packed is None or self.packed.size == 0:
            return np.zeros((f.size, 0))
        base = np.log(np.abs(amplification(_unpack(self.packed, self.layout)[0], channel, f, nu)))
        out = np.empty((f.size, self.packed.size))
        for p in range(self.packed.size):
            x = self.packed.copy()
            step = 1e-6 * max(abs(x[p]), 1.0)
            x[p] += step
            out[:, p] = (np.log(np.abs(amplification(_unpack(x, self.layout)[0], channel, f, nu))) - base) / step
        return out


def _moved_by(layout):
    """For each packed parameter, the modes whose term it changes (none for a gain: it only weighs a term)."""
    out = []
    for n, (kind, shared, channels, _) in enumerate(layout):
        pair = [n, n + 1] if kind == "forward_whirl" and n + 1 < len(layout) and layout[n + 1][1] else [n]
        if not shared:
            out.append(set(pair))                            # frequency
            if kind == "forward_whirl":
                out.append(set(pair))                        # gyroscopic ratio
        out.append({n})                                      # damping
        out += [set()] * len(channels)                       # gains
    return out


def _pack(modes):
    """Free parameters of the modes: log f0, log zeta, gyroscopic (whirl pairs share f0, a), log gains."""
    x, layout = [], []
    for k, m in enumerate(modes):
        shared = m.kind == "backward_whirl" and k > 0 and modes[k - 1].kind == "forward_whirl"
        if not shared:
            x += [np.log(m.frequency)] + ([m.gyroscopic] if m.kind == "forward_whirl" else [])
        x.append(np.log(m.damping))
        channels = sorted(m.gains)
        x += [np.log(max(m.gains[c], 1e-4)) for c in channels]
        layout.append((m.kind, shared, channels, m.transmission))
    return np.array(x), layout


def _unpack(x, layout):
    modes, i = [], 0
    for kind, shared, channels, transmission in layout:
        if shared:
            f0, a = modes[-1].frequency, modes[-1].gyroscopic
        else:
            f0 = float(np.exp(x[i]))
            i += 1
            a = 0.0
            if kind == "forward_whirl":
                a = float(x[i])
                i += 1
        zeta = float(np.exp(x[i]))
        i += 1
        gains = {c: float(np.exp(x[i + n])) for n, c in enumerate(channels)}
        i += len(channels)
        modes.append(WheelMode(kind, f0, zeta, gains, a, transmission))
    return tuple(modes), i


def _bounds(layout, nb=0):
    """Bounds of the packed vector (after ``nb`` free entries): damping 1e-4..0.5, gyroscopic 0..4, gains
    1e-5..1e3, frequencies free."""
    lo, hi = [-np.inf] * nb, [np.inf] * nb
    for kind, shared, channels, _ in layout:
        if not shared:
            lo.append(-np.inf)
            hi.append(np.inf)
            if kind == "forward_whirl":
                lo.append(0.0)
                hi.append(4.0)
        lo.append(np.log(1e-4))
        hi.append(np.log(0.5))
        lo += [np.log(1e-5)] * len(channels)
        hi += [np.log(MAX_GAIN)] * len(channels)
    return np.array(lo), np.array(hi)


def _with_whirls(modes, transmission):
    return tuple(replace(m, transmission=transmission) if m.kind in WHIRLS else m for m in modes)


def series_channel(name: str):
    """``(channel, branch)`` of a floor series' name: ``"rocking_moment+"`` is the rocking moment's forward
    branch, ``"rocking_moment-"`` its backward one, a bare channel's name the floor of each of its axes."""
    if name[-1] in "+-":
        return name[:-1], name[-1]
    return name, None


def fit_modes(speeds, freq, floors, weights, band, *, tones=(), modes=None, knots=None, spans=None) -> ModeFit:
    """Modes and floor from band-averaged floors and, where given, the harmonics' amplitudes.

    Parameters
    ----------
    speeds : ndarray (b,)
        Segment speeds. [rev/s]
    freq : ndarray (m,)
        Band centres. [Hz]
    floors : dict[str, ndarray (b, m)]
        Floor series [N^2/Hz or (N m)^2/Hz], NaN where a band is empty: for an axial channel its PSD, for a
        rotating channel the PSD of ``x_1 + i x_2`` at positive frequencies (``"<channel>+"``, what rotates
        forward) and at negative ones (``"<channel>-"``), each equal to one axis' PSD where the floor is
        isotropic (:func:`series_channel`). The channel's source baseline is one for both.
    weights : dict[str, ndarray (b, m)]
        ``1 / sigma`` of each band's ``10 log10`` value [1/dB], keyed like ``floors``.
    band : (float, float)
        [Hz]
    tones : list of (channel, order, amplitude (b,), sigma (b,))
        Harmonics' amplitudes per segment (forward circular for a rotating channel) and their per-quadrature
        standard errors; NaN amplitudes are left out.
    modes : tuple of WheelMode, optional
        Start values (a previous fit's); found from the floor when omitted.
    knots : ndarray, optional
        The baseline's breakpoints [Hz]; log-spaced over ``band`` when omitted.
    spans : ndarray (m,), optional
        Each band's width [Hz] as the data see it: the band's own, widened by the Welch window's (the spread of
        a Hann window's spectral kernel is that of a rectangle two lines wide, so the span is
        ``sqrt(width^2 + (2 df)^2)``). The model's PSD is then the mean over ``SUB_POINTS`` points across it, as
        the data are a mean (a sharp mode's peak is lower in a band's mean than at its centre, and a fit to the
        centre would widen it); the centre alone when omitted.
    """
    given = modes is not None
    series = list(floors)
    channels = list(dict.fromkeys(series_channel(name)[0] for name in series))
    mine = {c: [name for name in series if series_channel(name)[0] == c] for c in channels}
    # per channel, the floor of each axis (both branches' mean): what the modes are first found from
    per_axis = {c: np.mean([floors[name] for name in mine[c]], axis=0) for c in channels}
    per_weight = {c: np.sqrt(np.sum([weights[name] ** 2 for name in mine[c]], axis=0)) for c in channels}
    knots_f = np.geomspace(band[0], band[1], BASELINE_KNOTS) if knots is None else np.asarray(knots, float)
    nk = knots_f.size
    if modes is None:
        base = {c: initial_baseline(freq, per_axis[c], knots_f) for c in channels}
        excess = {c: 10 * np.log10(per_axis[c]) - 20 * baseline_at(knots_f, base[c], freq)[None, :] / np.log(10)
                  for c in channels}
        modes = tuple(find_modes(speeds, freq, excess, per_weight, channels))
    data = {name: 10 * np.log10(floors[name]) for name in series}
    ok = {name: np.isfinite(data[name]) for name in series}
    omega2 = (2 * np.pi * speeds) ** 2
    tone_rows = []
    for channel, order, amp, sd in tones:
        use = np.isfinite(amp) & (sd > 0) & (amp > TONE_SNR * sd)
        if np.sum(use) >= 2:
            corrected = np.sqrt(np.maximum(amp[use] ** 2 - 2 * sd[use] ** 2, 0.0))
            tone_rows.append((channel, order, use, corrected, sd[use]))
    # the baseline is linear in its knots' log values: solved for each trial of the modes (variable projection)
    unit = np.eye(nk)
    basis = 20 / np.log(10) * np.stack([baseline_at(knots_f, unit[k], freq) for k in range(nk)], axis=1)   # (m, nk)
    design = {c: np.concatenate([(np.broadcast_to(basis[None], (speeds.size,) + basis.shape)
                                  * weights[name][..., None])[ok[name]] for name in mine[c]]) for c in channels}
    # mild priors: the source's spectrum bends slowly, and is as flat as the data allow
    smooth = np.concatenate([SMOOTHNESS * np.diff(unit, 2, axis=0), FLATNESS * np.diff(unit, 1, axis=0)])
    # the baseline's least-squares solution is a fixed linear map of the target: made once
    solve_knots = {c: np.linalg.pinv(np.concatenate([design[c], smooth]))[:, :design[c].shape[0]] for c in channels}

    if spans is None:
        sub = np.broadcast_to(freq[None, :, None], (speeds.size, freq.size, 1))
    else:
        spread = np.asarray(spans, float)[:, None] * ((np.arange(SUB_POINTS) + 0.5) / SUB_POINTS - 0.5)
        points = np.maximum(freq[:, None] + spread, 0.5 * freq[:, None])
        sub = np.broadcast_to(points[None], (speeds.size, freq.size, SUB_POINTS))
    sub_speed = np.broadcast_to(speeds[:, None, None], sub.shape)

    # Each mode's term rho_m depends on the mode alone, not on the channel nor the gains: it is computed once
    # per trial of the mode, at the floor's points and at each harmonic's, and the channels' transmissibilities
    # are sums of it. A finite-difference Jacobian then recomputes only the modes a parameter moves.
    def terms_of(mode):
        return (mode.term(sub, sub_speed),
                [mode.term(order * speeds[use], speeds[use]) for _, order, use, _, _ in tone_rows])

    def gain_db_of(ms, terms, name):
        channel, branch = series_channel(name)
        total = np.ones(sub.shape, dtype=complex)
        plus = total.copy() if branch is None and channel in ROTATING_CHANNELS else None
        for m, (floor_term, _) in zip(ms, terms):
            g = m.gains.get(channel, 0.0)
            if not g:
                continue
            if branch is not None:
                if branch in m.acts:
                    total += g * floor_term
            elif plus is not None:                         # both branches' mean
                if "+" in m.acts:
                    total += g * floor_term
                if "-" in m.acts:
                    plus += g * floor_term
            else:
                total += g * floor_term
        power = np.abs(total) ** 2 if plus is None else 0.5 * (np.abs(total) ** 2 + np.abs(plus) ** 2)
        return 10 * np.log10(np.maximum(np.mean(power, axis=-1), 1e-300))

    def target_of(ms, terms, c):
        return np.concatenate([((data[name] - gain_db_of(ms, terms, name)) * weights[name])[ok[name]]
                               for name in mine[c]])

    def baseline(ms, terms):
        """Per channel the knots' log values and the weighted floor residuals for the modes ``ms``."""
        knots, out = [], []
        for c in channels:
            target = target_of(ms, terms, c)
            coef = solve_knots[c] @ target
            knots.append(coef)
            out.append(design[c] @ coef - target)
            out.append(smooth @ coef)
        return knots, out

    def tone_residuals(ms, terms, only=None):
        out = []
        for r, (channel, order, use, amp, sd) in enumerate(tone_rows):
            if only is not None and channel != only:
                continue
            total = np.ones(np.sum(use), dtype=complex)
            for m, (_, tone_terms) in zip(ms, terms):
                g = m.gains.get(channel, 0.0)
                if g and "+" in m.acts:
                    total += g * tone_terms[r]
            model = omega2[use] * np.abs(total)
            w = 1 / sd**2
            c = np.sum(w * amp * model) / np.sum(w * model * model)
            out.append((amp - c * model) / sd)
        return out

    def assemble(ms, terms):
        _, out = baseline(ms, terms)
        return np.concatenate(out + tone_residuals(ms, terms))

    def residual(x, layout):
        ms, _ = _unpack(x, layout)
        return assemble(ms, [terms_of(m) for m in ms])

    def jacobian(x, layout):
        ms, _ = _unpack(x, layout)
        terms = [terms_of(m) for m in ms]
        f0 = assemble(ms, terms)
        out = np.empty((f0.size, x.size))
        for p, moved in enumerate(_moved_by(layout)):
            step = 1e-6 * max(abs(x[p]), 1.0)
            xp = x.copy()
            xp[p] += step
            trial, _ = _unpack(xp, layout)
            trial_terms = [terms_of(trial[k]) if k in moved else terms[k] for k in range(len(trial))]
            out[:, p] = (assemble(trial, trial_terms) - f0) / step
        return out

    def channel_cost(ms, c):
        terms = [terms_of(m) for m in ms]
        target = target_of(ms, terms, c)
        coef = solve_knots[c] @ target
        parts = [design[c] @ coef - target, smooth @ coef] + tone_residuals(ms, terms, c)
        return sum(float(np.sum(v**2)) for v in parts)

    def grid_start(ms):
        """Each channel's gains from a grid, the modes' frequencies and damping held: the channels are then
        independent, and the grid steps over the notches a local search cannot cross."""
        ms = list(ms)
        terms = [terms_of(m) for m in ms]
        for c in channels:
            mine_modes = [k for k, m in enumerate(ms) if c in m.gains]
            if not mine_modes or len(mine_modes) > 3:
                continue
            best, best_cost = None, np.inf
            for values in itertools.product(GAIN_GRID, repeat=len(mine_modes)):
                trial = list(ms)
                for k, g in zip(mine_modes, values):
                    trial[k] = replace(trial[k], gains={**trial[k].gains, c: float(g)})
                target = target_of(trial, terms, c)
                coef = solve_knots[c] @ target
                parts = [design[c] @ coef - target, smooth @ coef] + tone_residuals(trial, terms, c)
                cost = sum(float(np.sum(v**2)) for v in parts)
                if cost < best_cost:
                    best, best_cost = values, cost
            for k, g in zip(mine_modes, best):
                ms[k] = replace(ms[k], gains={**ms[k].gains, c: float(g)})
        return tuple(ms)

    n_floor = sum(design[c].shape[0] + smooth.shape[0] for c in channels)

    def solve(modes):
        candidates = {}
        whirls = any(m.kind in WHIRLS for m in modes)
        for transmission in (("mount", "rotor") if whirls else ("mount",)):
            begin = _with_whirls(modes, transmission)
            for start in ((begin,) if given else (begin, grid_start(begin))):
                x0, layout = _pack(start)
                if x0.size == 0:
                    fun = residual(x0, layout)
                    trial = (float(np.sum(fun**2) / max(fun.size, 1)), x0, layout, np.zeros((fun.size, 0)), fun)
                else:
                    lo, hi = _bounds(layout, 0)
                    x0 = np.clip(x0, lo + 1e-9, hi - 1e-9)
                    sol = optimize.least_squares(residual, x0, jac=jacobian, args=(layout,), bounds=(lo, hi),
                                                 method="trf", x_scale="jac", tr_solver="lsmr", max_nfev=200)
                    dof = max(sol.fun.size - sol.x.size - nk * len(channels), 1)
                    trial = (float(np.sum(sol.fun**2) / dof), sol.x, layout, sol.jac, sol.fun)
                if transmission not in candidates or trial[0] < candidates[transmission][0]:
                    candidates[transmission] = trial
        best = min(candidates, key=lambda k: candidates[k][0])
        chi2, x, layout, jac, fun = candidates[best]
        try:
            cov = np.linalg.pinv(jac.T @ jac) * max(chi2, 1.0)
        except np.linalg.LinAlgError:
            cov = np.full((x.size, x.size), np.nan)
        return candidates, chi2, x, layout, jac, fun, cov

    candidates, chi2, x, layout, jac, fun, cov = solve(modes)
    # a mode that passes nothing the data can tell from noise, or no resonance, is dropped and the rest refitted
    fitted, _ = _unpack(x, layout)
    sigma = _mode_sigmas(x, cov, layout)
    weak = [k for k, (m, sd) in enumerate(zip(fitted, sigma))
            if m.damping > 2 * MAX_DAMPING or max((g / max(sd["gains"][c], 1e-300) for c, g in m.gains.items()),
                                                 default=0.0) < MIN_MODE_SIGMAS]
    weak = _whole_pairs(fitted, weak)
    # a whirl that is no resonance takes its pair with it: the two are one rocking mode
    for k, m in enumerate(fitted):
        if m.kind in WHIRLS and m.damping > 2 * MAX_DAMPING:
            partner = k + 1 if m.kind == "forward_whirl" else k - 1
            weak = sorted(set(weak) | {k, partner})
    # a pair that does not split over the measured speeds is a translation mode seen on both branches
    merged = []
    for k, (m, sd) in enumerate(zip(fitted, sigma)):
        if (m.kind == "forward_whirl" and k + 1 < len(fitted) and k not in weak
                and m.gyroscopic * float(np.max(speeds)) < 2 * MATCH * m.frequency):
            partner = fitted[k + 1]
            gains = {c: 0.5 * (m.gains.get(c, 0.0) + partner.gains.get(c, 0.0)) for c in {*m.gains, *partner.gains}}
            merged.append(WheelMode("radial", m.frequency, 0.5 * (m.damping + partner.damping), gains, 0.0, "mount"))
            weak = sorted(set(weak) | {k, k + 1})
    if weak:
        candidates, chi2, x, layout, jac, fun, cov = solve(
            tuple(m for k, m in enumerate(fitted) if k not in weak) + tuple(merged))
    fitted, _ = _unpack(x, layout)
    knots, _ = baseline(fitted, [terms_of(m) for m in fitted])
    sigma = _mode_sigmas(x, cov, layout)
    fitted = tuple(replace(m, gains={c: g for c, g in m.gains.items() if g >= MIN_GAIN}) for m in fitted)
    sigma = [dict(s, gains={c: v for c, v in s["gains"].items() if c in m.gains}) for m, s in zip(fitted, sigma)]
    keep = [k for k, m in enumerate(fitted) if m.gains]
    fitted, sigma = tuple(fitted[k] for k in keep), [sigma[k] for k in keep]
    floor = BroadbandFloor(knots_f, {c: np.exp(knots[n]) for n, c in enumerate(channels)})
    knot_sd = {c: _knot_sigma(design[c], smooth, max(chi2, 1.0)) for c in channels}
    parts = fun[:n_floor], fun[n_floor:]
    return ModeFit(fitted, floor, sigma, chi2, knot_sd, {k: v[0] for k, v in candidates.items()},
                   float(np.mean(parts[0] ** 2)) if parts[0].size else float("nan"),
                   float(np.mean(parts[1] ** 2)) if parts[1].size else float("nan"), x, layout, cov)


def _whole_pairs(modes, drop):
    """``drop`` with a whirl's partner added: the two whirls of a rocking mode go or stay together."""
    out = set(drop)
    for k in drop:
        if modes[k].kind == "forward_whirl" and k + 1 < len(modes) and modes[k + 1].kind == "backward_whirl":
            out.add(k + 1)
        if modes[k].kind == "backward_whirl" and k > 0 and modes[k - 1].kind == "forward_whirl":
            out.add(k - 1)
    # a whirl pair is dropped only when both are weak
    pairs = [k for k in out if modes[k].kind in WHIRLS]
    for k in pairs:
        partner = k + 1 if modes[k].kind == "forward_whirl" else k - 1
        if partner not in drop and k not in drop:
            out.discard(k)
    return sorted(k for k in out if modes[k].kind not in WHIRLS or (k in drop and (
        (k + 1 if modes[k].kind == "forward_whirl" else k - 1) in drop)))


def _knot_sigma(design, smooth, scale):
    """Relative standard errors of the baseline's ASD at its knots (the modes held), from its linear fit."""
    a = np.concatenate([design, smooth])
    cov = np.linalg.pinv(a.T @ a) * scale
    return np.sqrt(np.clip(np.diag(cov), 0, None))


def _mode_sigmas(x, cov, layout):
    """Standard errors of each mode's frequency [Hz], damping, gyroscopic ratio and gains, from the packed ``cov``."""
    sd = np.sqrt(np.clip(np.diag(cov), 0, None)) if cov.size else np.zeros(0)
    out, i, last = [], 0, None
    for kind, shared, channels, _ in layout:
        entry = {}
        if shared:
            entry.update({k: last[k] for k in ("frequency", "gyroscopic")})
        else:
            entry["frequency"] = float(np.exp(x[i]) * sd[i])
            i += 1
            entry["gyroscopic"] = 0.0
            if kind == "forward_whirl":
                entry["gyroscopic"] = float(sd[i])
                i += 1
        entry["damping"] = float(np.exp(x[i]) * sd[i])
        i += 1
        entry["gains"] = {c: float(np.exp(x[i + n]) * sd[i + n]) for n, c in enumerate(channels)}
        i += len(channels)
        out.append(entry)
        last = entry
    return out
