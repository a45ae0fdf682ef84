"""The loop on a machine: imports the layers below it (mechanics, disturbance, machine, planning).

* :mod:`.identification`: the excitation and its 6x6 frequency response (H1);
* :mod:`.records`: played records as calibration data (the low band in time, tones as phasors);
* :mod:`.parameters`, :mod:`.residuals`, :mod:`.calibration`: the fit of the design, its drive path and chain
  to what a machine measured, and whether it can be trusted;
* :mod:`.iteration`: drive corrections, tone by tone and line by line, and the stop rule;
* :mod:`.steps`: the step the loop makes from a play (the exact plan of an error, noise taken out);
* :mod:`.closed_loop`: :class:`~.closed_loop.ClosedLoop`, the whole loop with typed results.
"""

from .calibration import Calibration, calibrate
from .closed_loop import ClosedLoop, LoopResult, LoopSettings, Play
from .identification import FrequencyResponse, estimate_frf, random_excitation

__all__ = ["Calibration", "ClosedLoop", "FrequencyResponse", "LoopResult", "LoopSettings", "Play", "calibrate",
           "estimate_frf", "random_excitation"]
