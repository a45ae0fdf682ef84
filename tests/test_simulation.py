"""Forward simulation, whole and block by block (microvib.mechanics.simulation)."""

import numpy as np
import pytest

from microvib.files import default_target
from microvib.planning import plan_exact
from microvib.mechanics.simulation import DriveSignal, simulate, simulate_blocks

T4 = default_target()


@pytest.mark.parametrize("integrator", ["fixed", "reference"])
def test_simulating_in_blocks_equals_simulating_whole(paper_model, integrator):
    plan = plan_exact(paper_model, T4, sample_rate=20_000.0, duration=0.06, ramp=0.02)
    whole = simulate(paper_model, DriveSignal(plan.time, plan.leg_forces), plan.time, integrator=integrator)
    blocks = [(plan.time[s:s + 300], plan.leg_forces[s:s + 300]) for s in range(0, plan.time.size, 300)]
    pieces = list(simulate_blocks(paper_model, blocks, integrator=integrator))
    wrench = np.concatenate([p.wrench for p in pieces])
    assert wrench.shape == whole.wrench.shape
    np.testing.assert_allclose(wrench, whole.wrench, rtol=0, atol=1e-9 * np.abs(whole.wrench).max())


@pytest.fixture(scope="module")
def table4_runs(paper_model):
    """Table 4 planned at 20 kHz and run by both integrators."""
    plan = plan_exact(paper_model, T4, sample_rate=20_000.0, duration=0.3, ramp=0.1)
    drive = DriveSignal(plan.time, plan.leg_forces)
    return plan, simulate(paper_model, drive, plan.time), simulate(paper_model, drive, plan.time,
                                                                     integrator="reference")


def test_fixed_step_integrator_matches_the_reference_to_1e_6_of_the_peak(paper_model, table4_runs):
    """The goal of the fast path: the wrench within 1e-6 of its peak of the adaptive DOP853 run (measured 2e-8)."""
    _, fixed, reference = table4_runs
    peak = np.abs(reference.wrench).max()
    assert np.abs(fixed.wrench - reference.wrench).max() < 1e-6 * peak
    # and the wrench it reports is the model's wrench at its own state (Newton-Euler at the samples)
    from microvib import compiled
    _, wrench = compiled.inverse_dynamics_and_wrench(paper_model, fixed.pose, fixed.twist, fixed.twist_rate)
    assert np.abs(wrench - fixed.wrench).max() < 1e-9 * peak


def test_fixed_step_integrator_refuses_a_drive_far_too_large(paper_model):
    from microvib.errors import MicrovibError
    t = np.arange(2001) / 20_000.0
    with pytest.raises(MicrovibError, match="far too large"):
        simulate(paper_model, DriveSignal(t, np.full((t.size, 6), 1e7)), t)
