"""Drives of amplifier commands: models with [actuators] planned, simulated, played on a rig, and their FRF."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from microvib.cli import app
from microvib.files.model_file import default_model_text, load_model
from microvib.files import read_wrench
from microvib.machine.rig import VirtualRig
from microvib.mechanics.simulation import DriveSignal, simulate
from microvib.mechanics.small_motion import command_response, frequency_response
from microvib.disturbance.spectrum import extract_tones

AMPLIFIERS = {
    "voltage": 'amplifier = "voltage"\namplifier_gain = 10.0\n',
    "current with bandwidth": 'amplifier = "current"\namplifier_gain = 2.0\ncurrent_bandwidth = 3000.0\n',
    "ideal current": 'amplifier = "current"\namplifier_gain = 2.0\n',
}


def actuator_model(tmp_path, kind, extra=""):
    path = tmp_path / "model.toml"
    path.write_text(default_model_text() + "\n[actuators]\nforce_constant = [12.0, 12.3, 11.8, 12.1, 11.9, 12.2]\n"
                    "resistance = 3.2\ninductance = 2.5e-3\n" + AMPLIFIERS[kind] + extra)
    return path


@pytest.mark.parametrize("kind", sorted(AMPLIFIERS))
def test_a_command_plan_played_on_its_model_reproduces_table4(tmp_path, kind):
    config = actuator_model(tmp_path, kind)
    runner = CliRunner()
    drive, wrench = tmp_path / "drive.csv", tmp_path / "wrench.npy"
    r = runner.invoke(app, ["plan", "--config", str(config), "--duration", "0.3", "--ramp", "0.1", "--out", str(drive)])
    assert r.exit_code == 0, r.output
    assert drive.read_text().startswith("time,u1,u2,u3,u4,u5,u6\n")
    meta = json.loads((tmp_path / "drive.json").read_text())
    assert meta["drive_kind"] == "amplifier commands [V]"
    assert {"peak_current_a", "peak_voltage_v", "peak_command_v"} <= set(meta["legs"][0])
    r = runner.invoke(app, ["simulate", "--config", str(config), "--drive", str(drive), "--out", str(wrench)])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["compare", "--wrench", str(wrench), "--json"])
    summary = json.loads(r.stdout[r.stdout.index("{"):])
    assert summary["max_difference_pct"] < 0.01 and summary["max_phase_error_deg"] < 0.01


def test_the_fixed_step_integrator_with_coils_matches_the_reference(tmp_path):
    loaded = load_model(actuator_model(tmp_path, "voltage"))
    runner = CliRunner()
    drive = tmp_path / "drive.npy"
    assert runner.invoke(app, ["plan", "--config", str(tmp_path / "model.toml"), "--duration", "0.12", "--ramp",
                               "0.03", "--out", str(drive)]).exit_code == 0
    time, commands = _read_commands(drive)
    signal = DriveSignal(time, commands)
    fixed = simulate(loaded.simulator, signal, time)
    reference = simulate(loaded.simulator, signal, time, integrator="reference", rtol=1e-11)
    peak = np.abs(reference.wrench).max()
    assert np.abs(fixed.wrench - reference.wrench).max() < 1e-6 * peak
    np.testing.assert_allclose(fixed.coil_current, reference.coil_current, rtol=0,
                               atol=1e-6 * np.abs(reference.coil_current).max())


def test_a_force_drive_is_refused_by_a_model_with_actuators(tmp_path):
    config = actuator_model(tmp_path, "voltage")
    runner = CliRunner()
    assert runner.invoke(app, ["plan", "--duration", "0.1", "--ramp", "0.02", "--out", str(tmp_path / "f.csv")]
                         ).exit_code == 0
    r = runner.invoke(app, ["simulate", "--config", str(config), "--drive", str(tmp_path / "f.csv"), "--out",
                            str(tmp_path / "w.csv")])
    assert r.exit_code == 2 and "'u1'" in r.output and not (tmp_path / "w.csv").exists()


def test_current_and_voltage_limits_are_checked_on_the_plan(tmp_path):
    runner = CliRunner()
    for kind, line, name in (("voltage", "max_voltage = 0.5\n", "max_voltage"),
                             ("ideal current", "max_current = 0.01\n", "max_current")):
        config = actuator_model(tmp_path, kind, line)
        r = runner.invoke(app, ["plan", "--config", str(config), "--duration", "0.1", "--ramp", "0.02",
                                "--out", str(tmp_path / "d.csv")])
        assert r.exit_code == 2 and f"exceeds {name}" in r.output and not (tmp_path / "d.csv").exists()


@pytest.mark.parametrize("kind", ["voltage", "current with bandwidth"])
def test_command_frf_is_the_simulated_small_motion_response(tmp_path, kind):
    """The linear response from commands (back-EMF loop included) against the nonlinear simulation of a tone."""
    model = load_model(actuator_model(tmp_path, kind)).simulator
    f, fs = 80.0, 10_000.0
    t = np.arange(int(1.0 * fs) + 1) / fs
    u = np.zeros((t.size, 6))
    from microvib.planning import raised_cosine_envelope
    u[:, 1] = 0.05 * np.sin(2 * np.pi * f * t) * raised_cosine_envelope(t, t[-1], 0.2)    # flat over the window
    run = simulate(model, DriveSignal(t, u), t)
    measured = extract_tones(t, run.wrench, [f], (0.35, 0.65))[0]
    predicted = command_response(model, [f])[0][:, 1] * 0.05
    big = np.abs(predicted) > 0.05 * np.abs(predicted).max()
    np.testing.assert_allclose(measured[big], predicted[big], rtol=2e-3)


def test_a_rig_leg_with_a_3_percent_stronger_coil_changes_the_tones_as_the_linear_response_predicts(tmp_path):
    design = load_model(actuator_model(tmp_path, "ideal current")).simulator
    coils = design.actuators
    import dataclasses
    stronger = dataclasses.replace(coils, force_constant=coils.force_constant * [1, 1, 1.03, 1, 1, 1])
    built = design.replace(actuators=stronger)
    f, fs = 60.0, 5000.0
    t = np.arange(int(1.0 * fs) + 1) / fs
    u = np.sin(2 * np.pi * f * t)[:, None] * np.sin(np.pi * t / t[-1])[:, None] ** 2 * [0.01, -0.005, 0.008, 0.0,
                                                                                          0.006, -0.004]
    window = (0.3, 0.7)
    tone = lambda machine: extract_tones(t, VirtualRig(machine, anti_alias_hz=1000.0).run(t, u).measured,  # noqa
                                         [f], window)[0]
    ratio = tone(built) / tone(design)
    phasor = np.array([0.01, -0.005, 0.008, 0.0, 0.006, -0.004])
    predicted = ((frequency_response(design, [f])[0] @ (phasor * stronger.force_constant * 2.0))
                 / (frequency_response(design, [f])[0] @ (phasor * coils.force_constant * 2.0)))
    big = np.abs(tone(design)) > 0.05 * np.abs(tone(design)).max()
    np.testing.assert_allclose(ratio[big], predicted[big], rtol=2e-4)
    assert np.max(np.abs(predicted[big] - 1)) > 1e-3


def _read_commands(path):
    from microvib.files import COMMAND_COLUMNS, SeriesReader
    blocks = list(SeriesReader(path, COMMAND_COLUMNS).blocks())
    return np.concatenate([b[0] for b in blocks]), np.concatenate([b[1] for b in blocks])


def test_wrench_reader_is_unchanged_for_command_drives(tmp_path):
    """A wrench from a command drive is an ordinary wrench file."""
    config = actuator_model(tmp_path, "voltage")
    runner = CliRunner()
    assert runner.invoke(app, ["plan", "--config", str(config), "--duration", "0.05", "--ramp", "0.01", "--out",
                               str(tmp_path / "d.csv")]).exit_code == 0
    assert runner.invoke(app, ["simulate", "--config", str(config), "--drive", str(tmp_path / "d.csv"), "--out",
                               str(tmp_path / "w.csv")]).exit_code == 0
    assert read_wrench(tmp_path / "w.csv")[1].shape == (1001, 6)


def test_the_back_emf_damps_the_modes_as_the_modal_damping_ratio_says(tmp_path):
    """Free piston vibration under a voltage amplifier at zero command: the log decrement gives zeta."""
    from scipy.signal import find_peaks

    from microvib.mechanics.modes import normal_modes
    model = load_model(actuator_model(tmp_path, "voltage")).simulator
    modes = normal_modes(model)
    k = list(modes.mode_names).index("piston z")
    t = np.arange(0, 0.5, 1e-4)
    run = simulate(model, lambda _t: np.zeros(6), t, initial_pose=[0, 0, 1e-5, 0, 0, 0], integrator="reference",
                   rtol=1e-10)
    peaks, _ = find_peaks(run.pose[:, 2])
    decrement = np.log(run.pose[peaks[0], 2] / run.pose[peaks[3], 2]) / 3
    zeta = decrement / np.sqrt(4 * np.pi**2 + decrement**2)
    assert zeta == pytest.approx(modes.damping_ratios[k], rel=0.05)
    assert modes.damping_ratios[k] > 0.1              # the back-EMF (K^2/R = 45 N s/m a leg) is the damper here


def test_zoh_compensation_of_commands_removes_the_holds_lag(tmp_path):
    """The DAC holds the commands: --zoh compensates the hold on them, as on leg forces. With an ideal current
    amplifier the force is the held staircase itself, and a rig without an anti-alias filter samples it at
    the end of each step: the measured 250 Hz tone at 5 kHz lags a whole sample (18 deg), the hold's
    fundamental half of it; --zoh takes that half away and leaves the sampler's (9 deg)."""
    config = actuator_model(tmp_path, "ideal current")
    runner = CliRunner()
    phase = {}
    for flag in ([], ["--zoh"]):
        drive, measured = tmp_path / f"d{len(flag)}.csv", tmp_path / f"m{len(flag)}.csv"
        r = runner.invoke(app, ["plan", "--config", str(config), "--sample-rate", "5000", "--duration", "0.6",
                                "--out", str(drive)] + flag)
        assert r.exit_code == 0, r.output
        r = runner.invoke(app, ["rig", "run", "--rig", str(config), "--drive", str(drive), "--out", str(measured)])
        assert r.exit_code == 0, r.output
        r = runner.invoke(app, ["compare", "--wrench", str(measured), "--json"])
        assert r.exit_code == 0, r.output
        phase[bool(flag)] = json.loads(r.stdout)["max_phase_error_deg"]
    half_sample = 180.0 * 250.0 / 5000.0
    assert phase[False] == pytest.approx(2 * half_sample, abs=0.1)
    assert phase[True] == pytest.approx(half_sample, abs=0.1)


def test_a_rig_refuses_an_integration_step_its_current_loop_cannot_take(tmp_path):
    """A 3 kHz current loop played at 5 kHz without oversampling: RK4 would step w_c h = 3.8 past its
    stability (2.78) and blow up deep in the compiled loop; the rig names the field and what would do."""
    from microvib.errors import ModelError
    model = load_model(actuator_model(tmp_path, "current with bandwidth")).simulator
    t = np.arange(501) / 5000.0
    u = 0.01 * np.sin(2 * np.pi * 50 * t)[:, None] * np.ones(6)
    with pytest.raises(ModelError, match=r"measurement\.oversampling.*at least 2"):
        VirtualRig(model, oversampling=1).play(t, u)
    assert np.all(np.isfinite(VirtualRig(model, oversampling=2).play(t, u)))
