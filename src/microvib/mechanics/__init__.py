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

import os as _os

# The compiled kernels' worker threads (GNU OpenMP under numba's "omp" layer) wait for work by spinning unless
# told otherwise; on a machine shared with other work a spinning thread takes a core from someone who needs it
# and a run costs several times its CPU time. Waiting passively costs a microsecond or two per parallel loop.
# Set before numba starts its threads (a value the user set is kept).
_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
