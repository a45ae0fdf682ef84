"""Limits on every play, whatever plays it: the rig file's, the design's, peak and RMS; a target beyond the machine is
refused before the excitation; a rig that clips says so."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from microvib.cli import app
from microvib.errors import LimitError
from microvib.files.rig_file import load_rig
from microvib.mechanics.small_motion import motion_response
from microvib.machine.limits import PlayLimitError, PlayLimits, predicted_leg_quantities

DATA = Path(__file__).resolve().parents[1] / "src" / "microvib" / "data"
RIG = DATA / "example_rig.toml"
QUICK = ["--sample-rate", "5000", "--excitation-duration", "1.5", "--iterations", "1", "--duration", "0.3"]


def _scaled_tones(tmp_path, factor, name="tones.csv"):
    rows = (DATA / "example_tones.csv").read_text().splitlines()
    out = [rows[0]] + [",".join([r.split(",")[0]] + [repr(float(v) * factor) for v in r.split(",")[1:]])
                       for r in rows[1:]]
    path = tmp_path / name
    path.write_text("\n".join(out) + "\n")
    return path


def test_the_tightest_of_each_limit_is_kept_with_who_declared_it():
    machine = load_rig(RIG).rig.machine
    rig = PlayLimits.declared_by(machine, "the rig file")
    tighter = PlayLimits.declared_by(machine.replace(max_force=5.0, max_rms_force=2.0), "the design")
    both = rig | tighter
    by = {(lim.quantity, lim.kind): lim for lim in both.limits}
    assert by[("force", "peak")].value == 5.0 and by[("force", "peak")].source == "the design"
    assert by[("stroke", "peak")].source == "the rig file"
    assert by[("force", "rms")].value == 2.0
    t = np.arange(4000) / 4000.0
    drive = np.zeros((t.size, 6))
    drive[:, 2] = 3.0 * np.sin(2 * np.pi * 30 * t)             # peak 3 N, RMS 2.12 N on leg 3
    with pytest.raises(PlayLimitError, match=r"leg 3 would reach an RMS force of 2\.121 N, beyond max_rms_force = 2 N of the design"):
        both.check(machine, t, drive, what="play 1")
    rig.check(machine, t, drive, what="play 1")                  # within the rig's own
    with pytest.raises(PlayLimitError, match=r"leg 3 would reach a peak force of 30 N .* max_force = 20 N of the rig"):
        rig.check(machine, t, 10 * drive, what="play 1")


def test_the_predicted_stroke_is_the_small_motion_models():
    machine = load_rig(RIG).rig.machine
    fs, duration, f0 = 20000.0, 8.0, 30.0
    t = np.arange(int(fs * duration)) / fs
    ramp = np.sin(0.5 * np.pi * np.clip(np.minimum(t, duration - t) / 1.0, 0, 1)) ** 2
    drive = np.zeros((t.size, 6))
    drive[:, 0] = 10 * np.sin(2 * np.pi * f0 * t) * ramp
    stroke = predicted_leg_quantities(machine, t, drive)["stroke"]
    steady = (t > 3) & (t < 5)
    legs = np.array(machine.nominal_leg_jacobian) @ motion_response(machine, [f0])[0][:, 0] * 10
    np.testing.assert_allclose(np.max(np.abs(stroke[steady]), axis=0), np.abs(legs), rtol=1e-3)


def test_the_rig_player_counts_what_its_coils_clip():
    from microvib.machine.rig_player import RigPlayer

    player = RigPlayer(load_rig(RIG).rig)
    t = np.arange(2000) / 10000.0
    drive = np.zeros((t.size, 6))
    drive[:, 0] = 30.0 * np.sin(2 * np.pi * 50 * t)
    player.play(t, drive)
    assert player.last_clipped > 0
    player.play(t, drive / 10)
    assert player.last_clipped == 0
    assert player.declared_limits.describe().startswith("max_force = 20 N")


@pytest.mark.parametrize("factor", [30, 1000])
def test_a_campaign_refuses_a_target_beyond_the_rig_before_the_excitation(tmp_path, factor):
    out = tmp_path / "c"
    r = CliRunner().invoke(app, ["campaign", "--target", str(_scaled_tones(tmp_path, factor)), "--rig", str(RIG),
                                 "--out", str(out), *QUICK])
    assert r.exit_code == 4, r.output
    assert "the target is beyond the machine" in r.output and "max_force = 20 N (the rig file example_rig.toml)" in r.output
    summary = json.loads((out / "summary.json").read_text())
    assert summary["plays"] == [] and summary["refused"]
    assert not list(out.glob("excitation*")) and not list(out.glob("drive_*"))


@pytest.mark.engine
def test_the_engine_is_held_to_the_rig_files_limits(tmp_path):
    """--engine plays the rig's machine in MuJoCo, whose coils never saturate: the rig file's limits still hold."""
    pytest.importorskip("mujoco", reason="MuJoCo engine not installed (pip install microvib[verify])")
    r = CliRunner().invoke(app, ["campaign", "--target", str(_scaled_tones(tmp_path, 1000)), "--rig", str(RIG),
                                 "--engine", "--out", str(tmp_path / "e"), *QUICK])
    assert r.exit_code == 4, r.output
    assert "max_force = 20 N (the rig file example_rig.toml)" in r.output


def test_a_users_player_is_held_to_the_designs_limits(tmp_path):
    """A user's --player is held to the design's (--config): the command is never started for a refused target."""
    target = _scaled_tones(tmp_path, 1000)
    design = tmp_path / "design.toml"
    text = (DATA / "paper_simulator.toml").read_text()
    design.write_text(text.replace("[legs]", "[legs]\nmax_force = 20.0", 1))
    marker = tmp_path / "played"
    player = f"{sys.executable} -c \"open('{marker}', 'w').write('x')\" {{drive}} {{measured}}"
    r = CliRunner().invoke(app, ["campaign", "--target", str(target), "--config", str(design), "--player", player,
                                 "--out", str(tmp_path / "p"), *QUICK])
    assert r.exit_code == 4, r.output
    assert "max_force = 20 N (the design)" in r.output and not marker.exists()
    # a design that declares nothing: the campaign warns before it plays anything
    r = CliRunner().invoke(app, ["campaign", "--target", str(_scaled_tones(tmp_path, 1, "one.csv")), "--player",
                                 player, "--out", str(tmp_path / "w"), *QUICK])
    assert "declares no limit" in r.output


def test_the_library_loop_checks_the_players_declared_limits():
    from microvib import ClosedLoop, LoopSettings, RigPlayer, default_target
    from microvib.disturbance.targets import ToneTable

    rig = load_rig(RIG)
    tones = default_target()
    big = ToneTable(tones.frequencies, tones.amplitudes * 1000, tones.phases)
    loop = ClosedLoop(rig.design(), RigPlayer(rig.rig), big, LoopSettings(iterations=1, sample_rate=5000.0,
                                                                           excitation_duration=1.5, duration=0.3))
    with pytest.raises(LimitError, match="beyond the machine"):
        loop.run()


def test_a_random_target_beyond_the_rig_is_refused_before_any_play(tmp_path):
    rows = (DATA / "random_gevs_shape.csv").read_text().splitlines()
    head = [r for r in rows if not r[:1].isdigit()]
    cols = head[-1].split(",")
    scaled = [",".join(v[:1] + [repr(float(x) * (1000.0 if c.endswith("_asd") else 1.0))
                                for x, c in zip(v[1:], cols[1:])])
              for v in (r.split(",") for r in rows if r[:1].isdigit())]
    path = tmp_path / "big_random.csv"
    path.write_text("\n".join(head + scaled) + "\n")
    r = CliRunner().invoke(app, ["campaign", "--target", str(path), "--rig", str(RIG), "--out", str(tmp_path / "r"),
                                 "--play-duration", "4", *QUICK])
    assert r.exit_code == 4, r.output
    assert not list((tmp_path / "r").glob("excitation*"))


def test_a_loop_whose_chain_filter_lies_above_nyquist_warns_that_its_records_alias():
    from importlib import resources

    from microvib.disturbance.targets import ToneTable
    from microvib.files.rig_file import load_rig
    from microvib.loop.closed_loop import ClosedLoop, LoopSettings
    from microvib.machine.rig_player import RigPlayer
    rig = load_rig(resources.files("microvib.data").joinpath("example_rig.toml")).rig
    tones = ToneTable(np.array([50.0]), np.full((1, 6), 0.1), np.zeros((1, 6)))
    told = []
    quick = ClosedLoop(rig, RigPlayer(rig), tones, LoopSettings(sample_rate=1000.0, excitation_band=(2.0, 200.0)),
                       progress=told.append)
    assert len(quick.warnings) == 1 and "5000 Hz" in quick.warnings[0] and "500 Hz" in quick.warnings[0]
    assert ClosedLoop(rig, RigPlayer(rig), tones, LoopSettings(sample_rate=20_000.0)).warnings == []
