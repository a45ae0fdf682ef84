"""A tone or series play as it streams: each measured block's peaks against what the play should measure.

On a streaming player (:mod:`.streaming`) the loop watches a tone or series play block by block, as it
watches a random one, with :class:`PeakWatch`: a channel whose measured peak passes

    PEAK_ABORT x (the target's peak over the play) + NOISE_PEAKS x (the measurement's noise RMS)

aborts the play, and the drive ramps down from the next block. The first play is the model's plan, a few per
cent off at worst; a machine that suddenly gives twice or more (an amplifier's gain stepping, a loose mount
resonating) is not what the loop planned for. Channels whose target's peak is under
:data:`WATCHED_ABOVE` noise RMS (nothing asked of them) are not watched: what they measure is the others'
leakage and noise. The noise is the excitation's (:func:`measurement_noise`).
"""

from __future__ import annotations

import numpy as np

from ..disturbance.targets import CHANNELS
from ..errors import MicrovibError
from .streaming import play_watched

#: A channel's measured peak beyond this many times its target's peak (plus the noise's) aborts a play.
PEAK_ABORT = 2.0
#: The noise's share of the abort threshold, in its RMS.
NOISE_PEAKS = 6.0
#: A channel is watched where its target's peak exceeds this many noise RMS.
WATCHED_ABOVE = 10.0
#: The blocks a tone or series play is streamed in [s], and its ramp down on an abort [s].
BLOCK_S, SHUTDOWN_S = 0.1, 0.25


def measurement_noise(excitation):
    """Each channel's noise density [unit/sqrt(Hz)] (6,) as the excitation shows it, read off the lines where
    its drive has nothing (:func:`~microvib.loop.records.quiet_noise_density`); None where the excitation has
    too few quiet lines to say."""
    from .records import quiet_noise_density
    density = quiet_noise_density(excitation.time, excitation.drive, excitation.measured)
    return density if np.all(np.isfinite(density)) else None


class PeakWatch:
    """The abort of a tone or series play (the module docstring); ``reference`` (n, 6) the wrench the play
    should measure, ``noise_rms`` (6,) the noise's RMS over the record's band."""

    def __init__(self, reference, noise_rms):
        peak = np.max(np.abs(np.asarray(reference, dtype=float)), axis=0)
        noise = np.zeros(6) if noise_rms is None else np.asarray(noise_rms, dtype=float)
        self.watched = (peak > 0) & (peak > WATCHED_ABOVE * noise)
        self.peak, self.noise = peak, noise
        self.limit = PEAK_ABORT * peak + NOISE_PEAKS * noise

    def __call__(self, t, y) -> str | None:
        over = self.watched & (np.max(np.abs(y), axis=0) > self.limit)
        if not np.any(over):
            return None
        i = int(np.flatnonzero(over)[0])
        k = int(np.argmax(np.abs(y[:, i])))
        unit = "N" if i < 3 else "N m"
        return (f"peak abort: {CHANNELS[i]} reached {abs(y[k, i]):.3g} {unit} at {t[k]:.3f} s, beyond its threshold "
                f"{self.limit[i]:.3g} {unit} ({PEAK_ABORT:g} x the target's peak {self.peak[i]:.3g} {unit} and "
                f"{NOISE_PEAKS:g} x the noise's RMS {self.noise[i]:.3g} {unit})")


def measure(loop, time, drive, what: str, reference=None):
    """Play ``drive`` on the loop's player: streamed and watched against ``reference`` where the player streams
    (a watch only where a reference is given), else whole. Returns ``(time, drive, measured, aborted,
    interrupt)`` as :func:`~.streaming.play_watched` does."""
    player = loop.player
    if hasattr(player, "open_stream"):
        kept = getattr(player, "kept", None)
        measured = kept(time, drive) if kept is not None else None
        if measured is None:
            fs = loop.settings.sample_rate
            density = getattr(loop, "noise_density", None)
            noise = None if density is None else density * np.sqrt(0.5 * fs)
            watch = None if reference is None else PeakWatch(reference, noise)
            return play_watched(player, time, drive, watch, block=max(1, int(round(BLOCK_S * fs))),
                                shutdown=SHUTDOWN_S, sample_rate=fs, label=what)
    else:
        measured = player.play(time, drive)
    measured = np.asarray(measured, dtype=float)
    if measured.shape != (np.size(time), 6):
        raise MicrovibError(f"the player returned {measured.shape} for {what}, not ({np.size(time)}, 6)")
    if not np.all(np.isfinite(measured)):
        raise MicrovibError(f"the player's measurement of {what} is not finite everywhere")
    return time, drive, measured, None, None
