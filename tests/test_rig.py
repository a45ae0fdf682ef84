"""The virtual test rig (microvib.machine.rig): hold, front end, noise, saturation, blocks, and the machine as built."""

import dataclasses
import json

import numpy as np
import pytest
from typer.testing import CliRunner

from microvib.cli import app
from microvib.machine.drive_path import DrivePath
from microvib.machine.rig import VirtualRig
from microvib.mechanics.simulation import DriveSignal, simulate
from microvib.mechanics.small_motion import frequency_response
from microvib.disturbance.spectrum import extract_tones

FS = 5000.0


def _tone_drive(f, duration=1.0, leg_amplitudes=(0.1, 0, 0, 0, 0, 0)):
    t = np.arange(int(duration * FS) + 1) / FS
    envelope = np.sin(np.pi * t / t[-1]) ** 2
    return t, np.sin(2 * np.pi * f * t)[:, None] * envelope[:, None] * np.asarray(leg_amplitudes)


def _steady_tone_drive(f, duration=2.0, leg_amplitudes=(0.1, 0, 0, 0, 0, 0)):
    """A tone under 0.2 s linear ramps: steady over the middle, where a fit sees no envelope."""
    t = np.arange(int(duration * FS) + 1) / FS
    envelope = np.clip(np.minimum(t, t[-1] - t) / 0.2, 0, 1)
    return t, np.sin(2 * np.pi * f * t)[:, None] * envelope[:, None] * np.asarray(leg_amplitudes)


def test_the_hold_shows_as_sinc_and_half_a_sample_behind_the_anti_alias_filter(paper_model):
    """Measured tone over the smooth drive's wrench tone = the hold's sinc(f/fs) exp(-i pi f/fs) times the
    continuous anti-alias filter's response (2e-7 measured)."""
    f = 130.0
    t, drive = _steady_tone_drive(f)
    rig = VirtualRig(paper_model, anti_alias_hz=1000.0, anti_alias_order=8, oversampling=4)
    measured = rig.run(t, drive).measured
    smooth = simulate(paper_model, DriveSignal(t, drive), t, substeps=4).wrench
    window = (0.5, 1.5)
    ratio = (extract_tones(t, measured, [f], window) / extract_tones(t, smooth, [f], window))[0, :3]
    filt = rig._chains(FS)[0].analog_response([f])[0, 0]
    expected = np.sinc(f / FS) * np.exp(-1j * np.pi * f / FS) * filt
    assert np.all(np.abs(ratio / expected - 1) < 1e-5)
    assert np.all(np.abs(np.angle(ratio / filt) + np.pi * f / FS) < 1e-5)


@pytest.mark.parametrize("path", [DrivePath("none"), DrivePath("none", 1.3e-3), DrivePath("zoh", 5e-4)])
def test_the_drive_paths_hold_and_delay_show_as_the_paths_response(paper_model, path):
    """A smooth DAC (no hold), a delay of 6.5 samples, a hold late by two and a half samples: the measured tones
    over the smooth drive's are DrivePath.response times the filter's, to 3e-4 (measured: 1.4e-4 for the
    delayed spline, read half-way between samples where its interpolation error is largest; 2e-7 else)."""
    f = 130.0
    t, drive = _steady_tone_drive(f)
    rig = VirtualRig(paper_model, anti_alias_hz=1000.0, oversampling=4, path=path)
    smooth = simulate(paper_model, DriveSignal(t, drive), t, substeps=4).wrench
    window = (0.5, 1.5)
    ratio = (extract_tones(t, rig.run(t, drive).measured, [f], window) / extract_tones(t, smooth, [f], window))[0, :3]
    expected = path.response(f, FS) * rig._chains(FS)[0].analog_response([f])[0, 0]
    assert np.all(np.abs(ratio / expected - 1) < 3e-4)


def test_the_rig_refuses_a_drive_path_that_plays_early(paper_model):
    from microvib.errors import ModelError
    t, drive = _tone_drive(100.0, duration=0.1)
    with pytest.raises(ModelError, match="drive.delay"):
        VirtualRig(paper_model, path=DrivePath("none", -1e-4)).run(t, drive)


def test_a_mount_resonance_shows_in_the_measured_wrench_as_its_transmission(paper_model):
    """A mount resonance at 300 Hz between machine and transducer: the measured tone is the mount's
    second-order transmission times the rest (1e-5; a smooth DAC, so that no image of a hold aliases onto the
    tone through the rigid mount's filter, as 0.24 % does with a hold at this rate)."""
    t, drive = _steady_tone_drive(250.0)
    common = dict(anti_alias_hz=2000.0, oversampling=4, path=DrivePath("none"))
    window = (0.5, 1.5)
    rigid = extract_tones(t, VirtualRig(paper_model, **common).run(t, drive).measured, [250.0], window)[0, :3]
    mounted = VirtualRig(paper_model, mount_frequency=300.0, mount_damping_ratio=0.05, **common)
    ratio = extract_tones(t, mounted.run(t, drive).measured, [250.0], window)[0, :3] / rigid
    expected = mounted._chains(FS)[0].mount_response([250.0])[0]
    assert abs(expected) > 2                                      # near the resonance: amplified
    assert np.all(np.abs(ratio / expected - 1) < 1e-5)


def test_a_stiffer_machine_changes_the_measured_tones_as_the_linear_response_predicts(paper_model):
    f = 60.0
    t, drive = _tone_drive(f, leg_amplitudes=(0.1, -0.05, 0.02, 0.0, 0.07, -0.03))
    built = paper_model.replace(stiffness=1.1 * paper_model.stiffness)
    common = dict(anti_alias_hz=1000.0, oversampling=4)
    window = (0.3, 0.7)
    design_tone = extract_tones(t, VirtualRig(paper_model, **common).run(t, drive).measured, [f], window)[0]
    built_tone = extract_tones(t, VirtualRig(built, **common).run(t, drive).measured, [f], window)[0]
    phasor = np.array([0.1, -0.05, 0.02, 0.0, 0.07, -0.03])           # sin(wt) = Im(e^{iwt}): the leg-force phasor
    predicted = (frequency_response(built, [f])[0] @ phasor) / (frequency_response(paper_model, [f])[0] @ phasor)
    big = np.abs(design_tone) > 0.05 * np.abs(design_tone).max()
    np.testing.assert_allclose((built_tone / design_tone)[big], predicted[big], rtol=2e-4)
    assert np.max(np.abs(predicted[big] - 1)) > 0.01          # the change is there to be seen


def test_measured_noise_has_the_specified_density(paper_model):
    from scipy import signal
    t = np.arange(2**16) / FS
    rig = VirtualRig(paper_model, noise_density=[1e-3, 2e-3, 1e-3, 1e-4, 1e-4, 5e-5], oversampling=1, seed=9)
    noise = rig.run(t, np.zeros((t.size, 6))).measured
    f, psd = signal.welch(noise, fs=FS, nperseg=2048, axis=0)
    band = (f > 10) & (f < 0.45 * FS)
    np.testing.assert_allclose(psd[band].mean(axis=0), np.array([1e-3, 2e-3, 1e-3, 1e-4, 1e-4, 5e-5]) ** 2,
                               rtol=0.10)


def test_playing_in_blocks_is_playing_whole(paper_model):
    from microvib.machine.plate import ForcePlate
    t, drive = _tone_drive(200.0, duration=0.4)
    rig = VirtualRig(paper_model, ForcePlate(0.12, 0.2, 0.045), natural_frequency=1800.0, damping_ratio=0.05,
                     noise_density=1e-4, anti_alias_hz=2000.0, latency=4e-4, oversampling=4, seed=5)
    _blocks_equal_whole(rig, t, drive)
    for path in (DrivePath("none", 0.0803), DrivePath("zoh", 0.0711)):         # delays longer than a block
        _blocks_equal_whole(dataclasses.replace(rig, path=path, mount_frequency=500.0), t, drive)


def _blocks_equal_whole(rig, t, drive):
    whole = rig.run(t, drive)
    pieces = list(rig.run_blocks((t[s:s + 333], drive[s:s + 333]) for s in range(0, t.size, 333)))
    measured = np.concatenate([p.measured for p in pieces])
    np.testing.assert_allclose(measured, whole.measured, rtol=0, atol=1e-9 * np.abs(whole.measured).max())
    np.testing.assert_allclose(np.concatenate([p.raw for p in pieces]), whole.raw, rtol=0,
                               atol=1e-9 * np.abs(whole.raw).max())


def test_actuators_saturate_and_the_run_says_so(paper_model):
    t, drive = _tone_drive(100.0, duration=0.2)
    rig = VirtualRig(paper_model.replace(max_force=0.05))
    run = rig.run(t, drive)
    assert run.saturated_samples == int(np.count_nonzero(np.abs(drive) > 0.05)) > 0
    unclipped = VirtualRig(paper_model).run(t, np.clip(drive, -0.05, 0.05))
    np.testing.assert_array_equal(run.measured, unclipped.measured)


def test_rig_run_command_gives_the_same_bytes_for_the_same_inputs(tmp_path):
    from importlib import resources
    rig = resources.files("microvib.data").joinpath("example_rig.toml")
    runner = CliRunner()
    drive = tmp_path / "d.npy"
    assert runner.invoke(app, ["plan", "--duration", "0.2", "--ramp", "0.05", "--out", str(drive)]).exit_code == 0
    for name in ("a", "b"):
        r = runner.invoke(app, ["rig", "run", "--rig", str(rig), "--drive", str(drive), "--out",
                                str(tmp_path / f"{name}.csv"), "--raw", str(tmp_path / f"{name}_raw.npy")])
        assert r.exit_code == 0, r.output
    assert (tmp_path / "a.csv").read_bytes() == (tmp_path / "b.csv").read_bytes()
    assert (tmp_path / "a_raw.npy").read_bytes() == (tmp_path / "b_raw.npy").read_bytes()
    meta = json.loads((tmp_path / "a.json").read_text())
    assert meta["engine"] == "virtual rig" and meta["latency_samples"] == 2 and meta["seed"] == 1
    r = runner.invoke(app, ["compare", "--wrench", str(tmp_path / "a.csv"), "--json"])
    summary = json.loads(r.stdout[r.stdout.index("{"):])
    assert summary["max_difference_pct"] > 0.5            # the machine is not its model: open loop is off


def test_rig_run_fidelity_is_told_kept_and_checked(tmp_path):
    """``--fidelity`` (and the file's ``fidelity``): the machine played and its estimated error in the message
    and the sidecar; the second-order machine's estimate far under the linear one's; a bad value named."""
    from importlib import resources
    rig = resources.files("microvib.data").joinpath("example_rig.toml")
    runner = CliRunner()
    drive = tmp_path / "d.npy"
    assert runner.invoke(app, ["plan", "--duration", "0.2", "--ramp", "0.05", "--out", str(drive)]).exit_code == 0
    errors = {}
    for fidelity, told in (("linear", "linear about its pose ("), ("second-order", "second-order correction"),
                           ("nonlinear", "nonlinear (the full dynamics)")):
        r = runner.invoke(app, ["rig", "run", "--rig", str(rig), "--drive", str(drive), "--out",
                                str(tmp_path / f"{fidelity}.csv"), "--fidelity", fidelity])
        assert r.exit_code == 0 and told in r.output, r.output
        meta = json.loads((tmp_path / f"{fidelity}.json").read_text())
        assert meta["fidelity"] == fidelity
        errors[fidelity] = meta["linearisation_error"]
    assert errors["nonlinear"] is None and 0 < errors["second-order"] < 1e-3 * errors["linear"]
    r = runner.invoke(app, ["rig", "run", "--rig", str(rig), "--drive", str(drive), "--out",
                            str(tmp_path / "x.csv"), "--fidelity", "quadratic"])
    assert r.exit_code != 0 and "--fidelity" in r.output and "second-order" in r.output
    assert not (tmp_path / "x.csv").exists()
    bad = tmp_path / "rig.toml"
    bad.write_text(rig.read_text().replace('[measurement]\n', '[measurement]\nfidelity = "fast"\n'))
    r = runner.invoke(app, ["rig", "run", "--rig", str(bad), "--drive", str(drive), "--out", str(tmp_path / "y.csv")])
    assert r.exit_code != 0 and "measurement.fidelity" in r.output


@pytest.mark.parametrize("edit,field", [('kind = "plate"', "measurement.plate"), ("noise = 1.0", "measurement.noise"),
                                        ("anti_alias_hz = -5.0", "measurement.anti_alias_hz"),
                                        ("sensitivity = [0.1, 0.2]", "measurement.sensitivity")])
def test_bad_rig_files_name_the_key(tmp_path, edit, field):
    from microvib.files.model_file import default_model_text
    from microvib.files.rig_file import load_rig
    from microvib.errors import ModelError
    path = tmp_path / "rig.toml"
    path.write_text(default_model_text() + "\n[measurement]\n" + edit + "\n")
    with pytest.raises(ModelError) as info:
        load_rig(path)
    assert info.value.field == field and str(path) in str(info.value)


def test_rig_draw_gives_a_machine_within_the_tolerances_and_the_same_one_for_the_same_seed(tmp_path, paper_model):
    from importlib import resources

    from microvib.files.rig_file import load_rig
    tolerances = resources.files("microvib.data").joinpath("example_tolerances.toml")
    runner = CliRunner()
    for name, seed in (("a", 5), ("b", 5), ("c", 6)):
        r = runner.invoke(app, ["rig", "draw", "--tolerances", str(tolerances), "--seed", str(seed),
                                "--out", str(tmp_path / f"{name}.toml")])
        assert r.exit_code == 0, r.output
    assert (tmp_path / "a.toml").read_text() == (tmp_path / "b.toml").read_text()
    assert (tmp_path / "a.toml").read_text() != (tmp_path / "c.toml").read_text()
    rig = load_rig(tmp_path / "a.toml").rig
    built = rig.machine
    offsets = np.linalg.norm(built.base_joints - paper_model.base_joints, axis=1)
    np.testing.assert_allclose(offsets, 0.5e-3, rtol=1e-9)
    assert abs(built.platform_mass / paper_model.platform_mass - 1) <= 0.05
    assert abs(built.stiffness / paper_model.stiffness - 1) <= 0.10
    assert 0 <= built.damping <= 5.0
    assert np.all(np.abs(np.asarray(rig.machine.force_gain) - 1) <= 0.03) and np.ptp(rig.machine.force_gain) > 0
    assert rig.plate is not None and np.all(np.abs(rig.sensitivity_error) <= 0.01)


def test_rig_draw_refuses_unknown_tolerances(tmp_path):
    bad = tmp_path / "t.toml"
    bad.write_text("[tolerances]\njoint = 1e-3\n")
    r = CliRunner().invoke(app, ["rig", "draw", "--tolerances", str(bad), "--seed", "1", "--out", str(tmp_path / "r.toml")])
    assert r.exit_code == 2 and "tolerances.joint" in r.output and not (tmp_path / "r.toml").exists()


def test_a_drawn_rig_keeps_the_designs_coils_with_their_force_constants_spread(tmp_path):
    from importlib import resources

    from microvib.files.model_file import default_model_text, load_model

    from microvib.files.rig_file import draw_rig_text, load_rig
    design = tmp_path / "design.toml"
    design.write_text(default_model_text() + '\n[actuators]\nforce_constant = 12.0\nresistance = 3.2\n'
                      'inductance = 2.5e-3\namplifier = "voltage"\namplifier_gain = 10.0\nmax_voltage = 40.0\n')
    rig_file = tmp_path / "rig.toml"
    rig_file.write_text(draw_rig_text(load_model(design), resources.files("microvib.data").joinpath(
        "example_tolerances.toml"), seed=2))
    rig = load_rig(rig_file).rig
    K = rig.machine.actuators.force_constant
    assert np.all(np.abs(K / 12.0 - 1) <= 0.03) and np.ptp(K) > 0 and rig.machine.actuators.max_voltage == 40.0
    assert np.all(np.asarray(rig.machine.force_gain) == 1.0)


def test_the_noise_of_a_play_changes_with_the_drive_but_not_for_the_same_drive(tmp_path):
    """Hardware noise differs from play to play; the CLI draws it from the rig's seed and the drive's hash."""
    from importlib import resources
    rig = resources.files("microvib.data").joinpath("example_rig.toml")
    runner = CliRunner()
    for name, duration in (("a", "0.1"), ("b", "0.12")):
        assert runner.invoke(app, ["plan", "--duration", duration, "--ramp", "0.02", "--out",
                                   str(tmp_path / f"{name}.npy")]).exit_code == 0
        assert runner.invoke(app, ["rig", "run", "--rig", str(rig), "--drive", str(tmp_path / f"{name}.npy"),
                                   "--out", str(tmp_path / f"{name}_m.npy")]).exit_code == 0
    seeds = [json.loads((tmp_path / f"{n}_m.json").read_text())["noise_seed"] for n in "ab"]
    assert seeds[0] != seeds[1]


def test_rig_draw_moves_the_centroid_and_the_chains_resonance_when_the_tolerances_ask(tmp_path, paper_model):
    """platform_com, natural_frequency and damping_ratio (also the calibration's priors) are drawn after the
    other keys, so a file without them draws the same machine as before."""
    from importlib import resources

    from microvib.files.rig_file import load_rig
    base = resources.files("microvib.data").joinpath("example_tolerances.toml").read_text()
    more = base.replace("sensitivity = 0.01 ", "sensitivity = 0.01\nplatform_com = 2e-3\n"
                        "natural_frequency = 0.1\ndamping_ratio = 0.5\n", 1)
    assert more != base
    (tmp_path / "base.toml").write_text(base)
    (tmp_path / "more.toml").write_text(more)
    runner = CliRunner()
    for name in ("base", "more"):
        r = runner.invoke(app, ["rig", "draw", "--tolerances", str(tmp_path / f"{name}.toml"), "--seed", "5",
                                "--out", str(tmp_path / f"rig_{name}.toml")])
        assert r.exit_code == 0, r.output
    a, b = (load_rig(tmp_path / f"rig_{n}.toml").rig for n in ("base", "more"))
    np.testing.assert_array_equal(a.machine.base_joints, b.machine.base_joints)      # the same draws before
    np.testing.assert_array_equal(a.sensitivity_error, b.sensitivity_error)
    np.testing.assert_allclose(np.linalg.norm(b.machine.platform_com - paper_model.platform_com), 2e-3, rtol=1e-9)
    assert np.all(a.machine.platform_com == paper_model.platform_com)
    assert 0 < abs(np.mean(b.natural_frequency) / 3000.0 - 1) <= 0.1
    assert 0 < abs(np.mean(b.damping_ratio) / 0.05 - 1) <= 0.5
    bad = tmp_path / "bad.toml"
    bad.write_text("[tolerances]\nnatural_frequency = 0.1\n")
    r = runner.invoke(app, ["rig", "draw", "--tolerances", str(bad), "--seed", "1", "--out", str(tmp_path / "x.toml")])
    assert r.exit_code != 0 and "tolerances.natural_frequency" in r.output


@pytest.mark.parametrize("hold", ["zoh", "none"])
def test_the_rigs_chain_is_the_continuous_sensor_sampled_at_the_adc(paper_model, hold):
    """A 1.5 kHz sensor resonance, a 610 Hz tone at 20 kHz: the measured tone over the machine's own wrench
    tone is the path's response times the continuous H(s) = wn^2 / (s^2 + 2 zeta wn s + wn^2), within 0.1 %
    (measured: 2.9e-5 with the hold, whose jumps are integrated exactly, and 1.9e-4 without, the linear
    interpolation's loss between fine samples, (pi f / 80 kHz)^2 / 3). It was 2.4 % when the chain was
    discretised at the fine rate and fed each fine interval's mean."""
    fs, f = 20_000.0, 610.0
    t = np.arange(int(0.6 * fs) + 1) / fs
    envelope = np.clip(np.minimum(t, t[-1] - t) / 0.1, 0, 1)[:, None]
    drive = np.sin(2 * np.pi * f * t)[:, None] * envelope * np.array([0.2, -0.1, 0.05, 0.0, 0.1, 0.0])
    path = DrivePath(hold)
    rig = VirtualRig(paper_model, natural_frequency=1500.0, damping_ratio=0.05, oversampling=4, path=path)
    window = (0.15, 0.45)
    smooth = simulate(paper_model, DriveSignal(t, drive), t, substeps=4).wrench
    ratio = extract_tones(t, rig.run(t, drive).measured, [f], window)[0] / extract_tones(t, smooth, [f], window)[0]
    wn, s = 2 * np.pi * 1500.0, 2j * np.pi * f
    expected = path.response(f, fs) * wn**2 / (s**2 + 0.1 * wn * s + wn**2)
    big = np.abs(extract_tones(t, smooth, [f], window)[0]) > 0.05 * np.abs(extract_tones(t, smooth, [f], window)).max()
    assert np.all(np.abs(ratio[big] / expected - 1) < 1e-3)


def test_a_leg_driven_past_its_stroke_hits_its_end_stop_and_the_wrench_shows_it(paper_model):
    """A leg pushed to 1.6 times its stroke by a slow force: with the end stop the stroke stays within the stop
    (its compliance, 1/1000 of the membranes', lets it 0.3 % past), the run counts the contact, and the base
    wrench departs from the stop-less machine's only while the leg is on the stop; a drive within the stroke
    is played alike with and without stops."""
    from microvib.mechanics.compiled import leg_motion
    fs, T = 2000.0, 2.0
    time = np.arange(int(T * fs) + 1) / fs
    stop = 0.2e-3
    k = paper_model.stiffness
    push = 1.6 * stop * k * np.sin(np.pi * time / T) ** 2        # rest to rest, the leg's static stroke 1.6 s
    drive = np.zeros((time.size, 6))
    drive[:, 0] = push
    stopped = VirtualRig(paper_model.replace(max_stroke=stop))
    free = VirtualRig(paper_model, fidelity="nonlinear")     # the same integrator as the stopped one's (auto
    a, b = stopped.run(time, drive), free.run(time, drive)   # would play this stop-less motion second-order)
    assert a.end_stop_steps > 0 and b.end_stop_steps == 0
    motion = simulate(paper_model.replace(max_stroke=stop), DriveSignal(time, drive), time)
    free_stroke = leg_motion(paper_model, motion.pose, motion.twist)[0][:, 0]
    assert free_stroke.max() > 1.5 * stop                          # the free machine goes past the stop
    gap = np.abs(a.measured - b.measured).max(axis=1)
    on_stop = free_stroke > stop
    assert gap[~on_stop & (time < 0.3)].max() < 1e-9 * np.abs(b.measured).max()   # alike before the contact
    assert gap[on_stop].max() > 0.1 * np.abs(b.measured).max()     # the stop holds the leg: another wrench
    from microvib.mechanics.compiled import FixedStepState, integrate_fixed_step
    carry = FixedStepState()
    carry.end_stop[:] = (stop, 1000.0 * k)
    half = np.interp(np.arange(2 * (time.size - 1) * 4 + 1) / (8 * fs), time, push)
    forces = np.zeros((half.size, 6))
    forces[:, 0] = half
    state = integrate_fixed_step(paper_model, np.zeros(12), forces, 1 / (4 * fs), 4, carry=carry)[0]
    held = leg_motion(paper_model, state[:, :6], state[:, 6:])[0][:, 0]
    assert stop < held.max() < 1.01 * stop                         # on the stop (measured 0.32 % past it)
    within = VirtualRig(paper_model.replace(max_stroke=10 * stop), fidelity="nonlinear")
    c = within.run(time, drive)
    assert c.end_stop_steps == 0 and np.array_equal(c.measured, b.measured)
