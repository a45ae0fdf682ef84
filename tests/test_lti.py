"""The exact sampled linear system (:class:`~microvib.mechanics.lti.DiscreteLTI`) against scipy's ``lsim``, which
integrates a continuous system for an input linear between samples, and against itself in blocks."""

import numpy as np
from scipy import signal

from microvib.mechanics.lti import DiscreteLTI
from microvib.mechanics.small_motion import state_space


def test_discrete_lti_is_scipys_lsim_for_an_input_linear_between_samples(paper_model):
    """The small-motion machine (12 states, its suspension modes) on a random drive: the same outputs as
    ``scipy.signal.lsim`` (its linear interpolation between samples), to rounding of the largest. The first
    sample follows rest: the input rises from zero a step before it, as a sample before the record, zero, says."""
    A, B, C, D = state_space(paper_model)
    h = 1e-3
    u = np.random.default_rng(11).standard_normal((2000, 6))
    t = h * np.arange(u.shape[0] + 1)
    _, expected, _ = signal.lsim((A, B, C, D), np.concatenate([np.zeros((1, 6)), u]), t)
    expected = expected[1:]
    got = DiscreteLTI(A, B, C, D, step=h).simulate(u)
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-8 * np.abs(expected).max())


def test_discrete_lti_in_blocks_is_the_whole_run(paper_model):
    A, B, C, D = state_space(paper_model)
    u = np.random.default_rng(12).standard_normal((1500, 6))
    system = DiscreteLTI(A, B, C, D, step=5e-4)
    whole = system.simulate(u)
    run = system.start()
    pieces = [run.run(u[a:b]) for a, b in ((0, 1), (1, 700), (700, 701), (701, 1500))]
    np.testing.assert_allclose(np.concatenate(pieces), whole, rtol=0, atol=1e-12 * np.abs(whole).max())
