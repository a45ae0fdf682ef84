"""The loop in the library (microvib.loop): safe steps, steps back, the design's plan, and whole loops on
machines the loop was not built from (another drive path, a mount resonance, the MuJoCo engine)."""

import dataclasses

import numpy as np
import pytest

from microvib.files.model_file import load_model

from microvib.files.rig_file import model_rig
from microvib.machine.drive_path import DrivePath
from microvib.loop.iteration import safe_gains, tone_correction
from microvib.loop.closed_loop import ClosedLoop, LoopSettings, planned_correction
from microvib.machine.rig import VirtualRig
from microvib.machine.rig_player import RigPlayer
from microvib.disturbance.spectrum import compare_series
from microvib.disturbance.targets import ToneTable

FS = 5000.0


def test_a_lines_share_of_the_gain_falls_with_its_uncertainty_to_none_past_90_degrees():
    e = np.array([0.0, 0.1, 1.0, np.sqrt(2), 3.0, np.nan])
    np.testing.assert_allclose(safe_gains(e), [1.0, 0.995, 0.5, 0.0, 0.0, 0.0])


def _tone_case(rotation_deg):
    """A linear 'machine' H and a model of it rotated by ``rotation_deg`` at both tones."""
    rng = np.random.default_rng(2)
    target = ToneTable(np.array([80.0, 210.0]), np.abs(rng.normal(size=(2, 6))) * 0.2, np.zeros((2, 6)))
    H = np.stack([np.eye(6) + 0.2 * rng.normal(size=(6, 6)) for _ in range(2)]).astype(complex)
    t = np.arange(int(1.0 * FS) + 1) / FS
    return target, H, H * np.exp(1j * np.radians(rotation_deg)), t


def _play(H, target, t, drive):
    """What the linear machine measures of a drive: H times the drive's phasors, as tones."""
    from microvib.loop.iteration import ramped_tones
    from microvib.disturbance.spectrum import extract_tones
    D = extract_tones(t, drive, target.frequencies, (0.1, t[-1] - 0.1))
    return ramped_tones(target.frequencies, np.einsum("kij,kj->ki", H, D), t, 0.05)


def test_a_step_whose_response_is_70_degrees_off_diverges_at_full_gain_and_converges_at_its_share():
    """|1 - e^{i 70 deg}| = 1.15: the plain step grows the error; with the share cos(70 deg) = 1 - e^2/2 it
    leaves sin(70 deg) = 0.94 of it."""
    target, H, model, t = _tone_case(70.0)
    e = 2 * np.sin(np.radians(35.0))
    for shares, grows in ((None, True), (safe_gains([e, e]), False)):
        drive = np.zeros((t.size, 6))
        errors = []
        for _ in range(4):
            measured = _play(H, target, t, drive)
            step = tone_correction(target, t, drive, measured, model, ramp=0.05, tone_gains=shares)
            errors.append(step.max_error_pct)
            drive = step.drive
        assert (errors[-1] > errors[1]) == grows, errors


def test_a_step_takes_only_what_of_the_error_is_above_the_noise():
    """A measurement that is the target plus noise: the shrunk step corrects next to nothing (the noise would
    go into the drive), the plain step the whole noise."""
    target, H, _, t = _tone_case(0.0)
    rng = np.random.default_rng(7)
    drive = np.zeros((t.size, 6))
    measured = target.wrench(t) + 0.01 * rng.normal(size=(t.size, 6))
    plain = tone_correction(target, t, drive, measured, H, ramp=0.05)
    shrunk = tone_correction(target, t, drive, measured, H, ramp=0.05, shrink=True)
    assert np.linalg.norm(shrunk.step_phasors) < 0.3 * np.linalg.norm(plain.step_phasors)


def test_a_planned_correction_removes_a_linear_error_in_one_step_modes_included(paper_model):
    """A series through the suspension modes (a chirp 2-40 Hz, the modes ringing past the record's end) on a rig
    whose legs give 1 +- 4 % of the command: corrected by the exact plan of its error on the rig itself, the
    error falls by more than 100 times in one step (measured: 900), where a line-by-line step would grow it at
    the modes."""
    from microvib.planning import plan_exact
    from microvib.disturbance.targets import SampledTarget
    rig = VirtualRig(paper_model.replace(damping=1.0, force_gain=np.array([1.04, 0.97, 1.02, 0.96, 1.03, 0.99])),
                     anti_alias_hz=1500.0, path=DrivePath("none"))
    t = np.arange(int(4.0 * FS) + 1) / FS
    phase = 2 * np.pi * (2.0 * t + 0.5 * (38.0 / 4.0) * t**2)
    envelope = np.clip(np.minimum(t, t[-1] - t) / 0.2, 0, 1)
    reference = (envelope * np.sin(phase))[:, None] * np.array([0.02, 0.01, 0.03, 0.002, 0.002, 0.001])
    design = dataclasses.replace(rig, machine=paper_model.replace(damping=1.0))
    plan = plan_exact(design.machine, SampledTarget(t, reference), sample_rate=FS, duration=t[-1], ramp=0.1)
    drive = plan.leg_forces
    band = (1.0, 60.0)
    before = compare_series(t, reference, rig.play(t, drive), band=band, ramp=0.1).rms_error_pct.max()
    drive = drive + planned_correction(rig, t, drive, rig.play(t, drive), reference, band=band, ramp=0.1)
    after = compare_series(t, reference, rig.play(t, drive), band=band, ramp=0.1).rms_error_pct.max()
    assert before > 1.0 and after < before / 100, (before, after)


class _Glitching:
    """A player that adds a 5 % error to one play (a gust on the test stand), and counts plays."""

    def __init__(self, player, bad: int):
        self.player, self.bad, self.count = player, bad, 0

    def play(self, time, drive):
        self.count += 1
        measured = self.player.play(time, drive)
        if self.count == self.bad:
            measured = measured * 1.05
        return measured


def _drawn(seed, **changes):
    from importlib import resources

    from microvib.files.rig_file import draw_rig_text, load_rig
    import tempfile
    from pathlib import Path
    text = draw_rig_text(load_model(), resources.files("microvib.data").joinpath("example_tolerances.toml"), seed)
    path = Path(tempfile.mkdtemp()) / "rig.toml"
    path.write_text(text)
    loaded = load_rig(path)
    return dataclasses.replace(loaded.rig, **changes), loaded.model.values["measurement"]


def _design_rig(declared):
    from microvib.files.rig_file import declared_chain
    return model_rig(load_model(), declared_chain(declared))


@pytest.mark.slow
def test_a_play_that_came_out_worse_is_stepped_back_and_the_best_is_kept():
    """The second play of the target comes back 5 % off: the loop does not step from it, it replays half its
    step, and its result is never that play."""
    from microvib.files import default_target
    rig, declared = _drawn(11)
    player = _Glitching(RigPlayer(rig), bad=3)        # the excitation, the plan, then the glitch
    loop = ClosedLoop(_design_rig(declared), player, default_target(), LoopSettings(iterations=4, tolerance_pct=1e-4,
                                                                                    tolerance_deg=1e-4, refit=False))
    result = loop.run()
    kinds = [p.kind for p in result.plays]
    assert kinds[2] == "step back", kinds
    assert result.best.index != 2 and result.best.error < result.plays[1].error


@pytest.mark.slow
def test_a_machine_outside_its_tolerances_is_not_planned_on_and_the_result_is_never_worse_than_the_designs():
    """Stiffness +60 %, platform mass -30 %: the calibration is not credible, the loop plays the design's own
    plan first and steps with the identified response; no play it keeps is worse than that plan."""
    from microvib.files import default_target
    rig, declared = _drawn(12)
    machine = rig.machine.replace(stiffness=1.6 * rig.machine.stiffness, platform_mass=0.7 * rig.machine.platform_mass)
    rig = dataclasses.replace(rig, machine=machine)
    result = ClosedLoop(_design_rig(declared), RigPlayer(rig), default_target(), LoopSettings(iterations=3)).run()
    assert not result.trusted and not result.calibration.credible
    assert result.plays[0].kind == "design plan"
    assert result.best.error <= result.plays[0].error


def _zoo_case(kind):
    """Machines the loop was not built from: drawn as built, each with a drive path or a mount it is not told."""
    if kind == "no hold, 1.2 ms":
        return _drawn(21, path=DrivePath("none", 1.2e-3))
    if kind == "mount at 180 Hz":
        return _drawn(22, mount_frequency=180.0, mount_damping_ratio=0.04)
    if kind == "hold, 0.55 ms":
        return _drawn(23, path=DrivePath("zoh", 0.55e-3))
    raise ValueError(kind)


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["no hold, 1.2 ms", "mount at 180 Hz", "hold, 0.55 ms"])
def test_table4_on_machines_with_another_drive_path_or_a_mount_within_a_tenth_in_four_plays(kind):
    from microvib.files import default_target
    rig, declared = _zoo_case(kind)
    result = ClosedLoop(_design_rig(declared), RigPlayer(rig), default_target(), LoopSettings(iterations=4)).run()
    best = result.best.errors
    assert result.trusted, result.calibration.verdict()
    assert best["max_difference_pct"] <= 0.1 and best["max_phase_error_deg"] <= 0.1, result.stopped
    assert len(result.plays) <= 4


RUN_UP = """[wheel]
name = "through the suspension modes"
max_speed_rpm = 3000.0
axis = [0.0, 0.0, 1.0]
position = [0.0, 0.0, 0.2478]
seed = 1

[wheel.run_up]
start_rpm = 100.0
end_rpm = 2400.0
duration = 6.0

[[radial_force]]
harmonic = 1.0
coefficient = 0.716
unit = "g cm"

[[axial_force]]
harmonic = 2.0
coefficient = 0.9
unit = "g cm"

[[rocking_moment]]
harmonic = 1.0
coefficient = 29.536
unit = "g cm^2"
"""


@pytest.fixture(scope="module")
def run_up(tmp_path_factory):
    from microvib.files.wheel_file import load_wheel
    path = tmp_path_factory.mktemp("wheel") / "run_up.toml"
    path.write_text(RUN_UP)
    return load_wheel(path, load_model().simulator.mount_point)


@pytest.mark.slow
def test_a_run_up_through_the_modes_on_a_machine_with_a_smooth_delayed_dac(run_up):
    """1.7 -> 40 Hz through all six suspension modes on a drawn machine behind a smooth DAC 1.2 ms late: within
    1 % RMS and TRAC 0.999 on every channel in at most four plays."""
    rig, declared = _zoo_case("no hold, 1.2 ms")
    result = ClosedLoop(_design_rig(declared), RigPlayer(rig), run_up, LoopSettings(iterations=4)).run()
    best = result.best
    assert best.errors["rms_error_pct"] <= 1.0 and best.errors["trac_min"] >= 0.999, result.stopped
    assert len(result.plays) <= 4


@pytest.mark.slow
@pytest.mark.engine
def test_the_loop_in_the_engine_on_a_drawn_machine_run_up_and_tones(run_up):
    """The MuJoCo engine as the machine (no hold, its own integrator), a drawn machine, 1 ms of delay, white
    noise: a run-up through the modes within 1 % and TRAC 0.999, Table 4 within 0.1 % and 0.1 deg, each in
    at most four plays."""
    pytest.importorskip("mujoco")
    from microvib.machine.engine import EnginePlayer
    from microvib.files import default_target
    rig, _ = _drawn(31)
    player = EnginePlayer(rig.machine, noise_density=[3e-5, 3e-5, 3e-5, 5e-6, 5e-6, 5e-6], delay=1e-3, seed=31)
    design = model_rig(load_model(), {})
    tones = ClosedLoop(design, player, default_target(), LoopSettings(iterations=4)).run().best.errors
    assert tones["max_difference_pct"] <= 0.1 and tones["max_phase_error_deg"] <= 0.1
    series = ClosedLoop(design, player, run_up, LoopSettings(iterations=4)).run()
    assert series.best.errors["rms_error_pct"] <= 1.0 and series.best.errors["trac_min"] >= 0.999


def test_an_excitation_too_short_to_identify_six_drives_is_refused_before_any_play():
    """H1 of six drives needs more half-overlapped blocks than drives (their spectral matrix is of rank at most
    the blocks averaged): 1 s with 0.2 s ramps at 5 Hz gives 5, refused naming the setting, as is a record too
    short for its resolution when it is estimated."""
    from microvib.errors import RequestError
    from microvib.loop.identification import estimate_frf
    from microvib.loop.results import LoopSettings
    with pytest.raises(RequestError, match="excitation_duration.*5 blocks.*at least 8"):
        LoopSettings(excitation_duration=1.0).check()
    LoopSettings(excitation_duration=1.4).check()
    t = np.arange(12_000) / 20_000.0
    u = np.random.default_rng(0).standard_normal((t.size, 6))
    with pytest.raises(RequestError, match="resolution.*5 half-overlapped blocks.*at least 8"):
        estimate_frf(t, u, u, resolution=5.0)
