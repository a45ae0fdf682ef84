"""What the loop checks and predicts of a drive before it plays it: a target beyond the machine refused before the
excitation, with its margin; whether the design's own plan would do better than a play."""

from __future__ import annotations

import numpy as np

from ..disturbance.spectral_target import SpectralTarget
from ..disturbance.spectrum import compare_series
from ..errors import LimitError
from ..planning.random_drive import check_random_limits


def refuse_beyond_machine(loop):
    """Before any play: a target the machine cannot make within its limits is refused, with its margin."""
    from ..planning.envelope import target_margin

    limited = loop.limits.applied_to(loop.model)
    if isinstance(loop.target, SpectralTarget):
        check_random_limits(limited, loop.target.frequencies, loop.target.cpsd, crest=loop.random.crest)
        return
    if not loop.limits:
        return
    s = loop.settings
    margin = target_margin(limited, loop.target, sample_rate=s.sample_rate, duration=loop.target_duration(),
                           ramp=s.ramp)
    if margin.factor < 1:
        limit = next(lim for lim in loop.limits.limits if lim.quantity == margin.limit and lim.kind == "peak")
        raise LimitError(f"the target is beyond the machine: its exact plan on the design needs a peak "
                         f"{margin.limit} of {limit.value / margin.factor:.4g} {limit.unit} on leg {margin.leg}, "
                         f"driven at {margin.frequency_hz:.4g} Hz, against {limit.name} = {limit.value:g} "
                         f"{limit.unit} ({limit.source}); it would fit shrunk to {margin.factor:.3g} of itself (its "
                         "margin). Nothing was played")


def design_would_be_better(loop, play, response_at):
    """Whether the design's own plan would have given a smaller error than ``play`` (the model's plan):
    the play's measurement plus the response to the difference of the two drives."""
    s = loop.settings
    try:
        t, d_design = loop.plan(loop.design_rig, float(play.time[-1] - play.time[0]))
    except LimitError:
        return False
    if d_design.shape != play.drive.shape:
        return False
    delta = d_design - play.drive
    if loop.tones:
        window = (play.time[0] + s.ramp, play.time[-1] - s.ramp)
        from ..disturbance.spectrum import extract_tones
        D = extract_tones(play.time, delta, loop.target.frequencies, window)
        predicted_y = play.comparison.achieved + np.einsum("kij,kj->ki", response_at(loop.target.frequencies), D)
        r = play.comparison.target
        with np.errstate(divide="ignore", invalid="ignore"):
            err = np.where(np.abs(r) > 0, 100 * np.abs(predicted_y - r) / np.abs(r), np.nan)
        predicted = float(np.nanmax(err))
    else:
        n = play.time.size
        f = np.fft.rfftfreq(n, 1.0 / s.sample_rate)
        band = loop.series_band(play.reference)
        lines = (f >= band[0]) & (f <= band[1]) & (f > 0)
        change = np.zeros((f.size, 6), complex)
        change[lines] = np.einsum("fij,fj->fi", response_at(f[lines]), np.fft.rfft(delta, axis=0)[lines])
        predicted_y = play.measured + np.fft.irfft(change, n=n, axis=0)
        predicted = float(np.nanmax(compare_series(play.time, play.reference, predicted_y, band=band,
                                                   ramp=s.ramp).rms_error_pct))
    loop.progress(f"  the design's plan would give about {predicted:.3g} % (predicted from this play)")
    return predicted < play.error
