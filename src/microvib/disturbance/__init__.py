"""What the simulator reproduces, and how well: imports :mod:`microvib.mechanics` only.

* :mod:`.targets`: target wrenches (tone tables, sampled series);
* :mod:`.wheel`: reaction wheels, their harmonics and run-ups;
* :mod:`.spectrum`: tones fitted at known frequencies, series against their reference (RMS, TRAC, the error
  spectrum), bands;
* :mod:`.order_tracking`: a run-up's harmonics against wheel speed.
"""
