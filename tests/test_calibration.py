"""Calibration (microvib.calibration, microvib calibrate): planted errors recovered within their uncertainty."""

import dataclasses

import numpy as np
import pytest
from typer.testing import CliRunner

from microvib.calibration import calibrate
from microvib.cli import app
from microvib.config import load_model, model_file_text
from microvib.identification import estimate_frf, random_excitation
from microvib.kinematics import leg_jacobian
from microvib.rig import VirtualRig

FS = 10_000.0
GAINS = np.array([1.03, 0.98, 1.01, 0.975, 1.02, 0.99])


def _planted(design):
    """The design with force gains off and three joints 0.5 mm off, on a noisy, filtered six-axis transducer."""
    base, top = design.base_joints.copy(), design.platform_joints + design.platform_origin
    base[0] += [0.5e-3, 0.0, 0.0]
    base[3] += [0.0, -0.35e-3, 0.35e-3]
    top[4] += [0.0, 0.0, 0.5e-3]
    machine = design.replace(base_joints=base, platform_joints=top - top.mean(axis=0),
                             platform_origin=top.mean(axis=0), force_gain=GAINS, damping=3.0)
    return VirtualRig(machine, anti_alias_hz=2000.0, noise_density=3e-5, latency=2e-4, seed=4)


@pytest.fixture(scope="module")
def fitted(paper_model):
    truth = _planted(paper_model)
    t, u = random_excitation(sample_rate=FS, duration=4.0, band=(10.0, 1000.0), level=0.05, ramp=0.2, seed=2)
    frf = estimate_frf(t, u, truth.play(t, u), resolution=5.0, window=(0.2, t[-1] - 0.2))
    design_rig = dataclasses.replace(truth, machine=paper_model)   # the chain as declared, the machine as designed
    return truth, calibrate(design_rig, frf, sample_rate=FS)


def test_calibrate_recovers_planted_force_gains_within_their_uncertainty(fitted):
    truth, cal = fitted
    names = [p.name for p in cal.parameters]
    k = [names.index(f"force_gain[{i + 1}]") for i in range(6)]
    error = cal.fitted[k] - GAINS
    assert np.all(np.abs(error) <= 3 * cal.uncertainty[k])
    assert np.max(np.abs(error)) < 0.2 * np.max(np.abs(GAINS - 1))       # far closer than the design
    assert cal.misfit_pct < 0.5 * cal.misfit_design_pct


def test_calibrate_recovers_planted_joint_offsets_within_their_uncertainty(fitted, paper_model):
    truth, cal = fitted
    m = truth.machine
    joints = np.concatenate([m.base_joints, m.platform_joints + m.platform_origin]).ravel()
    error = cal.fitted[:36] - joints
    assert np.all(np.abs(error) <= 3 * cal.uncertainty[:36])
    # A wrench measurement sees each leg's line of action (its Jacobian row: direction and moment), not where
    # along the line its joints sit: single coordinates stay uncertain (about 0.3 mm of a 0.5 mm prior), the
    # lines are found.
    def lines(model):
        return leg_jacobian(model, np.zeros(6))[0]
    off = np.linalg.norm(lines(paper_model) - lines(m))
    # measured: the fitted lines are 0.52 of the design's distance from the machine's (a fit that left the
    # joints at the design would give 1)
    assert np.linalg.norm(lines(cal.model) - lines(m)) < 0.7 * off


def test_calibrate_names_what_the_data_cannot_tell_apart(fitted):
    _, cal = fitted
    assert cal.indistinguishable, "some combinations (e.g. all joints' heights together) are not observable"
    info, combination = cal.indistinguishable[0]
    assert info < 1 and combination


def test_the_calibrated_model_file_loads_back_as_the_same_machine(fitted, tmp_path):
    _, cal = fitted
    path = tmp_path / "cal.toml"
    path.write_text(model_file_text(cal.model, "calibrated"))
    back = load_model(path).simulator
    for name in ("base_joints", "platform_joints", "platform_origin", "platform_com", "platform_inertia",
                 "force_gain"):
        np.testing.assert_allclose(getattr(back, name), getattr(cal.model, name), rtol=1e-14, atol=1e-15)
    assert back.platform_mass == cal.model.platform_mass and back.stiffness == cal.model.stiffness


def test_a_leg_force_design_calibrates_to_a_leg_force_model_with_gains(paper_model, tmp_path):
    """The CLI keeps the drive kind: a force design's calibrated file has [drive] force_gain, no [actuators]."""
    runner = CliRunner()
    rig = tmp_path / "rig.toml"
    rig.write_text(model_file_text(_planted(paper_model).machine, "planted",
                                   {"anti_alias_hz": 2000.0, "noise_density": 3e-5, "latency": 2e-4, "seed": 4}))
    exc, meas, out = tmp_path / "exc.npy", tmp_path / "meas.npy", tmp_path / "cal.toml"
    assert runner.invoke(app, ["excite", "--out", str(exc), "--sample-rate", "10000", "--duration", "3",
                               "--band", "10", "1000", "--ramp", "0.2"]).exit_code == 0
    assert runner.invoke(app, ["rig", "run", "--rig", str(rig), "--drive", str(exc), "--out", str(meas)]).exit_code == 0
    r = runner.invoke(app, ["calibrate", "--drive", str(exc), "--measured", str(meas), "--measurement", str(rig),
                            "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "force_gain[1]" in r.output and "cannot tell apart" in r.output
    text = out.read_text()
    assert "[drive]" in text and "[actuators]" not in text
    model = load_model(out).simulator
    assert model.actuators is None and np.max(np.abs(model.force_gain - GAINS)) < 0.01
    assert (tmp_path / "cal.json").is_file()
