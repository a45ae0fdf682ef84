"""The machine's physics, the lowest layer above :mod:`microvib.errors` (it imports nothing else of microvib).

* :mod:`.model`: the simulator (geometry, mass properties, limits, validation), :class:`Simulator`;
* :mod:`.actuators`: voice coils and their amplifiers, the coil law;
* :mod:`.kinematics`: inverse kinematics and Jacobians;
* :mod:`.dynamics`: Newton-Euler dynamics, the base wrench, momentum (the numpy reference);
* :mod:`.kernels`, :mod:`.compiled`: the same equations as per-sample compiled kernels, and their drivers;
* :mod:`.small_motion`, :mod:`.modes`: the linear model about the nominal pose (responses, state space) and
  its normal modes;
* :mod:`.simulation`: forward dynamics in time, how a sampled drive is read between samples;
* :mod:`.lti`: continuous linear systems integrated exactly between samples.
"""
