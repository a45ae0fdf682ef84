"""The loop's responses learnt from its plays, and the steps made with them (:class:`PlayLearner`): the glue
between :class:`~.closed_loop.ClosedLoop`'s plays and :mod:`.learnt_response`'s posterior."""

from __future__ import annotations

import numpy as np

from ..disturbance.spectrum import series_rfft

from .learnt_response import LearntResponse, series_record, tone_record
from .steps import _wiener, planned_correction


class PlayLearner:
    """A :class:`~.closed_loop.ClosedLoop`'s responses learnt from its plays, and the steps made with them.

    For a tone table one :class:`LearntResponse` at its frequencies; for a series one at the DFT lines of the
    record in its band (a record of another length starts another). The prior is the calibrated model's
    response and its posterior spread where the calibration is trusted, else the identified response inside
    its band (the design's outside), uncertain by its own size below a few times the suspension modes where
    the identification's blocks smear them (``ClosedLoop.uncertainty_at``).
    """

    def __init__(self, loop, calibration, frf, trusted: bool = True):
        self.loop, self.frf = loop, frf
        self.steps = []                 # per step: the lines that needed the plays' own response
        self._plays = []
        self.set_prior(calibration, trusted)

    def set_prior(self, calibration, trusted: bool = True) -> None:
        """A new prior (a calibration, fitted again or not trusted), the plays so far kept.

        A tone table's prior is the calibrated model where it is trusted, else the identified response. A
        series is planned on a model (its steps carry the suspension modes' transients, which no line by line
        step can): the calibrated one, trusted or not, unless it explains the identified response worse than
        the design; the lines then learn how far the machine is from it.
        """
        self.calibration, self.trusted = calibration, trusted
        use = calibration is not None and (trusted or calibration.misfit_pct < calibration.misfit_design_pct)
        self.model = calibration if use else None
        self.model_rig = calibration.rig if use else self.loop.design_rig
        if self.loop.tones:
            self._response = self.loop.step_response(calibration, trusted, self.frf)
            self._spread_of = calibration if trusted else None
        else:
            fs = self.loop.settings.sample_rate
            self._response = lambda f: self.model_rig.response(np.atleast_1d(f), fs)
            self._spread_of = self.model
        self._learnt = {}
        for play in self._plays:
            self._add(play)

    def response_at(self, frequencies):
        """The response the steps use at ``frequencies``: the learnt one at a tone table's lines, else the
        prior."""
        f = np.atleast_1d(np.asarray(frequencies, dtype=float))
        learnt = self._learnt.get("tones")
        if learnt is not None and f.shape == learnt.frequencies.shape and np.allclose(f, learnt.frequencies):
            return learnt.mean
        return self._response(f)

    def prior_shares(self, lines) -> np.ndarray:
        """The prior's share of the gain at ``lines`` (:func:`~.iteration.safe_gains` of its uncertainty)."""
        from .iteration import safe_gains
        return safe_gains(self._uncertainty(lines))

    def _uncertainty(self, f):
        e = self.loop.uncertainty_at(f, self._spread_of, self.frf)
        if not self.loop.tones and not self.trusted:        # a model that is not trusted: a tenth at least
            e = np.maximum(e, 0.1)
        return e

    def _learner(self, key, frequencies) -> LearntResponse:
        if key not in self._learnt:
            self._learnt[key] = LearntResponse(frequencies, self._response(frequencies), self._uncertainty(frequencies))
        return self._learnt[key]

    # --- the plays' phasors --------------------------------------------------------------------------

    def _tone_phasors(self, play):
        f = self.loop.target.frequencies
        return (f, *tone_record(play.time, play.drive, play.measured, f, self.loop.settings.ramp))

    def _series_lines(self, play, band):
        fl, U, Y, var, lines = series_record(play.time, play.drive, play.measured, band)
        f = np.fft.rfftfreq(play.time.size, 1.0 / self.loop.settings.sample_rate)
        return f, lines, U, Y, var

    def add(self, play) -> None:
        """Learn from a play of the target."""
        self._plays.append(play)
        self._add(play)

    def _add(self, play) -> None:
        if self.loop.tones:
            f, u, y, var = self._tone_phasors(play)
            self._learner("tones", f).add(u, y, var)
            return
        band = self.loop.series_band(play.reference)
        f, lines, U, Y, var = self._series_lines(play, band)
        self._learner(("series", play.time.size, band), f[lines]).add(U, Y, var)

    # --- the steps -------------------------------------------------------------------------------------

    def _record(self, play, frequencies, learnt, delta, error, share):
        """Which lines the prior alone would have stepped badly: where the learnt response and the prior
        differ along the step by more than a third of the error."""
        gap = np.einsum("lij,lj->li", learnt.mean - learnt.prior, delta)
        size = np.linalg.norm(error, axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            needed = (np.linalg.norm(gap, axis=1) > size / 3) & (size > 0)
        self.steps.append({"from_play": play.index, "plays_learnt": learnt.plays, "lines": int(frequencies.size),
                           "needed_lines": int(np.count_nonzero(needed)),
                           "needed_hz": [float(v) for v in frequencies[needed][:50]],
                           "smallest_share": float(share.min()) if share.size else 1.0})

    def tone_step(self, play, *, gain: float, shares) -> np.ndarray:
        """The step's phasors (tones, 6) from ``play``: each tone's error, less its noise, through the learnt
        response, by its share of ``gain`` (``shares`` times the learnt response's own)."""
        from .iteration import SHRINK
        f, _, y, var = self._tone_phasors(play)
        target = self.loop.target
        error = target.amplitudes * np.exp(1j * target.phases) - y
        with np.errstate(divide="ignore", invalid="ignore"):       # what of the error is clearly not noise
            keep = np.clip(1.0 - SHRINK * var[None, :] / np.abs(error) ** 2, 0.0, 1.0)
        error = error * np.nan_to_num(keep)
        learnt = self._learner("tones", f)
        delta, share, _ = learnt.step(error)
        self._record(play, f, learnt, delta, error, share)
        return gain * (share * np.asarray(shares, dtype=float))[:, None] * delta

    def series_step(self, play, band, *, gain: float, shares) -> np.ndarray:
        """The drive change (n, 6) from a series' ``play``: the exact plan on the model
        (:func:`~.steps.planned_correction`) of the error as the model must be asked for it, line by line in
        ``band`` ``H_model H_learnt^-1 E`` (the machine as the plays showed it against the model), by each
        line's share of ``gain`` (``shares(f)`` times the learnt response's own)."""
        f, lines, U, Y, var = self._series_lines(play, band)
        n = play.time.size
        E_all = series_rfft(play.reference - play.measured)
        E = E_all[lines] * _wiener(E_all, play.time, play.drive, play.measured)[lines]
        learnt = self._learner(("series", n, band), f[lines])
        delta, share, _ = learnt.step(E)
        self._record(play, f[lines], learnt, delta, E, share)
        line_share = share * shares(f[lines])

        def line_gains(frequencies):
            return np.interp(frequencies, f[lines], line_share)

        def transform(frequencies, error):           # the model asked for what the machine needs: H_M H^-1 E
            return np.einsum("lij,lj->li", learnt.prior, learnt.step(error)[0])
        s = self.loop.settings
        return gain * planned_correction(self.model_rig, play.time, play.drive, play.measured, play.reference,
                                         band=band, ramp=s.ramp, line_gains=line_gains, transform=transform)

    def summary(self) -> list:
        """Per step: the lines stepped, how many needed the plays' own response (the prior alone would have
        left more than a third of their error), from how many plays it was learnt, and the smallest share."""
        return list(self.steps)
