"""The measuring chain of a test rig: what a wrench becomes on its way to the acquisition's files.

A real measurement is not the wrench on the mount. Between the two stand,
in this order:

1. a mount resonance between the machine and the transducer (optional): the
   structure the simulator stands on, a second-order transmission
   ``H_m(s) = wm^2 / (s^2 + 2 zeta_m wm s + wm^2)`` on every axis of the
   wrench alike;
2. the transducer: the wrench itself (``kind = "ideal"``: six channels) or a
   four-sensor force plate's eight channels (:mod:`microvib.machine.plate`);
3. each channel's own dynamics, a second-order response with unit gain at DC
   (a piezoelectric sensor's mounted resonance), ``H_s(s) = wn^2 / (s^2 + 2
   zeta wn s + wn^2)``, or flat;
4. sensitivity errors (gain ``1 + e`` per channel) and cross talk (a matrix
   ``C`` with unit diagonal: channel ``i`` reads ``sum_j C_ij x_j``);
5. an analog anti-alias filter (Butterworth, ``anti_alias_order`` poles at
   ``anti_alias_hz``);
6. the ADC: samples of the continuous signal, white noise of one-sided power
   spectral density ``noise_density^2`` per channel (so the sampled variance
   is ``noise_density^2 fs / 2``), from a seeded generator;
7. the latency from DAC to ADC, rounded to whole samples (the delay applied
   is reported).

Steps 1, 3 and 5 are continuous filters, as in hardware: a sensor responds to
the continuous wrench, not to samples of it. The mount and anti-alias
filters are common to all channels, so they commute with the plate's and the
cross talk's matrices, and each channel's analog path is one continuous
system ``H_m H_s H_aa`` followed by the gains. :class:`ContinuousFilter`
integrates it exactly for an input that is linear between samples and may
jump at them (a held drive makes the inertial wrench jump at every DAC
update), :class:`microvib.mechanics.lti.DiscreteLTI`. :meth:`MeasurementChain.analog_response`
is the continuous response ``H(i 2 pi f)``; the rig runs the filters at its
fine rate, where the linear interpolation of the wrench between fine
samples costs ``(pi f / f_fine)^2 / 3`` (8e-5 at 610 Hz and 80 kHz).

:class:`MeasurementChain` applies all of it block by block with its filter
states carried across blocks, so a long run measured in pieces is the run
measured whole. The drive's hold belongs to the drive
(:mod:`microvib.machine.drive_path`), not to the measurement.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from ..errors import ModelError
from ..mechanics.lti import DiscreteLTI

#: The highest frequency a resonance or filter of the chain may have [Hz] (1 MHz: beyond any force sensor).
MAX_FILTER_HZ = 1e6


def _second_order(wn: float, zeta: float):
    """``wn^2 / (s^2 + 2 zeta wn s + wn^2)`` as a state space scaled by ``wn`` (entries of order ``wn``)."""
    A = np.array([[0.0, wn], [-wn, -2 * zeta * wn]])
    return A, np.array([0.0, wn]), np.array([1.0, 0.0])


def _first_order(wc: float):
    return np.array([[-wc]]), np.array([wc]), np.array([1.0])


def _butterworth_sections(cutoff_hz: float, order: int) -> list:
    """The analog Butterworth low-pass as unit-DC-gain sections (second order, and one first order if odd)."""
    wc = 2 * np.pi * cutoff_hz
    sections = []
    for k in range(order // 2):
        angle = np.pi * (2 * k + 1) / (2 * order)          # poles at wc e^{i (pi/2 + angle)}
        sections.append(_second_order(wc, np.sin(angle)))
    if order % 2:
        sections.append(_first_order(wc))
    return sections


def _cascade(sections) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The series connection of strictly proper SISO sections ``(A, B, C)``: one ``(A, B, C)``."""
    n = sum(s[0].shape[0] for s in sections)
    A, B, C = np.zeros((n, n)), np.zeros(n), np.zeros(n)
    start, previous = 0, None
    for a, b, c in sections:
        k = a.shape[0]
        block = slice(start, start + k)
        A[block, block] = a
        if previous is None:
            B[block] = b
        else:                          # fed by the previous section's output
            A[block, previous[0]] = np.outer(b, previous[1])
        previous = (block, c)
        start += k
    C[previous[0]] = previous[1]
    return A, B, C


class ContinuousFilter:
    """Continuous strictly proper SISO filters, one per channel, integrated exactly between samples.

    Parameters
    ----------
    sections : list (one per channel) of lists of (A, B, C)
        Each channel's filter as a series of sections; an empty list is a flat channel: the output is the
        input's value at the sample, just before any jump there (an ADC that shares the DAC's clock samples
        before the DAC's output has moved).
    step : float
        The sample interval [s].

    Notes
    -----
    The input is taken as linear between samples, from its value just after
    sample ``k`` to its value just before sample ``k + 1``
    (:class:`~microvib.mechanics.lti.DiscreteLTI`).
    """

    def __init__(self, sections, step: float):
        self.step = float(step)
        self.channels = []
        for per_channel in sections:
            if not per_channel:
                self.channels.append(None)
                continue
            A, B, C = _cascade(per_channel)
            self.channels.append(DiscreteLTI(A, B[:, None], C[None, :], step=step))

    def start(self) -> "ContinuousFilterRun":
        return ContinuousFilterRun(self)


class ContinuousFilterRun:
    """A :class:`ContinuousFilter` applied block by block from rest, its states carried."""

    def __init__(self, filt: ContinuousFilter):
        self.filter = filt
        self._runs = [None if c is None else c.start() for c in filt.channels]

    def run(self, after: np.ndarray, before: np.ndarray | None = None) -> np.ndarray:
        """The output at each sample (m, channels) for inputs ``after`` (just after each sample) and ``before``
        (just before it; None: the same, a continuous input). The first sample of the first block follows rest."""
        after = np.asarray(after, dtype=float)
        before = after if before is None else np.asarray(before, dtype=float)
        out = np.empty_like(after)
        for c, run in enumerate(self._runs):
            if run is None:
                out[:, c] = before[:, c]
            else:
                out[:, c] = run.run(after[:, c:c + 1], before[:, c:c + 1])[:, 0]
        return out


@dataclass(frozen=True)
class MeasurementChain:
    """Mount, sensor dynamics, gains, cross talk, anti-alias filter, noise and latency of ``channels`` channels.

    Attributes
    ----------
    channels : int
        6 (the wrench) or 8 (a force plate's channels).
    sample_rate : float
        The rate the chain is run at [Hz]: the ADC's, or a finer one for the analog part (the rig's).
    sensitivity_error : ndarray (k,)
        Relative gain error per channel (0.01: reads 1 % high).
    cross_talk : ndarray (k, k)
        Unit diagonal; off-diagonal ``C_ij``: channel ``i`` picks up ``C_ij`` of channel ``j``.
    natural_frequency, damping_ratio : ndarray (k,) or None
        Second-order sensor dynamics [Hz], [-]; None: flat.
    mount_frequency, mount_damping_ratio : float or None
        The mount's resonance between machine and transducer [Hz], [-]; None: a rigid mount.
    noise_density : ndarray (k,)
        White noise at the ADC, one-sided amplitude density. [N/sqrt(Hz) or N m/sqrt(Hz)]
    anti_alias_hz : float or None
        Butterworth cut-off [Hz]; None: no filter.
    anti_alias_order : int
    latency : float
        DAC to ADC delay [s], applied rounded to whole samples (:attr:`latency_samples`).
    seed : int

    The filters are continuous, so nothing ties their frequencies to the
    sample rate: a sensor resonance above the ADC's Nyquist frequency is
    what an anti-alias filter is for.
    """

    channels: int
    sample_rate: float
    sensitivity_error: np.ndarray = None                 # type: ignore[assignment]
    cross_talk: np.ndarray = None                        # type: ignore[assignment]
    natural_frequency: np.ndarray | None = None
    damping_ratio: np.ndarray | None = None
    noise_density: np.ndarray = None                     # type: ignore[assignment]
    anti_alias_hz: float | None = None
    anti_alias_order: int = 4
    latency: float = 0.0
    seed: int = 0
    mount_frequency: float | None = None
    mount_damping_ratio: float | None = None

    def __post_init__(self):
        k = self.channels
        if k not in (6, 8):
            raise ModelError("measurement.kind", f"a chain has 6 (wrench) or 8 (plate) channels, got {k}")
        if not (np.isfinite(self.sample_rate) and self.sample_rate > 0):
            raise ModelError("measurement.sample_rate", f"must be positive, got {self.sample_rate!r}")

        def per_channel(name, value, default):
            arr = np.full(k, default, dtype=float) if value is None else np.broadcast_to(
                np.asarray(value, dtype=float), (k,)).copy()
            if not np.all(np.isfinite(arr)):
                raise ModelError(f"measurement.{name}", "must be finite")
            object.__setattr__(self, name, arr)
            return arr
        per_channel("sensitivity_error", self.sensitivity_error, 0.0)
        if np.any(np.abs(self.sensitivity_error) >= 0.5):
            raise ModelError("measurement.sensitivity", "a sensitivity error must lie within +-50 %")
        noise = per_channel("noise_density", self.noise_density, 0.0)
        if np.any(noise < 0):
            raise ModelError("measurement.noise_density", "must not be negative")
        C = np.eye(k) if self.cross_talk is None else np.asarray(self.cross_talk, dtype=float)
        if C.shape != (k, k) or not np.all(np.isfinite(C)) or not np.allclose(np.diag(C), 1.0):
            raise ModelError("measurement.cross_talk", f"must be a {k}x{k} matrix of finite numbers with unit diagonal")
        object.__setattr__(self, "cross_talk", C)
        if self.natural_frequency is not None:
            fn = per_channel("natural_frequency", self.natural_frequency, 0.0)
            zeta = per_channel("damping_ratio", self.damping_ratio, 0.05)
            if np.any(fn <= 0) or np.any(fn > MAX_FILTER_HZ):
                raise ModelError("measurement.natural_frequency", f"must lie in (0, {MAX_FILTER_HZ:g}] Hz, got "
                                                                  f"{self.natural_frequency.tolist()}")
            if np.any(zeta <= 0) or np.any(zeta > 10):
                raise ModelError("measurement.damping_ratio", f"must lie in (0, 10], got {zeta.tolist()}")
        if self.mount_frequency is not None:
            fm = float(self.mount_frequency)
            zm = 0.05 if self.mount_damping_ratio is None else float(self.mount_damping_ratio)
            if not (np.isfinite(fm) and 0 < fm <= MAX_FILTER_HZ):
                raise ModelError("measurement.mount_frequency", f"must lie in (0, {MAX_FILTER_HZ:g}] Hz, got "
                                                                f"{self.mount_frequency!r}")
            if not (np.isfinite(zm) and 0 < zm <= 10):
                raise ModelError("measurement.mount_damping_ratio", f"must lie in (0, 10], got {zm!r}")
            object.__setattr__(self, "mount_frequency", fm)
            object.__setattr__(self, "mount_damping_ratio", zm)
        elif self.mount_damping_ratio is not None:
            raise ModelError("measurement.mount_damping_ratio", "goes with a mount_frequency")
        if self.anti_alias_hz is not None and not 0 < self.anti_alias_hz <= MAX_FILTER_HZ:
            raise ModelError("measurement.anti_alias_hz",
                             f"must lie in (0, {MAX_FILTER_HZ:g}] Hz, got {self.anti_alias_hz!r}")
        if not (isinstance(self.anti_alias_order, (int, np.integer)) and 1 <= self.anti_alias_order <= 12):
            raise ModelError("measurement.anti_alias_order", f"must be a whole number in [1, 12], got "
                                                             f"{self.anti_alias_order!r}")
        if not (np.isfinite(self.latency) and 0 <= self.latency <= 1.0):
            raise ModelError("measurement.latency", f"must lie in [0, 1] s, got {self.latency!r}")

    @property
    def latency_samples(self) -> int:
        """The latency applied, in whole samples."""
        return int(round(self.latency * self.sample_rate))

    @property
    def has_filters(self) -> bool:
        return (self.natural_frequency is not None or self.anti_alias_hz is not None
                or self.mount_frequency is not None)

    def _sections(self, channel: int) -> list:
        """The continuous sections of one channel's analog path: mount, sensor, anti-alias filter."""
        sections = []
        if self.mount_frequency is not None:
            sections.append(_second_order(2 * np.pi * self.mount_frequency, self.mount_damping_ratio))
        if self.natural_frequency is not None:
            sections.append(_second_order(2 * np.pi * self.natural_frequency[channel], self.damping_ratio[channel]))
        if self.anti_alias_hz is not None:
            sections += _butterworth_sections(self.anti_alias_hz, int(self.anti_alias_order))
        return sections

    def analog_response(self, frequencies) -> np.ndarray:
        """Complex response (f, channels) of the continuous analog filters, mount, sensor and anti-alias filter,
        ``H(i 2 pi f)`` (no gains, no delay)."""
        f = np.atleast_1d(np.asarray(frequencies, dtype=float))
        s = 2j * np.pi * f
        common = self.mount_response(f)
        if self.anti_alias_hz is not None:
            wc, order = 2 * np.pi * self.anti_alias_hz, int(self.anti_alias_order)
            for k in range(order // 2):
                zeta = np.sin(np.pi * (2 * k + 1) / (2 * order))
                common = common * wc**2 / (s**2 + 2 * zeta * wc * s + wc**2)
            if order % 2:
                common = common * wc / (s + wc)
        out = np.repeat(common[:, None], self.channels, axis=1)
        if self.natural_frequency is not None:
            pairs = np.stack([self.natural_frequency, self.damping_ratio], axis=1)
            for fn, zeta in np.unique(pairs, axis=0):        # alike sensors: one response
                wn = 2 * np.pi * fn
                sensor = wn**2 / (s**2 + 2 * zeta * wn * s + wn**2)
                same = np.all(pairs == (fn, zeta), axis=1)
                out[:, same] *= sensor[:, None]
        return out

    def mount_response(self, frequencies) -> np.ndarray:
        """The mount's transmission (f,) at ``frequencies`` [Hz]: 1 for a rigid mount."""
        f = np.atleast_1d(np.asarray(frequencies, dtype=float))
        if self.mount_frequency is None:
            return np.ones(f.size, dtype=complex)
        wm, s = 2 * np.pi * self.mount_frequency, 2j * np.pi * f
        return wm**2 / (s**2 + 2 * self.mount_damping_ratio * wm * s + wm**2)

    def start(self) -> "MeasurementRun":
        """A run of the chain from rest: noise from ``seed``, filters at zero, the latency's delay line empty."""
        return MeasurementRun(self)


class MeasurementRun:
    """The chain applied to one run, block by block (:meth:`measure`), its states carried across blocks."""

    def __init__(self, chain: MeasurementChain):
        self.chain = chain
        self._rng = np.random.default_rng(chain.seed)
        step = 1.0 / chain.sample_rate
        self._filters = ContinuousFilter([chain._sections(c) for c in range(chain.channels)], step).start() \
            if chain.has_filters else None
        self._delay = np.zeros((chain.latency_samples, chain.channels))

    def measure(self, values: np.ndarray, before: np.ndarray | None = None) -> np.ndarray:
        """The measured channels (m, channels) of the transducer's true channels at the chain's samples.

        ``values`` (m, channels) are the true channels just after each sample, ``before`` (m, channels) just
        before it, where the signal jumps there (None: it does not); between samples the signal is taken
        as linear.
        """
        chain = self.chain
        x = np.array(values, dtype=float, copy=True)
        if x.ndim != 2 or x.shape[1] != chain.channels:
            raise ValueError(f"values must have shape (m, {chain.channels}), got {x.shape}")
        if self._filters is not None:                                           # 1, 3, 5: the analog filters
            x = self._filters.run(x, before)
        elif before is not None:            # flat: the value at the sample, before a jump there (ContinuousFilter)
            x = np.array(before, dtype=float, copy=True)
        x = (x * (1.0 + chain.sensitivity_error)) @ chain.cross_talk.T          # 4. gains and cross talk
        sigma = chain.noise_density * np.sqrt(0.5 * chain.sample_rate)          # 6. white noise at the ADC
        if np.any(sigma > 0):
            x += self._rng.standard_normal(x.shape) * sigma
        if self._delay.shape[0]:                                                # 7. latency
            joined = np.concatenate([self._delay, x])
            x, self._delay = joined[: x.shape[0]], joined[x.shape[0]:]
        return x
