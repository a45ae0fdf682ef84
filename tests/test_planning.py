"""Planning, own simulation and comparison (paper §3.4, Tables 4-5)."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from microvib.cli import app
from microvib.files import default_target, read_drive
from microvib.planning import compensate_zero_order_hold, plan_exact, plan_frequency_domain, plan_paper
from microvib.mechanics.simulation import DriveSignal, simulate
from microvib.mechanics.small_motion import frequency_response
from microvib.disturbance.spectrum import compare_tones, extract_tones

DURATION, RAMP = 0.3, 0.1


@pytest.fixture(scope="module")
def table4_cli_run(tmp_path_factory):
    """plan -> simulate -> compare through the command line, on the paper's Table 4."""
    d = tmp_path_factory.mktemp("t4")
    runner = CliRunner()
    r = runner.invoke(app, ["plan", "--duration", str(DURATION), "--ramp", str(RAMP), "--out", str(d / "drive.csv")])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["simulate", "--drive", str(d / "drive.csv"), "--out", str(d / "wrench.csv")])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["compare", "--wrench", str(d / "wrench.csv"), "--json"])
    assert r.exit_code == 0, r.output
    return d, json.loads(r.output)


def test_table4_exact_plan_in_own_simulation(table4_cli_run):
    _, summary = table4_cli_run
    nonzero = [t for t in summary["tones"] if t["target"] > 0]
    assert len(nonzero) == 19
    for tone in nonzero:
        assert abs(tone["difference_pct"]) < 0.01, tone
        assert abs(tone["phase_error_deg"]) < 0.01, tone
    assert summary["max_leakage_pct"] < 0.01
    assert summary["max_difference_pct"] < 0.01


def test_drive_file_and_metadata(table4_cli_run, paper_model):
    d, _ = table4_cli_run
    time, forces = read_drive(d / "drive.csv")
    meta = json.loads((d / "drive.json").read_text())
    assert meta["method"] == "exact" and meta["sample_rate_hz"] == 20000.0
    assert len(meta["model_sha256"]) == 64
    assert [leg["leg"] for leg in meta["legs"]] == [1, 2, 3, 4, 5, 6]
    for leg in meta["legs"]:
        assert leg["peak_force_n"] == pytest.approx(np.abs(forces[:, leg["leg"] - 1]).max(), rel=1e-12)
        assert leg["peak_stroke_m"] > 0 and leg["peak_velocity_m_s"] > 0
    assert time.size == round(DURATION * 20000) + 1
    assert np.abs(forces[0]).max() < 1e-12 and np.abs(forces[-1]).max() < 1e-9   # rest to rest


@pytest.fixture(scope="module")
def table4_plan(paper_model):
    return plan_exact(paper_model, default_target(), duration=DURATION, ramp=RAMP)


def test_exact_plan_is_rest_to_rest_without_drift(table4_plan):
    tr = table4_plan.trajectory
    peak_pose, peak_twist = np.abs(tr.pose).max(), np.abs(tr.twist).max()
    assert np.abs(tr.pose[-1]).max() < 1e-9 * peak_pose
    assert np.abs(tr.twist[-1]).max() < 1e-9 * peak_twist
    assert np.abs(tr.twist[0]).max() == 0 and np.abs(tr.pose[0]).max() == 0
    # the model's wrench is the (ramped, corrected) target to numerical precision
    assert table4_plan.diagnostics["model_wrench_residual"] < 1e-12
    # the rest-to-rest correction is tiny and reported
    assert max(table4_plan.diagnostics["correction_peak_relative"]) < 1e-3


def test_exact_plan_motion_is_self_consistent(table4_plan):
    """Twist is the derivative of the pose, twist rate the derivative of the twist."""
    from scipy.interpolate import make_interp_spline

    from microvib.mechanics.kinematics import pose_rate_from_twist
    tr = table4_plan.trajectory
    d_pose = make_interp_spline(tr.time, tr.pose, k=5).derivative()(tr.time)
    d_twist = make_interp_spline(tr.time, tr.twist, k=5).derivative()(tr.time)
    inner = slice(50, -50)
    rate = pose_rate_from_twist(tr.pose, tr.twist)
    assert np.abs(d_pose - rate)[inner].max() < 1e-6 * np.abs(rate).max()
    assert np.abs(d_twist - tr.twist_rate)[inner].max() < 1e-6 * np.abs(tr.twist_rate).max()


def test_paper_method_side_by_side(paper_model):
    """The paper's method drifts; with an abrupt start (as printed) it misses the target by tenths of a %."""
    target = default_target()
    errors = {}
    for ramp in (RAMP, 0.0):
        p = plan_paper(paper_model, target, duration=DURATION, ramp=ramp)
        tr = simulate(paper_model, DriveSignal(p.time, p.leg_forces), p.time, integrator="reference", rtol=1e-10)
        errors[ramp] = compare_tones(target, tr.time, tr.wrench, ramp=RAMP).summary()
        errors[ramp]["drift"] = np.abs(tr.pose[-1]).max()
    # abrupt start: eq. (71) integrates a velocity offset, the platform drifts and the wrench is off
    assert errors[0.0]["max_difference_pct"] > 0.05
    assert errors[0.0]["drift"] > 1e-3
    # even with our ramp the paper's method ends displaced (no rest-to-rest condition)
    assert errors[RAMP]["drift"] > 1e-6


def test_frequency_domain_plan_agrees_with_exact_for_small_motion(paper_model):
    target = default_target().scaled(1e-3)
    exact = plan_exact(paper_model, target, duration=DURATION, ramp=RAMP)
    fd = plan_frequency_domain(paper_model, target, duration=DURATION, ramp=RAMP)
    window = (RAMP, DURATION - RAMP)
    pe = extract_tones(exact.time, exact.leg_forces, target.frequencies, window)
    pf = extract_tones(fd.time, fd.leg_forces, target.frequencies, window)
    assert np.abs(pe - pf).max() < 1e-4 * np.abs(pf).max()


def test_frequency_response_is_the_mass_line_far_above_the_modes(paper_model):
    """Far above the modes the platform is a free mass: G -> Theta M^-1 J^T."""
    from microvib.mechanics.dynamics import mass_matrix, wrench_matrix
    from microvib.mechanics.kinematics import leg_jacobian
    G = frequency_response(paper_model, [5000.0])[0]
    M = mass_matrix(paper_model, np.zeros(6))[0]
    J = leg_jacobian(paper_model, np.zeros(6))[0]
    mass_line = wrench_matrix(paper_model) @ np.linalg.solve(M, J.T)
    assert np.abs(G - mass_line).max() < 1e-4 * np.abs(mass_line).max()


def test_zero_order_hold_compensation(table4_plan):
    """A DAC holding each sample of the compensated drive delivers the planned tones."""
    fs = table4_plan.sample_rate
    forces = table4_plan.leg_forces
    comp = compensate_zero_order_hold(forces, fs)
    up = 16
    held = np.repeat(comp, up, axis=0)
    t_fine = (np.arange(held.shape[0]) + 0.5) / (fs * up)   # midpoints of the fine grid
    freqs = default_target().frequencies
    window = (RAMP, DURATION - RAMP)
    planned = extract_tones(table4_plan.time, forces, freqs, window)
    delivered = extract_tones(t_fine, held, freqs, window)
    uncompensated = extract_tones(t_fine, np.repeat(forces, up, axis=0), freqs, window)
    err = np.abs(delivered - planned).max() / np.abs(planned).max()
    raw = np.abs(uncompensated - planned).max() / np.abs(planned).max()
    assert raw > 5e-3          # a plain hold lags half a sample: 2.25 deg at 250 Hz
    assert err < 1e-5


def test_reconstruction_keeps_tone_amplitude():
    """The drive reader passes a 250 Hz tone sampled at 20 kHz with amplitude error below 1e-8."""
    fs, f = 20000.0, 250.0
    t = np.arange(2001) / fs
    sig = DriveSignal(t, np.tile(np.sin(2 * np.pi * f * t)[:, None], (1, 6)))
    tf = np.linspace(0.02, 0.08, 20001)
    phasor = extract_tones(tf, sig(tf)[:, :1], [f])[0, 0]
    assert abs(abs(phasor) - 1) < 1e-8 and abs(np.angle(phasor)) < 1e-8
