"""The machine as built and as measured: imports :mod:`microvib.mechanics` and :mod:`microvib.disturbance`.

* :mod:`.drive_path`: how a drive's samples reach the legs (a hold or not, a delay), its compensation;
* :mod:`.measurement`: the measuring chain (mount, transducer, sensor, gains, anti-alias filter, ADC);
* :mod:`.plate`: a four-sensor force plate's channels and the makers' formulae;
* :mod:`.rig`: the virtual rig, a machine as built played like hardware, and the :class:`~.rig.Player`
  protocol;
* :mod:`.engine`: the same machine in the MuJoCo engine (verification, and a player).
"""
