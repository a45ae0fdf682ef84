"""A random play watched block by block: peaks, each block's in-band RMS, the running estimate's lines.

:class:`Monitor` is what :class:`~microvib.loop.random_control.RandomControl` watches a play with (its module
docstring, 3). Each judges what the play should measure: the target at the play's level plus the
measurement's noise on the controlled axes (the noise the excitation showed); an uncontrolled axis (its
target under the noise) is not watched.
"""

from __future__ import annotations

import time as _time

import numpy as np

from ..disturbance.cross_spectra import RunningWelch, chi2_band_db
from ..disturbance.spectral_target import CHANNELS

#: A line of the running estimate aborts only beyond the abort band by more than the averaging allows at this
#: probability over all its lines and axes (pure noise aborts a play this rarely).
LINE_ABORT_FALSE_RATE = 1e-3
#: The running estimate's degrees of freedom before its lines are watched.
LINE_ABORT_DOF = 16.0


class Monitor:
    """Watches a play block by block: peaks, each block's in-band RMS, the running estimate's lines."""

    def __init__(self, control, level_db: float, steady: tuple):
        self.c, s = control, control.settings
        factor = 10 ** (level_db / 10)
        self.active = control.controlled.copy()
        # what a play should measure: the target at its level and the measurement's noise (the excitation's
        # unexplained part), on the target's lines; its peaks, the target's and the noise over the whole record
        noise = control.noise_frame * self.active
        self.target = control.target_frame * factor
        self.target[:, np.arange(6), np.arange(6)] += noise * control.inside[:, None]
        self.target[:, ~self.active, :] = 0.0                               # an uncontrolled axis is not judged
        self.target[:, :, ~self.active] = 0.0
        self.rms = np.sqrt(np.real(np.einsum("fii->i", self.target)) * control.resolution)
        self.expected_rms = np.sqrt(np.real(np.einsum("fii->i", control.target_frame * factor)) * control.resolution
                                    + np.sum(noise, axis=0) * control.resolution)
        self.noise_rms = np.sqrt(np.sum(noise, axis=0) * control.resolution)
        self.peak_limit = s.peak_abort * s.crest * self.expected_rms
        self.steady = steady
        self.watch_lines = level_db >= s.line_aborts_from_db
        self.welch = RunningWelch(6, control.fs, resolution=control.resolution, window=s.window, overlap=s.overlap)
        self.warnings = []
        self.seconds = 0.0
        # a block's in-band power scatters as chi-square with 2 B T degrees of freedom, B the target's effective
        # bandwidth (sum S)^2 / sum S^2 df: a sparse target's blocks scatter far more than a broad one's
        asd = np.real(np.einsum("fii->fi", self.target))
        with np.errstate(divide="ignore", invalid="ignore"):
            bandwidth = np.nan_to_num(asd.sum(axis=0) ** 2 / (asd ** 2).sum(axis=0)) * control.resolution
        blocks = max(1, int(s.play_duration * control.resolution * 2))
        self.block_dof = np.maximum(2 * bandwidth * 0.5 / control.resolution, 2.0)
        self.block_band = np.array([chi2_band_db(v, 1 - LINE_ABORT_FALSE_RATE / blocks) for v in self.block_dof])
        lines = int(np.count_nonzero(control.inside)) * int(np.count_nonzero(self.active))
        self.per_line = 1 - LINE_ABORT_FALSE_RATE / max(lines, 1)

    def block(self, t, y) -> str | None:
        started = _time.perf_counter()
        try:
            return self._block(t, y)
        finally:
            self.seconds += _time.perf_counter() - started

    def _block(self, t, y) -> str | None:
        s, c = self.c.settings, self.c
        over = np.abs(y[:, self.active]).max(axis=0) > self.peak_limit[self.active]
        if np.any(over):
            i = np.flatnonzero(self.active)[int(np.argmax(over))]
            k = int(np.argmax(np.abs(y[:, i])))
            unit = "N" if i < 3 else "N m"
            return (f"peak abort: {CHANNELS[i]} reached {abs(y[k, i]):.3g} {unit} at {t[k]:.3f} s, beyond its "
                    f"threshold {self.peak_limit[i]:.3g} {unit} ({s.peak_abort:g} x {s.crest:g} x the RMS it should "
                    f"measure, {self.expected_rms[i]:.3g} {unit}: the target's and the measurement's noise, "
                    f"{self.noise_rms[i]:.3g} {unit})")
        inside = (t >= self.steady[0]) & (t <= self.steady[1])
        if np.count_nonzero(inside) < 8:
            return None
        part = y[inside]
        self.welch.add(part)
        spectrum = np.fft.rfft(part - part.mean(axis=0), axis=0)
        f = np.fft.rfftfreq(part.shape[0], 1 / c.fs)
        band = (f >= c.band[0]) & (f <= c.band[1])
        power = 2 * np.sum(np.abs(spectrum[band]) ** 2, axis=0) / part.shape[0] ** 2
        with np.errstate(divide="ignore"):
            level = 10 * np.log10(np.maximum(power, 1e-300) / np.where(self.active, self.rms ** 2, 1.0))
        beyond = np.maximum(level - self.block_band[:, 1], self.block_band[:, 0] - level)    # past the scatter
        worst = int(np.argmax(np.where(self.active, beyond, -np.inf)))
        if beyond[worst] > s.abort_db:
            return (f"RMS abort: {CHANNELS[worst]}'s in-band RMS over the block at {t[0]:.2f}-{t[-1]:.2f} s is "
                    f"{level[worst]:+.1f} dB from its target (abort at +-{s.abort_db:g} dB beyond a block's own "
                    f"scatter, {self.block_band[worst, 0]:+.1f}/{self.block_band[worst, 1]:+.1f} dB)")
        if beyond[worst] > s.warning_db:
            self.warnings.append(f"{CHANNELS[worst]}'s in-band RMS {level[worst]:+.1f} dB at {t[0]:.2f} s")
        if self.watch_lines and self.welch.segments and self.welch.estimate().dof >= LINE_ABORT_DOF:
            return self._lines()
        return None

    def _lines(self) -> str | None:
        estimate = self.welch.estimate()
        low, high = chi2_band_db(estimate.dof, 2 * self.per_line - 1)
        m = np.real(np.einsum("fii->fi", estimate.cpsd[self.c.inside]))
        t = np.real(np.einsum("fii->fi", self.target[self.c.inside]))
        with np.errstate(divide="ignore", invalid="ignore"):
            e = np.where(t > 0, 10 * np.log10(np.maximum(m, 1e-300) / np.where(t > 0, t, 1)), 0.0)
        s = self.c.settings
        beyond = (e > s.abort_db + high) | (e < -s.abort_db + low)
        if np.any(beyond):
            k, i = np.argwhere(beyond)[0]
            f = self.c.frame[self.c.inside][k]
            return (f"line abort: {CHANNELS[i]} at {f:g} Hz is {e[k, i]:+.1f} dB from its target in the running "
                    f"estimate ({estimate.dof:.0f} dof; abort at +-{s.abort_db:g} dB beyond the averaging's "
                    f"{low:+.1f}/{high:+.1f} dB)")
        return None
