"""The closed loop (microvib campaign; microvib.loop.iteration.series_correction): convergence, the noise floor, files."""

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from microvib.cli import app
from microvib.loop.iteration import series_correction, tone_correction
from microvib.disturbance.spectrum import band_limited
from microvib.machine.rig import VirtualRig
from microvib.disturbance.spectrum import compare_tones
from microvib.disturbance.targets import ToneTable

FS = 5_000.0


def test_series_correction_converges_geometrically_on_a_linear_rig(paper_model):
    """A band-limited random record on a rig whose legs give 1 +- 3 % of the command, corrected with the design's
    response: the error shrinks by about the gains' mismatch each step."""
    gains = np.array([1.03, 0.97, 1.02, 0.98, 1.01, 0.99])
    rig = VirtualRig(paper_model.replace(damping=20.0, force_gain=gains), anti_alias_hz=1500.0)
    design = VirtualRig(paper_model.replace(damping=20.0), anti_alias_hz=1500.0)
    rng = np.random.default_rng(5)
    t = np.arange(int(2.0 * FS)) / FS
    band = (30.0, 300.0)
    envelope = np.sin(np.pi * t / t[-1])[:, None] ** 2
    reference = band_limited(rng.normal(size=(t.size, 6)), FS, band) * envelope
    reference *= 0.2 / reference.std(axis=0)
    drive = np.zeros((t.size, 6))
    errors = []
    for _ in range(4):
        measured = rig.play(t, drive)
        step = series_correction(t, drive, measured, reference, lambda f: design.response(f, FS), band=band)
        errors.append(step.max_rms_error_pct)
        drive = step.drive
    rates = np.array(errors[2:]) / np.array(errors[1:-1])
    assert errors[0] == pytest.approx(100, rel=1e-6)             # nothing played yet
    assert np.all(rates < 0.1), f"errors {errors}"                   # |1 - g| <= 3 %, plus the model's own
    assert step.trac.min() > 0.9999


def test_a_noisy_rig_converges_to_its_noise_floor_not_below(paper_model):
    """Tones on a noisy rig: the error falls to a few standard deviations of the measurement's noise and stays."""
    rig = VirtualRig(paper_model.replace(damping=20.0), anti_alias_hz=1500.0, noise_density=1e-3, seed=3)
    model = VirtualRig(paper_model.replace(damping=20.0), anti_alias_hz=1500.0)
    target = ToneTable(np.array([60.0, 180.0]), np.array([[0.2, 0.1, 0.5, 0.02, 0.02, 0.01]] * 2),
                       np.zeros((2, 6)))
    t = np.arange(int(1.0 * FS) + 1) / FS
    drive = np.zeros((t.size, 6))
    errors, floors = [], []
    for k in range(5):
        measured = dataclasses.replace(rig, seed=k).play(t, drive)     # each play its own noise
        step = tone_correction(target, t, drive, measured, model.response(target.frequencies, FS), ramp=0.1)
        errors.append(step.max_error_pct)
        floors.append(step.noise_floor_pct)
        drive = step.drive
    floor = np.mean(floors[2:])
    assert floor > 0.05                                        # the rig is noisy enough to have a floor
    assert errors[-1] < 6 * floor and errors[-2] < 6 * floor   # down to the floor...
    assert min(errors[2:]) > 0.3 * floor                       # ...not below it (the worst of 12 channels)


def test_the_noise_floor_falls_as_the_root_of_the_length_and_the_campaign_asks_for_the_length_it_needs(
        paper_model):
    """A tone's fitted amplitude in white noise has sigma sqrt(2/n): 4x the steady window, half the floor; the
    length the campaign asks for brings the floor to the tolerance over NOISE_MARGIN."""
    from microvib.campaign import NOISE_MARGIN, CampaignSettings, _needed_duration
    rig = VirtualRig(paper_model.replace(damping=20.0), anti_alias_hz=1500.0, noise_density=1e-3, seed=4)
    model = VirtualRig(paper_model.replace(damping=20.0), anti_alias_hz=1500.0)
    target = ToneTable(np.array([60.0, 180.0]), np.array([[0.2, 0.1, 0.5, 0.02, 0.02, 0.01]] * 2),
                       np.zeros((2, 6)))
    response = model.response(target.frequencies, FS)
    settings = CampaignSettings(tolerance_pct=30.0, tolerance_deg=90.0, ramp=0.1, max_duration=12.0)     # a very noisy rig

    def floor(duration, seed):
        t = np.arange(int(duration * FS) + 1) / FS
        measured = dataclasses.replace(rig, seed=seed).play(t, np.zeros((t.size, 6)))
        return t, tone_correction(target, t, np.zeros((t.size, 6)), measured, response, ramp=0.1).noise_floor_pct

    t, short = floor(0.6, 1)
    _, long = floor(1.8, 2)                            # steady 0.4 s -> 1.6 s
    assert long / short == pytest.approx(0.5, rel=0.2)
    needed = _needed_duration(t, short, settings)
    assert needed is not None and needed > 0.6
    _, achieved = floor(needed, 3)
    assert achieved == pytest.approx(settings.tolerance_pct / NOISE_MARGIN, rel=0.25)
    assert _needed_duration(np.arange(int(needed * FS) + 1) / FS, 0.5 * achieved, settings) is None
    capped = CampaignSettings(tolerance_pct=30.0, tolerance_deg=90.0, ramp=0.1, max_duration=needed / 2)
    assert _needed_duration(t, short, capped) == pytest.approx(needed / 2, abs=0.1)


@pytest.mark.slow
def test_campaign_on_the_example_rig_writes_its_files_and_stops_with_a_reason(tmp_path):
    out = tmp_path / "run"
    data = Path(__file__).resolve().parents[1] / "src" / "microvib" / "data"      # the README's walkthrough
    r = CliRunner().invoke(app, ["campaign", "--target", str(data / "example_tones.csv"), "--rig",
                                 str(data / "example_rig.toml"), "--out", str(out), "--iterations", "3"])
    assert r.exit_code == 0, r.output                                 # exit 0: the tolerance is met
    summary = json.loads((out / "summary.json").read_text())
    plays = summary["plays"]
    assert 1 <= len(plays) <= 3 and summary["stopped"].startswith("the tolerance is met")
    assert summary["final_errors"]["max_difference_pct"] <= 0.1           # the README's 0.1 % and 0.1 deg
    assert summary["final_errors"]["max_phase_error_deg"] <= 0.1
    for p in plays:
        assert (out / p["drive"]).is_file() and (out / p["measured"]).is_file()
    assert (out / summary["final_drive"]).is_file() and (out / summary["final_measured"]).is_file()
    assert plays[0]["max_difference_pct"] < 2.0                      # the calibrated model's open loop
    if len(plays) > 1:
        assert plays[1]["max_difference_pct"] < plays[0]["max_difference_pct"]
    best = next(p for p in plays if p["drive"] == summary["final_drive"])
    assert summary["final_errors"]["max_difference_pct"] == pytest.approx(best["max_difference_pct"], rel=1e-9)
    for before, after in zip(plays, plays[1:]):             # a play lengthened when its noise asked for it
        assert after["duration_s"] == pytest.approx(before["duration_s"], abs=1e-3) or "s drive" in after["note"]
    html = (out / "report.html").read_text()
    assert "Convergence" in html and "data:image/png;base64" in html and "Final errors" in html
    assert (out / "calibrated.toml").is_file() and (out / "frf.npz").is_file()
    # a finished campaign's folder is never overwritten, nor a folder of other files
    again = CliRunner().invoke(app, ["campaign", "--out", str(out)])
    assert again.exit_code != 0 and "finished campaign" in again.output
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    again = CliRunner().invoke(app, ["campaign", "--out", str(other)])
    assert again.exit_code != 0 and "new or empty folder" in again.output


def test_leakage_is_relative_to_the_largest_target_of_the_same_kind():
    """A moment channel's leakage is divided by the largest moment, not by a force."""
    target = ToneTable(np.array([100.0]), np.array([[10.0, 0.0, 0.0, 0.1, 0.0, 0.0]]), np.zeros((1, 6)))
    t = np.arange(2001) / 2000.0
    achieved = target.wrench(t)
    achieved[:, 4] += 0.001 * np.sin(2 * np.pi * 100 * t)        # 1 mN m on My
    achieved[:, 1] += 0.01 * np.sin(2 * np.pi * 100 * t)         # 10 mN on Fy
    leak = compare_tones(target, t, achieved, ramp=0.0).leakage_pct[0]
    assert leak[4] == pytest.approx(1.0, rel=1e-6)               # of 0.1 N m
    assert leak[1] == pytest.approx(0.1, rel=1e-6)               # of 10 N


def test_one_stop_rule_names_the_floor_a_divergence_and_a_stall():
    from microvib.loop.iteration import stop_reason
    assert stop_reason(0.5, None) is None and stop_reason(0.5, 1.0, 0.4) is None      # fell by more than a tenth
    assert stop_reason(0.3, 0.25, floor=0.1)[0] == "floor"                            # grew, within 4 sigma
    assert stop_reason(0.3, 0.25, floor=0.05)[0] == "diverges"
    assert stop_reason(0.95, 1.0, floor=0.05)[0] == "stalls"


def test_the_series_noise_floor_is_the_rms_error_that_the_noise_alone_gives():
    """White noise on a band-limited record: the floor read off the band's empty lines matches the RMS error
    that noise makes in the band."""
    from microvib.loop.iteration import series_noise_floor_pct
    from microvib.disturbance.spectrum import series_errors
    rng = np.random.default_rng(5)
    t = np.arange(40000) / FS
    reference = band_limited(rng.normal(size=(t.size, 6)), FS, (20.0, 100.0))
    measured = reference + 0.01 * rng.normal(size=reference.shape)
    band = (10.0, 400.0)
    floor = series_noise_floor_pct(reference, measured, FS, band)
    rms, _ = series_errors(band_limited(reference, FS, band), band_limited(measured, FS, band))
    assert floor == pytest.approx(rms.max(), rel=0.1)
    assert series_noise_floor_pct(reference, reference, FS, band) == pytest.approx(0.0, abs=1e-9)


def test_the_series_noise_floor_is_not_the_error_a_resonance_leaves_beside_the_target():
    """A record whose error holds, beside the noise, what the drive made at lines the target leaves empty (a
    mount resonance's response, ten times the noise): the floor, read where the drive has nothing, is the
    noise's alone, while the target's empty lines would have taken the resonance for noise."""
    from microvib.loop.iteration import series_noise_floor_pct
    from microvib.disturbance.spectrum import series_errors
    rng = np.random.default_rng(6)
    t = np.arange(40000) / FS
    reference = band_limited(rng.normal(size=(t.size, 6)), FS, (20.0, 100.0))
    drive = band_limited(rng.normal(size=(t.size, 6)), FS, (20.0, 200.0))
    resonance = 0.1 * band_limited(rng.normal(size=(t.size, 6)), FS, (150.0, 200.0))   # beside the target
    noise = 0.01 * rng.normal(size=reference.shape)
    band = (10.0, 400.0)
    floor = series_noise_floor_pct(reference, reference + resonance + noise, FS, band, drive=drive)
    rms, _ = series_errors(band_limited(reference, FS, band), band_limited(reference + noise, FS, band))
    assert floor == pytest.approx(rms.max(), rel=0.15)
    assert series_noise_floor_pct(reference, reference + resonance + noise, FS, band) > 3 * floor


@pytest.mark.slow
def test_campaign_on_a_machine_driven_by_amplifier_commands(tmp_path):
    """A design with voice coils and current amplifiers: the loop excites, calibrates the force constants,
    plans amplifier commands on the calibrated model and meets the tolerance on a drawn rig."""
    from importlib import resources

    from microvib.files.model_file import default_model_text, load_model
    design = tmp_path / "design.toml"
    design.write_text(default_model_text() + "\n[actuators]\nforce_constant = [12.0, 12.0, 12.0, 12.0, 12.0, 12.0]\n"
                      "resistance = 3.2\ninductance = 2.5e-3\namplifier = \"current\"\namplifier_gain = 2.0\n"
                      "current_bandwidth = 3000.0\n")
    tolerances = resources.files("microvib.data").joinpath("example_tolerances.toml")
    runner = CliRunner()
    rig = tmp_path / "rig.toml"
    assert runner.invoke(app, ["rig", "draw", "--tolerances", str(tolerances), "--seed", "7", "--config",
                               str(design), "--out", str(rig)]).exit_code == 0
    out = tmp_path / "run"
    r = runner.invoke(app, ["campaign", "--config", str(design), "--rig", str(rig), "--out", str(out),
                            "--iterations", "3"])
    assert r.exit_code == 0, r.output
    summary = json.loads((out / "summary.json").read_text())
    assert (out / summary["final_drive"]).read_text().startswith("time,u1,u2,u3,u4,u5,u6\n")
    assert summary["plays"][0]["max_difference_pct"] < 0.5                 # the calibrated open loop
    assert summary["final_errors"]["max_difference_pct"] <= 0.1 and summary["final_errors"]["max_phase_error_deg"] <= 0.1
    drawn = load_model(rig).simulator.actuators.force_constant
    fitted = load_model(out / "calibrated.toml").simulator.actuators.force_constant
    assert np.max(np.abs(fitted - drawn)) < np.max(np.abs(12.0 - drawn))    # closer to the machine than the design


@pytest.mark.slow
def test_a_run_up_campaign_reports_what_compare_reports_of_its_best_play(tmp_path):
    """The campaign's final series errors and order tracking are those `compare` gives of the kept play."""
    from importlib import resources
    text = resources.files("microvib.data").joinpath("ithaco_e_wheel_run_up.toml").read_text()
    wheel = tmp_path / "run_up.toml"
    wheel.write_text(text.replace("duration = 20.0", "duration = 3.0"))
    out = tmp_path / "run"
    r = CliRunner().invoke(app, ["campaign", "--out", str(out), "--target", str(wheel), "--iterations", "1"])
    summary = json.loads((out / "summary.json").read_text())
    met = summary["stopped"].startswith("the tolerance is met")
    assert r.exit_code == (0 if met else 3), r.output                # 3: the plays ended short of the tolerance
    orders = summary["final_order_tracking"]
    assert 0 < orders["max_abs_amplitude_error_pct"] < 2.0            # the calibrated open loop, order by order
    measured = out / summary["final_measured"]
    measured.with_suffix(".json").write_text(json.dumps({"ramp_s": summary["settings"]["ramp"]}))
    band = [str(b) for b in summary["final_errors"]["band_hz"]]
    r = CliRunner().invoke(app, ["compare", "--wrench", str(measured), "--target", str(wheel), "--json",
                                 "--band", *band])
    assert r.exit_code == 0, r.output
    compared = json.loads(r.stdout)
    assert compared["max_rms_error_pct"] == pytest.approx(summary["final_errors"]["max_rms_error_pct"], rel=1e-9)
    assert compared["order_tracking"]["max_abs_amplitude_error_pct"] == pytest.approx(
        orders["max_abs_amplitude_error_pct"], rel=1e-9)


@pytest.mark.slow
def test_a_campaign_without_its_report_writes_the_same_summary_and_no_report(tmp_path):
    """``run_campaign(..., report=False)`` (a script that reads only the summary, as the docs' zoo): the same
    plays and ``summary.json`` to the byte as with the report, and no ``report.html``."""
    from importlib import resources

    from microvib.campaign import CampaignSettings, run_campaign
    from microvib.files import declared_chain, load_model, load_rig, read_target
    from microvib.machine.rig_player import RigPlayer
    data = resources.files("microvib.data")
    rig = load_rig(data / "example_rig.toml")
    design = load_model()
    target = read_target(data / "table4_tones.csv", design.simulator.mount_point)
    settings = dataclasses.replace(CampaignSettings(), iterations=1)
    chain = declared_chain(rig.model.values["measurement"])
    for name, report in (("with", True), ("without", False)):
        run_campaign(tmp_path / name, design, RigPlayer(rig.rig), target, chain_table=chain, settings=settings,
                     progress=lambda m: None, report=report)
    assert (tmp_path / "with" / "report.html").is_file() and not (tmp_path / "without" / "report.html").exists()
    assert (tmp_path / "with" / "summary.json").read_bytes() == (tmp_path / "without" / "summary.json").read_bytes()
