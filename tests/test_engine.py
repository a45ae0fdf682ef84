"""Independent verification in MuJoCo (skipped where the engine is not installed)."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

mujoco = pytest.importorskip("mujoco", reason="MuJoCo engine not installed (pip install microvib[verify])")

from microvib.cli import app  # noqa: E402
from microvib.machine.engine import engine_modes, run_drive  # noqa: E402
from microvib.files import default_target  # noqa: E402
from microvib.mechanics.modes import normal_modes  # noqa: E402
from microvib.planning import plan_exact  # noqa: E402
from microvib.mechanics.simulation import DriveSignal, simulate  # noqa: E402
from microvib.disturbance.spectrum import compare_tones  # noqa: E402

pytestmark = pytest.mark.engine
DURATION, RAMP = 0.3, 0.1


def test_engine_frequencies_match_ours(any_model):
    ours = normal_modes(any_model)
    engine = engine_modes(any_model)
    np.testing.assert_allclose(engine.frequencies_hz, ours.frequencies_hz, rtol=1e-12)
    assert engine.mode_names == ours.mode_names


def test_table4_verified_in_engine_via_cli(tmp_path):
    runner = CliRunner()
    drive, wrench = tmp_path / "drive.csv", tmp_path / "engine.csv"
    r = runner.invoke(app, ["plan", "--duration", str(DURATION), "--ramp", str(RAMP), "--out", str(drive)])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["verify", "--drive", str(drive), "--out", str(wrench)])
    assert r.exit_code == 0, r.output
    assert "real-time factor" in r.output
    r = runner.invoke(app, ["compare", "--wrench", str(wrench), "--json"])
    summary = json.loads(r.output)
    assert summary["max_difference_pct"] < 0.1
    assert summary["max_leakage_pct"] < 0.1
    assert summary["max_phase_error_deg"] < 0.1
    meta = json.loads((tmp_path / "engine.json").read_text())
    assert meta["engine"] == "mujoco" and meta["max_constraint_violation_m"] < 1e-9
    r = runner.invoke(app, ["compare", "--wrench", str(wrench)])
    assert "diff %" in r.output


@pytest.fixture(scope="module")
def eccentric_runs(eccentric_model):
    target = default_target()
    plan = plan_exact(eccentric_model, target, duration=DURATION, ramp=RAMP)
    engine = run_drive(eccentric_model, plan.time, plan.leg_forces, samples_per_step=1)
    ours = simulate(eccentric_model, DriveSignal(plan.time, plan.leg_forces), plan.time, integrator="reference", rtol=1e-10)
    return target, plan, engine, ours


def test_eccentric_simulator_verified_in_engine(eccentric_runs):
    target, _, engine, _ = eccentric_runs
    s = compare_tones(target, engine.time, engine.wrench, ramp=RAMP).summary()
    assert s["max_difference_pct"] < 0.1 and s["max_leakage_pct"] < 0.1


def test_engine_and_own_simulation_agree_sample_by_sample(eccentric_runs):
    _, _, engine, ours = eccentric_runs
    peak = np.abs(ours.wrench).max(axis=0)
    assert np.all(np.abs(engine.wrench - ours.wrench).max(axis=0) < 1e-3 * peak)
    # the platform follows the same path, translations and fixed angles alike
    for part in (slice(0, 3), slice(3, 6)):
        assert np.abs(engine.pose[:, part] - ours.pose[:, part]).max() < 1e-3 * np.abs(ours.pose[:, part]).max()


def test_engine_sign_convention(paper_model):
    """A constant upward push on all legs accelerates the platform up: the mount is pushed down."""
    t = np.arange(0, 201) * 5e-5
    forces = np.ones((t.size, 6)) * np.clip(t / 1e-3, 0, 1)[:, None]
    run = run_drive(paper_model, t, forces)
    assert run.wrench[-1, 2] < 0
    assert abs(run.wrench[-1, 0]) < 1e-6 * abs(run.wrench[-1, 2])


def test_engine_state_closes_the_loops(eccentric_model):
    """The mapped joint positions satisfy the engine's spherical-joint constraints (checks the frames)."""
    from microvib.machine.engine import build, engine_state
    m, d = build(eccentric_model)
    pose = np.array([[1e-3, -2e-3, 1.5e-3, 0.01, -0.02, 0.015]])
    d.qpos[:] = engine_state(eccentric_model, pose)[0]
    mujoco.mj_forward(m, d)
    assert np.abs(d.efc_pos[:d.ne]).max() < 1e-12


@pytest.mark.parametrize("samples_per_step,block", [(1, 777), (2, 501)])
def test_engine_in_blocks_equals_engine_whole(eccentric_runs, eccentric_model, samples_per_step, block):
    """Streaming the drive through the engine in odd-sized blocks gives the whole-drive run."""
    from microvib.machine.engine import run_drive_blocks
    _, plan, _, _ = eccentric_runs
    whole = run_drive(eccentric_model, plan.time, plan.leg_forces, samples_per_step=samples_per_step)
    blocks = [(plan.time[s:s + block], plan.leg_forces[s:s + block]) for s in range(0, plan.time.size, block)]
    pieces = list(run_drive_blocks(eccentric_model, blocks, samples_per_step=samples_per_step))
    np.testing.assert_array_equal(np.concatenate([p.time for p in pieces]), whole.time)
    wrench = np.concatenate([p.wrench for p in pieces])
    np.testing.assert_allclose(wrench, whole.wrench, rtol=0, atol=1e-12 * np.abs(whole.wrench).max())


def test_verify_streams_npy(tmp_path):
    runner = CliRunner()
    drive, wrench = tmp_path / "drive.npy", tmp_path / "engine.npy"
    assert runner.invoke(app, ["plan", "--duration", "0.1", "--ramp", "0.03", "--out", str(drive)]).exit_code == 0
    r = runner.invoke(app, ["verify", "--drive", str(drive), "--out", str(wrench)])
    assert r.exit_code == 0, r.output
    assert np.load(wrench).shape == (1001, 7)           # every second drive sample at 2 samples per step
    np.testing.assert_array_equal(np.load(wrench)[:, 0], np.load(drive)[::2, 0])


@pytest.mark.parametrize("amplifier", ['amplifier = "voltage"\namplifier_gain = 10.0\n',
                                       'amplifier = "current"\namplifier_gain = 2.0\ncurrent_bandwidth = 3000.0\n',
                                       'amplifier = "current"\namplifier_gain = 2.0\n'])
def test_a_command_plan_is_verified_in_the_engine_with_its_coils(tmp_path, amplifier):
    """The engine's coils: first-order filter actuators whose activation is the current (the back-EMF in the
    control), or motors of gear K G; Table 4 planned as commands and run in MuJoCo."""
    from microvib.files.model_file import default_model_text
    config = tmp_path / "model.toml"
    config.write_text(default_model_text() + "\n[actuators]\nforce_constant = [12.0, 12.3, 11.8, 12.1, 11.9, 12.2]\n"
                      "resistance = 3.2\ninductance = 2.5e-3\n" + amplifier)
    runner = CliRunner()
    drive, wrench = tmp_path / "drive.npy", tmp_path / "engine.npy"
    assert runner.invoke(app, ["plan", "--config", str(config), "--duration", "0.3", "--ramp", "0.1",
                               "--out", str(drive)]).exit_code == 0
    # a 3 kHz current loop (53 us) is faster than the default engine step (100 us): one sample per step
    steps = ["--samples-per-step", "1"] if "bandwidth" in amplifier else []
    r = runner.invoke(app, ["verify", "--config", str(config), "--drive", str(drive), *steps, "--out", str(wrench)])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["compare", "--wrench", str(wrench), "--json"])
    summary = json.loads(r.stdout[r.stdout.index("{"):])
    assert summary["max_difference_pct"] < 0.01 and summary["max_phase_error_deg"] < 0.01
