"""Calibration (microvib.loop.calibration, microvib calibrate): planted errors recovered within their uncertainty."""

import dataclasses

import numpy as np
import pytest
from typer.testing import CliRunner

from microvib.loop.calibration import calibrate
from microvib.cli import app
from microvib.files.model_file import load_model, model_file_text
from microvib.machine.drive_path import DrivePath
from microvib.loop.identification import estimate_frf, random_excitation
from microvib.mechanics.kinematics import leg_jacobian
from microvib.machine.rig import VirtualRig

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
    # A six-axis transducer without cross talk, as the tolerances say: with a cross talk of 0.5 % allowed (the
    # default prior) the 30 off-diagonals share the leg lines' information above the modes, and the lines'
    # distance below comes out 0.75 of the design's instead of 0.52 (measured).
    return truth, calibrate(design_rig, frf, sample_rate=FS, priors={"cross_talk": 0.0})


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


# --- the drive path, a structure the model lacks, trust, and the modes from a record -----------------------

def _excited(rig, duration=4.0, band=(2.0, 1000.0), seed=2):
    from microvib.loop.records import low_band_record
    t, u = random_excitation(sample_rate=FS, duration=duration, band=band, level=0.3, ramp=0.2, seed=seed)
    y = rig.play(t, u)
    frf = estimate_frf(t, u, y, resolution=5.0, window=(0.2, t[-1] - 0.2))
    return frf, low_band_record(t, u, y, cutoff_hz=60.0)


def test_coarse_delay_finds_tens_of_samples_from_the_responses_phase():
    """A measured response 37.3 samples late against the model, with a 3 % ripple of model error: the coarse
    search finds the delay to a tenth of a sample (measured: 0.01 sample)."""
    from microvib.loop.calibration import coarse_delay
    rng = np.random.default_rng(3)
    f = np.arange(60.0, 1000.0, 5.0)
    model = rng.normal(size=(f.size, 6, 6)) + 1j * rng.normal(size=(f.size, 6, 6))
    delay = 37.3 / FS
    measured = model * (1 + 0.03 * rng.normal(size=model.shape)) * np.exp(-2j * np.pi * f * delay)[:, None, None]
    found = coarse_delay(f, measured, model, np.ones(model.shape))
    assert abs(found - delay) * FS < 0.1


def test_the_residual_names_a_resonance_the_model_lacks():
    from microvib.loop.calibration import residual_structure
    rng = np.random.default_rng(4)
    f = np.arange(60.0, 1000.0, 5.0)
    model = rng.normal(size=(f.size, 6, 6)) + 1j * rng.normal(size=(f.size, 6, 6))
    w, wm = 2 * np.pi * f, 2 * np.pi * 330.0
    measured = model * (wm**2 / (wm**2 - w**2 + 2j * 0.04 * wm * w))[:, None, None]
    found = residual_structure(f, measured, model, np.ones(model.shape))
    assert found["resonance"] is not None and abs(found["resonance"][0] / 330.0 - 1) < 0.05
    assert "resonance near" in found["messages"][0]
    assert residual_structure(f, model, model, np.ones(model.shape))["messages"] == []


@pytest.mark.slow
def test_calibrate_fits_a_smooth_dacs_delay_of_26_samples_and_the_machine(paper_model):
    """No hold and 2.6 ms (26 samples at 10 kHz): the design with its assumed hold is 100 % off; the fit finds
    the delay to 1e-3 of it (measured: 2e-6) and is credible, its reduced chi-square about 1 (measured 1.11: the
    error bars are the data's, neither too wide nor too narrow)."""
    truth = dataclasses.replace(_planted(paper_model), path=DrivePath("none", 2.6e-3))
    frf, _ = _excited(truth)
    design_rig = dataclasses.replace(truth, machine=paper_model, path=DrivePath())
    cal = calibrate(design_rig, frf, sample_rate=FS)
    assert cal.misfit_design_pct > 50 and cal.misfit_pct < 0.05 * cal.misfit_design_pct
    assert abs(cal.path.delay - 2.6e-3) < 2.6e-6 or abs(cal.path.delay + 0.5 / FS - 2.6e-3) < 2.6e-6
    assert cal.credible and 0.5 < cal.reduced_chi_square < 2.0 and not cal.on_bound


@pytest.mark.slow
def test_calibrate_finds_a_mount_resonance_and_fits_it(paper_model):
    """A mount resonance at 240 Hz that the design does not declare: the residual names it, the fit takes it
    as a mount resonance within 1 % (measured: 0.02 %), and the fit is credible."""
    truth = dataclasses.replace(_planted(paper_model), mount_frequency=240.0, mount_damping_ratio=0.05)
    frf, _ = _excited(truth)
    design_rig = dataclasses.replace(truth, machine=paper_model, mount_frequency=None, mount_damping_ratio=None)
    cal = calibrate(design_rig, frf, sample_rate=FS)
    assert any("resonance near" in m for m in cal.findings)
    assert cal.rig.mount_frequency == pytest.approx(240.0, rel=0.01)
    assert cal.credible


@pytest.mark.slow
def test_a_machine_far_outside_its_tolerances_is_not_credible_and_the_command_refuses_it(paper_model, tmp_path):
    """Stiffness +60 % and platform mass -30 % against priors of 10 % and 5 %: parameters end on their bound,
    the calibration says it is not credible and why (its verdict, which the command prints); `calibrate`
    writes nothing without --accept."""
    built = paper_model.replace(stiffness=1.6 * paper_model.stiffness, platform_mass=0.7 * paper_model.platform_mass)
    rig = tmp_path / "rig.toml"
    rig.write_text(model_file_text(built, "far off", {"anti_alias_hz": 2000.0, "noise_density": 3e-5,
                                                      "latency": 2e-4, "seed": 4}))
    runner = CliRunner()
    exc, meas, out = tmp_path / "exc.npy", tmp_path / "meas.npy", tmp_path / "cal.toml"
    assert runner.invoke(app, ["excite", "--out", str(exc), "--sample-rate", "10000", "--duration", "3",
                               "--band", "10", "1000", "--ramp", "0.2", "--level", "0.3"]).exit_code == 0
    assert runner.invoke(app, ["rig", "run", "--rig", str(rig), "--drive", str(exc), "--out", str(meas)]).exit_code == 0
    args = ["calibrate", "--drive", str(exc), "--measured", str(meas), "--measurement", str(rig), "--out", str(out)]
    r = runner.invoke(app, args)
    assert r.exit_code == 2 and "not credible" in r.output and not out.exists()
    assert "NOT credible" in r.output and "ended on their bound" in r.output, r.output
    r = runner.invoke(app, args + ["--accept"])
    assert r.exit_code == 0 and out.is_file() and "on its bound" in r.output


@pytest.mark.slow
def test_the_excitations_low_band_in_time_pins_the_suspension_modes(paper_model):
    """Above the modes the response says little of the stiffness; the record's low band, compared in time from
    rest, gives every mode within 0.05 % of the machine's (measured: 1e-4), where the response alone leaves
    them 0.3 % and more off."""
    from microvib.mechanics.modes import normal_modes
    built = paper_model.replace(stiffness=1.08 * paper_model.stiffness, damping=3.0)
    truth = dataclasses.replace(_planted(paper_model), machine=built.replace(
        force_gain=_planted(paper_model).machine.force_gain))
    frf, record = _excited(truth)
    design_rig = dataclasses.replace(truth, machine=paper_model)
    modes = normal_modes(truth.machine).frequencies_hz
    with_record = calibrate(design_rig, frf, sample_rate=FS, records=[record])
    np.testing.assert_allclose(normal_modes(with_record.model).frequencies_hz, modes, rtol=5e-4)
    assert with_record.credible and with_record.record_samples == record.drive.shape[0]


def test_a_records_small_motion_prediction_is_the_rigs_measurement(paper_model):
    """The low band of a small excitation predicted by the state space from rest equals what the rig measured,
    noise aside, to 1e-4 of its peak (measured: 1e-5): the comparison in time has no leakage."""
    from microvib.loop.records import low_band_record
    rig = VirtualRig(paper_model.replace(damping=2.0), anti_alias_hz=2000.0, path=DrivePath("none", 1e-3),
                     mount_frequency=400.0, mount_damping_ratio=0.1)
    t, u = random_excitation(sample_rate=FS, duration=2.0, band=(2.0, 500.0), level=0.01, ramp=0.1, seed=1)
    record = low_band_record(t, u, rig.play(t, u), cutoff_hz=60.0)
    error = record.predict(rig) - record.measured
    assert np.max(np.abs(error)) < 1e-4 * np.max(np.abs(record.measured))


def test_the_fits_grouped_jacobian_is_the_column_by_column_forward_difference():
    """Output-matrix entries stepped a channel apart at once give, bit for bit, the Jacobian that stepping each
    alone gives (each channel's rows depend on its own row of O only), and the steps are scipy's own."""
    from scipy.optimize._numdiff import approx_derivative

    from microvib.loop.fit_jacobian import column_groups, forward_steps, grouped_jacobian
    rng = np.random.default_rng(7)
    X = rng.standard_normal((40, 6, 6))           # a response per line, rows by channel, as O times it

    def residual(z):
        theta, O = z[:3], np.eye(6) + 0.01 * z[3:].reshape(6, 6)
        shaped = X * (1 + theta[0] ** 2 + np.sin(theta[1]))[None] + theta[2] * X ** 2   # nonlinear in theta
        data = np.einsum("ij,fjk->fik", O, shaped).ravel()
        return np.concatenate([data, z[3:]])         # the prior rows of O's entries
    z = np.concatenate([[0.3, -1.2, 0.0], rng.standard_normal(36)])
    z[5] = 3.99999                                  # a step that would cross the bound is turned back
    lower, upper = np.full(z.size, -4.0), np.full(z.size, 4.0)
    channels = {3 + 6 * i + j: i for i in range(6) for j in range(6)}
    groups = column_groups(channels, z.size)
    assert len(groups) == 3 + 6 and all(len({channels[k] for k in g}) == len(g) for g in groups if len(g) > 1)
    row_channel = np.broadcast_to(np.arange(6)[None, :, None], X.shape).ravel()
    prior_row = {k: row_channel.size + k - 3 for k in range(3, z.size)}
    f0 = residual(z)
    J = grouped_jacobian(residual, z, f0, forward_steps(z, lower, upper), groups, channels, row_channel, prior_row)
    reference = approx_derivative(residual, z, method="2-point", rel_step=1e-4, f0=f0, bounds=(lower, upper))
    np.testing.assert_array_equal(J, reference)
