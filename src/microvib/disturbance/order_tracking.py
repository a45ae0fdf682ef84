"""Order tracking: each wheel harmonic's phasor against wheel speed, from a record and the wheel's angle.

A wheel's harmonic ``h`` is ``A(t) sin(h theta(t) + phi(t))`` with ``theta``
the wheel angle (:class:`~microvib.disturbance.wheel.SpeedProfile`). Its frequency
sweeps with the speed, so no fixed tone or FFT line holds it; order
tracking follows it in the angle instead. The record is cut into blocks of
one speed step each, and in each block every channel is fitted by linear
least squares with, for every order ``h``::

    [a + a' tau + a'' tau^2] sin(h theta) + [b + b' tau + b'' tau^2] cos(h theta)

plus Legendre polynomials of degree 0..2 in time (``tau`` is time from the
block's middle; the terms in ``tau`` and ``tau^2`` follow the amplitude
across the block, which is ``C Omega^2`` and so exactly quadratic in time
on a linear run-up; the polynomials take the slow content). Without the
``tau^2`` terms the phasor would be biased by about ``(dOmega/Omega)^2/12``
for a block spanning ``dOmega``. The fit is weighted by a Hann window over
the block, so content off the orders (the suspension's response, other
tones) leaks into them only through a Hann window's side lobes: a 3 Hz
sine beside a 20 Hz order in a 0.55 s block leaks 0.3 % of its amplitude,
against 8 % unweighted. The order's
phasor at the block's middle speed is ``P = a + i b``, so that the fitted
harmonic there is ``|P| sin(h theta + arg P)``, the convention of
:func:`microvib.disturbance.spectrum.extract_tones`. Because the angle is known, the fit
is exact in any block length: this is the least-squares form of angle-domain
(computed order) tracking, with no resampling.

Both the target and the measurement go through the same fit, so the
amplitude error of a harmonic at a speed is free of the estimator's own bias.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.polynomial import legendre

from .spectrum import has_target, same_kind_largest

#: Fewest revolutions of the lowest order in a block for its phasor to count (fewer: NaN).
MIN_CYCLES = 4
_POLY_DEGREE = 2


def _hann_weights(n):
    """Weights of the block's fit: a Hann window (kept off zero at the ends), so that content off the
    orders leaks into them as through a Hann window's side lobes, not a rectangle's."""
    return 0.5 - 0.5 * np.cos(2 * np.pi * (np.arange(n) + 0.5) / n)


@dataclass(frozen=True)
class OrderTrack:
    """Phasors of wheel orders against speed.

    Attributes
    ----------
    speed : ndarray (b,)
        Each block's middle speed. [rad/s]
    orders : ndarray (h,)
        Harmonic numbers.
    phasors : ndarray (b, h, k), complex
        NaN where a block holds fewer than :data:`MIN_CYCLES` revolutions of the lowest order.
    """

    speed: np.ndarray
    orders: np.ndarray
    phasors: np.ndarray


def track_orders(time, signal, angle, speed, orders, *, speed_step: float) -> OrderTrack:
    """Phasors of ``orders`` in ``signal`` block by block of ``speed_step`` [rad/s].

    Parameters
    ----------
    time : ndarray (n,)
        [s]
    signal : ndarray (n, k)
    angle, speed : ndarray (n,)
        The wheel's angle [rad] and speed [rad/s] at ``time``.
    orders : array_like (h,)
        Harmonic numbers to track.
    speed_step : float
        Width of a block in speed [rad/s]; the blocks cover the speeds of the record.
    """
    time, angle, speed = (np.asarray(a, dtype=float) for a in (time, angle, speed))
    signal = np.asarray(signal, dtype=float)
    orders = np.atleast_1d(np.asarray(orders, dtype=float))
    if not speed_step > 0:
        raise ValueError(f"the speed step must be > 0, got {speed_step!r}")
    if orders.size == 0:
        raise ValueError("no orders to track")
    edges = np.arange(speed.min(), speed.max() + speed_step, speed_step)
    if edges.size < 2:
        edges = np.array([speed.min(), speed.min() + speed_step])
    which = np.clip(np.searchsorted(edges, speed, side="right") - 1, 0, edges.size - 2)
    blocks = [np.nonzero(which == b)[0] for b in range(edges.size - 1)]
    blocks = [b for b in blocks if b.size]
    speeds = np.empty(len(blocks))
    phasors = np.full((len(blocks), orders.size, signal.shape[1]), np.nan + 0j)
    lowest = np.min(np.abs(orders))
    for j, rows in enumerate(blocks):
        t, th = time[rows], angle[rows]
        middle = rows[rows.size // 2]
        speeds[j] = speed[middle]
        cycles = lowest * abs(th[-1] - th[0]) / (2 * np.pi)
        n_columns = 6 * orders.size + _POLY_DEGREE + 1
        if cycles < MIN_CYCLES or rows.size < 2 * n_columns:
            continue
        span = t[-1] - t[0]
        tau = ((t - time[middle]) / span)[:, None]          # scaled: the columns stay of one size
        arg = orders[None, :] * th[:, None]
        s, c = np.sin(arg), np.cos(arg)
        poly = legendre.legvander(2 * (t - t[0]) / span - 1, _POLY_DEGREE)
        design = np.concatenate([s, c, s * tau, c * tau, s * tau**2, c * tau**2, poly], axis=1)
        weight = np.sqrt(_hann_weights(rows.size))[:, None]
        coef, *_ = np.linalg.lstsq(weight * design, weight * signal[rows], rcond=None)
        k = orders.size
        phasors[j] = coef[:k] + 1j * coef[k:2 * k]
    return OrderTrack(speeds, orders, phasors)


@dataclass(frozen=True)
class OrderComparison:
    """Each wheel order's achieved phasor against its target's, speed by speed (order tracking).

    ``target`` and ``achieved`` are :class:`OrderTrack` phasors (b, h, 6) from the same blocks.
    """

    speed: np.ndarray       #: (b,) [rad/s]
    orders: np.ndarray      #: (h,)
    target: np.ndarray      #: (b, h, 6) complex
    achieved: np.ndarray    #: (b, h, 6) complex

    def _has_target(self):
        """Where the target has the order on that channel: above :data:`~microvib.disturbance.spectrum.NO_TARGET` of the
        largest of the same kind (forces against forces, moments against moments) at that speed."""
        ta = np.nan_to_num(np.abs(self.target))         # a block too short to fit counts as no target
        return has_target(ta) & np.isfinite(self.achieved), same_kind_largest(ta)

    @property
    def amplitude_error_pct(self) -> np.ndarray:
        """(b, h, 6): ``(|achieved| - |target|) / |target|`` in %, NaN where the target has no such order."""
        has, _ = self._has_target()
        ta = np.abs(self.target)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(has, 100 * (np.abs(self.achieved) - ta) / ta, np.nan)

    @property
    def phase_error_deg(self) -> np.ndarray:
        """(b, h, 6): achieved minus target phase in degrees, NaN where the target has no such order."""
        has, _ = self._has_target()
        return np.where(has, np.angle(self.achieved * np.conj(self.target), deg=True), np.nan)

    @property
    def leakage_pct(self) -> np.ndarray:
        """(b, h, 6): achieved amplitude where the target has none, in % of the largest target of the same kind."""
        has, largest = self._has_target()
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(~has & (largest > 0) & np.isfinite(self.achieved),
                            100 * np.abs(self.achieved) / largest, np.nan)

    def summary(self, channels) -> dict:
        amp, phase, leak = self.amplitude_error_pct, self.phase_error_deg, self.leakage_pct
        rpm = self.speed * 60 / (2 * np.pi)
        out = []
        for j, h in enumerate(self.orders):
            per_channel = {}
            for c, name in enumerate(channels):
                a = amp[:, j, c]
                if not np.any(np.isfinite(a)):
                    continue
                worst = int(np.nanargmax(np.abs(a)))
                per_channel[name] = {
                    "amplitude_error_pct": [None if not np.isfinite(v) else float(v) for v in a],
                    "phase_error_deg": [None if not np.isfinite(v) else float(v) for v in phase[:, j, c]],
                    "max_abs_amplitude_error_pct": float(abs(a[worst])), "at_speed_rpm": float(rpm[worst]),
                    "max_abs_phase_error_deg": float(np.nanmax(np.abs(phase[:, j, c])))}
            finite_leak = leak[:, j][np.isfinite(leak[:, j])]
            out.append({"order": float(h), "channels": per_channel,
                        "max_leakage_pct": float(finite_leak.max()) if finite_leak.size else None})
        finite = amp[np.isfinite(amp)]
        return {"speed_rpm": rpm.tolist(), "orders": out,
                "max_abs_amplitude_error_pct": float(np.abs(finite).max()) if finite.size else None,
                "max_abs_phase_error_deg": (float(np.nanmax(np.abs(phase))) if np.any(np.isfinite(phase))
                                            else None)}

    def table(self, channels) -> str:
        """Per order: each block's speed and, per channel with a target, the amplitude error % and phase error."""
        amp, phase = self.amplitude_error_pct, self.phase_error_deg
        rpm = self.speed * 60 / (2 * np.pi)
        lines = []
        for j, h in enumerate(self.orders):
            shown = [c for c in range(len(channels)) if np.any(np.isfinite(amp[:, j, c]))]
            lines.append(f"order {h:g}: amplitude error % / phase error deg against speed")
            lines.append(f"{'rpm':>8}" + "".join(f"{channels[c]:>20}" for c in shown))
            for b in range(rpm.size):
                cells = "".join(f"{'-':>20}" if not np.isfinite(amp[b, j, c])
                                else f"{amp[b, j, c]:>11.4f} /{phase[b, j, c]:>7.3f}" for c in shown)
                lines.append(f"{rpm[b]:>8.0f}" + cells)
        if not np.all(np.isfinite(self.target)):
            lines.append(f"-: fewer than {MIN_CYCLES} revolutions of the lowest order in the block (a larger "
                         "speed step fits it)")
        s = self.summary(channels)
        if s["max_abs_amplitude_error_pct"] is not None:
            lines.append(f"max |amplitude error| {s['max_abs_amplitude_error_pct']:.3g} %, max |phase error| "
                         f"{s['max_abs_phase_error_deg']:.3g} deg over {rpm.size} speeds "
                         f"({rpm.min():.0f}-{rpm.max():.0f} rpm)")
        return "\n".join(lines)


def compare_orders(time, reference, measured, angle, speed, orders, *, speed_step: float) -> OrderComparison:
    """Track ``orders`` in the reference and the measurement (n, 6) through the same blocks and compare them."""
    target = track_orders(time, reference, angle, speed, orders, speed_step=speed_step)
    achieved = track_orders(time, measured, angle, speed, orders, speed_step=speed_step)
    return OrderComparison(target.speed, target.orders, target.phasors, achieved.phasors)


def compare_run_up(wheel, time, reference, measured, *, ramp: float, speed_step: float) -> OrderComparison:
    """A wheel run-up's orders (:attr:`~microvib.disturbance.wheel.WheelModel.harmonic_orders`) in ``reference`` and
    ``measured`` (n, 6) at ``time``, over the steady part (``ramp`` [s] left out at each end), blocks of
    ``speed_step`` [rad/s]. Raises ValueError for a wheel without harmonics."""
    orders = wheel.harmonic_orders
    if not orders:
        raise ValueError("the wheel has no harmonics with a non-zero coefficient")
    time = np.asarray(time, dtype=float)
    steady = (time >= time[0] + ramp) & (time <= time[-1] - ramp)
    t = time[steady]
    return compare_orders(t, np.asarray(reference)[steady], np.asarray(measured)[steady], wheel.speed.angle(t),
                          wheel.speed.speed(t), orders, speed_step=speed_step)
