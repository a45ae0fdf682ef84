"""The streamed exact planner and its rest-to-rest corrections (microvib.planning.exact, .rest_to_rest)."""

import numpy as np
import pytest
from typer.testing import CliRunner

from microvib import dynamics as dyn
from microvib.cli import app
from microvib.files import default_target
from microvib.planning import CHUNK, ExactPlanStream, plan_exact
from microvib.mechanics.simulation import DriveSignal

T4 = default_target()


@pytest.fixture(scope="module")
def stream_plans(paper_model):
    kw = dict(sample_rate=20_000.0, duration=0.25, ramp=0.05)
    whole = plan_exact(paper_model, T4, **kw)
    small = ExactPlanStream(paper_model, T4, chunk=997, **kw)
    chunks = list(small)
    return whole, small, chunks


def test_chunk_size_leaves_no_trace(stream_plans):
    """Planning in chunks of 997 samples gives the plan of one 20000-sample chunk."""
    whole, small, chunks = stream_plans
    assert len(chunks) > 5 and whole.time.size <= CHUNK
    forces = np.concatenate([c.trajectory.leg_forces for c in chunks])
    pose = np.concatenate([c.trajectory.pose for c in chunks])
    np.testing.assert_allclose(forces, whole.leg_forces, rtol=0, atol=1e-10 * np.abs(whole.leg_forces).max())
    np.testing.assert_allclose(pose, whole.trajectory.pose, rtol=0, atol=1e-10 * np.abs(pose).max())
    assert [c.start for c in chunks] == list(np.cumsum([0] + [c.trajectory.time.size for c in chunks[:-1]]))


def test_planned_motion_is_kinematically_consistent_and_rest_to_rest(paper_model, stream_plans):
    """dq/dt of the planned pose (its own spline derivative) is the pose rate of the planned twist,
    the numpy Newton-Euler wrench of the planned motion is target + correction, and it ends at rest."""
    whole, small, _ = stream_plans
    tr = whole.trajectory
    dq = DriveSignal(tr.time, tr.pose)._spline.derivative()(tr.time)
    from microvib.mechanics.kinematics import pose_rate_from_twist
    rate = pose_rate_from_twist(tr.pose, tr.twist)
    inner = slice(10, -10)
    np.testing.assert_allclose(dq[inner], rate[inner], rtol=0, atol=1e-7 * np.abs(rate).max())
    wrench = dyn.base_wrench(paper_model, tr.pose, tr.twist, tr.twist_rate)
    np.testing.assert_allclose(wrench, whole.target + whole.correction, rtol=0, atol=1e-12 * np.abs(wrench).max())
    assert whole.diagnostics["final_pose_relative"] < 1e-9
    assert np.max(np.abs(tr.twist[-1])) < 1e-9 * np.abs(tr.twist).max()
    assert small.diagnostics.final_pose_relative < 1e-9


def test_uncached_passes_give_the_cached_plan(paper_model, stream_plans, monkeypatch):
    """Long plans do not keep the earlier passes; the result is the same."""
    whole, _, _ = stream_plans
    monkeypatch.setattr(ExactPlanStream, "CACHE_SAMPLES", 0)
    stream = ExactPlanStream(paper_model, T4, sample_rate=20_000.0, duration=0.25, ramp=0.05, chunk=3000)
    forces = np.concatenate([c.trajectory.leg_forces for c in stream])
    np.testing.assert_allclose(forces, whole.leg_forces, rtol=0, atol=1e-10 * np.abs(forces).max())


def test_spline_correction_fit_meets_the_end_conditions():
    """The fit meets both end conditions exactly, vanishes with its slope at the ends and follows a slow drift."""
    from microvib.planning import SplineCorrection
    rng = np.random.default_rng(4)
    T = 12.0
    times = np.linspace(0.0, T, 500)
    period = rng.uniform(10.0, 30.0, size=6)          # at least six knots a period
    # a slow motion that starts as the correction can: at rest, with no wrench and no wrench rate
    x = np.pi * times[:, None] / period
    slow = 1e-6 * (np.sin(x) ** 4 + (times[:, None] / T) ** 4)
    xT = np.pi * T / period
    end_displacement = slow[-1]
    end_momentum = 1e-6 * (4 * np.sin(xT) ** 3 * np.cos(xT) * np.pi / period + 4 / T)
    fitted = SplineCorrection(T, washout=1.5).fit(times, slow, end_displacement, end_momentum)
    np.testing.assert_allclose(fitted.displacement(T), end_displacement, rtol=1e-9, atol=1e-18)
    np.testing.assert_allclose(fitted.momentum(T), end_momentum, rtol=1e-9, atol=1e-19)
    ends = np.abs(np.vstack([fitted.wrench(np.array([0.0, T])),
                             fitted._spline(0).derivative()(np.array([0.0, T]))]))
    assert ends.max() <= 1e-12 * np.abs(fitted.wrench(times)).max()
    assert np.linalg.norm(slow - fitted.displacement(times)) < 0.02 * np.linalg.norm(slow)


@pytest.fixture(scope="module")
def run_up_plans(paper_model):
    import dataclasses

    from microvib.files.wheel_file import default_wheel_path, load_wheel
    from microvib.disturbance.wheel import RPM, SpeedProfile
    wheel = load_wheel(default_wheel_path(), paper_model.mount_point)
    wheel = dataclasses.replace(wheel, speed=SpeedProfile(0.0, 3000 * RPM, 60.0))
    kw = dict(sample_rate=1000.0, duration=60.0, ramp=0.5)
    return plan_exact(paper_model, wheel, **kw), plan_exact(paper_model, wheel, washout=2.0, **kw)


def test_washout_keeps_a_long_run_up_near_the_nominal_pose(run_up_plans):
    """A 1-minute run-up from rest: the whole-run correction lets the platform tilt by ~2 mrad;
    a 2 s washout keeps it ten times closer, still rest to rest, changing the wrench only slowly."""
    whole, washed = run_up_plans
    tilt = lambda plan: np.max(np.abs(plan.trajectory.pose[:, 3:5]))   # noqa: E731
    assert tilt(whole) > 1e-3
    assert tilt(washed) < 0.15 * tilt(whole)
    for plan in run_up_plans:
        assert plan.diagnostics["final_pose_relative"] < 1e-9
        assert plan.diagnostics["model_wrench_residual"] < 1e-12
        assert np.max(np.abs(plan.trajectory.twist[-1])) < 1e-9 * np.abs(plan.trajectory.twist).max()
    spectrum = np.abs(np.fft.rfft(washed.correction, axis=0))
    f = np.fft.rfftfreq(washed.time.size, 1e-3)
    assert spectrum[f > 2.5].max() < 1e-3 * spectrum.max()               # content below ~1/washout Hz
    assert max(washed.diagnostics["correction_peak_relative"]) < 1e-3
    assert washed.diagnostics["washout_s"] == 2.0 and washed.diagnostics["correction_band_hz"][1] == 0.5


def test_washout_is_refused_when_not_positive_or_not_exact(tmp_path):
    r = CliRunner().invoke(app, ["plan", "--duration", "0.1", "--ramp", "0.02", "--washout", "-1",
                                 "--out", str(tmp_path / "d.npy")])
    assert r.exit_code == 2 and "--washout" in r.output
    r = CliRunner().invoke(app, ["plan", "--duration", "0.1", "--ramp", "0.02", "--washout", "1",
                                 "--method", "paper", "--out", str(tmp_path / "d.npy")])
    assert r.exit_code == 2 and "exact method only" in r.output
    assert list(tmp_path.iterdir()) == []
