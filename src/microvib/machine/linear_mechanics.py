"""When the rig may play its machine linearised about the pose: the error estimate and the limits of the fast path.

The motions of a micro-vibration simulator are micrometres on legs of tens of centimetres, so about its nominal
pose the machine is the linear system of :func:`~microvib.mechanics.small_motion.state_space` (eqs. 43, 48, 68)
to about ``|x| / L`` of the signal: what linearising leaves out (the change of the Jacobian and the mass matrix
with the pose, the velocity terms) is second order in the motion. :func:`linearisation_error` estimates its
relative size from the largest excursion; the end stops, which the linear system cannot hit, are checked by the
leg strokes ``J x``. The fast path itself is :mod:`~microvib.machine.sampled_rig`. Its second-order correction
(:mod:`~microvib.mechanics.second_order`) leaves out the third-order terms: that size times the correction's
own, measured as it is made.

The rig's automatic choice tries the fidelities of :data:`AUTO_LADDER` in turn: the linear machine, the same
with its second-order correction (about three times its cost, still some 40 times real time on a run-up), the
nonlinear one (the reference, and where a leg nears its end stop).
"""

from __future__ import annotations

import numpy as np

#: Estimated linearisation error above which the rig's automatic choice plays the next machine of the ladder.
LINEAR_ERROR_LIMIT = 1e-4
#: The machines a rig may play (``measurement.fidelity``, ``--fidelity``).
FIDELITIES = ("auto", "linear", "second-order", "nonlinear")
#: What ``"auto"`` tries, in this order.
AUTO_LADDER = ("linear", "second-order", "nonlinear")
#: Fraction of ``max_stroke`` that a leg's linear stroke may reach before the end stops count.
STROKE_MARGIN = 0.9


def linearisation_error(translation: float, rotation: float, leg_lengths, correction: float | None = None) -> float:
    """Relative size of what linearising about the pose leaves out: ``translation / min(L) + rotation`` [-],
    from the largest translation [m] and rotation [rad] of the platform. With the second-order correction,
    whose measured relative size is ``correction`` (the linear machine's own error on the drive), what is left
    is the third-order terms: that size times the first."""
    first = float(translation / np.min(leg_lengths) + rotation)
    return first if correction is None else first * float(correction)


def check_fidelity(value, field: str, error):
    """``value`` if it is one of :data:`FIDELITIES`, else ``error(field, ...)`` saying which are."""
    if value not in FIDELITIES:
        raise error(field, f"must be one of {', '.join(FIDELITIES)}, got {value!r}")
    return value
