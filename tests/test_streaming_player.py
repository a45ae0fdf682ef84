"""The streaming player (issue 39): the protocol with a real subprocess (``microvib rig serve``), plays watched
block by block on it and ramped down on an abort, a stall or Ctrl-C, and the campaign on it."""

from __future__ import annotations

import io
import shlex
import shutil
import sys
import types
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from microvib.errors import MicrovibError
from microvib.files.rig_file import load_rig
from microvib.files.stream_player import StreamCommandPlayer
from microvib.files.stream_protocol import END, block_bytes, header_line, read_block, read_header
from microvib.machine.rig_player import RigPlayer

RIG = str(resources.files("microvib.data").joinpath("example_rig.toml"))


def _serve(*options):
    exe = shutil.which("microvib") or str(Path(sys.executable).with_name("microvib"))
    return [exe, "rig", "serve", "--rig", RIG, *options]


@pytest.fixture(scope="module")
def example_rig():
    return load_rig(RIG).rig


def _sine(fs=10_000.0, seconds=2.0):
    t = np.arange(int(seconds * fs)) / fs
    return t, 0.5 * np.sin(2 * np.pi * 37 * t)[:, None] * np.sin(np.pi * t / seconds)[:, None] * np.ones(6)


def test_the_protocol_round_trips_blocks_and_refuses_what_is_not_it():
    out = io.BytesIO()
    out.write(header_line(columns=["Fx"]))
    x = np.arange(12.0).reshape(2, 6)
    out.write(block_bytes(x) + END)
    stream = io.BytesIO(out.getvalue())
    assert read_header(stream, "test")["columns"] == ["Fx"]
    assert np.array_equal(read_block(stream, 6, "test"), x) and read_block(stream, 6, "test") is None
    with pytest.raises(MicrovibError, match="not the protocol's JSON header"):
        read_header(io.BytesIO(b"hello\n"), "the program")
    with pytest.raises(MicrovibError, match="inside a block"):
        read_block(io.BytesIO(block_bytes(x)[:-4]), 6, "the program")
    with pytest.raises(MicrovibError, match="version"):
        read_header(io.BytesIO(b'{"protocol": "microvib-stream", "version": 9}\n'), "the program")


def test_a_streamed_play_on_the_reference_program_is_the_virtual_rigs_play(example_rig):
    """A real subprocess, ``microvib rig serve``, fed block by block: the measured wrench is the in-process
    rig's for the same (float32) drive, to float32's precision."""
    t, d = _sine()
    measured = StreamCommandPlayer(_serve()).play(t, d)
    d32 = d.astype(np.float32).astype(float)
    blocks = [(t[a:a + 1000], d32[a:a + 1000]) for a in range(0, t.size, 1000)]
    reference = np.concatenate(list(RigPlayer(example_rig).stream(iter(blocks))))
    assert measured.shape == (t.size, 6)
    assert np.max(np.abs(measured - reference)) <= 1e-6 * np.max(np.abs(reference))


def test_a_player_that_is_not_there_or_breaks_the_protocol_is_a_clear_error(tmp_path):
    with pytest.raises(MicrovibError, match="was not found"):
        StreamCommandPlayer(["no-such-program-xyz"])
    liar = tmp_path / "liar.py"
    liar.write_text("import sys\nsys.stdin.readline()\nprint('ready')\n")
    t, d = _sine(seconds=0.2)
    with pytest.raises(MicrovibError, match="not the protocol's JSON header"):
        StreamCommandPlayer([sys.executable, str(liar)], stall=5.0).play(t, d)
    short = tmp_path / "short.py"
    short.write_text("import json, sys\nsys.stdin.buffer.readline()\n"
                     "sys.stdout.buffer.write((json.dumps({'protocol': 'microvib-stream', 'version': 1}) + '\\n')"
                     ".encode())\nsys.stdout.flush()\nsys.stderr.write('the DAQ is not armed\\n')\nsys.exit(7)\n")
    with pytest.raises(MicrovibError, match="exit status 7: the DAQ is not armed"):
        StreamCommandPlayer([sys.executable, str(short)], stall=5.0).play(t, d)


def _random_control(player, example_rig, settings):
    from test_random_control import _fake_loop, _plateau

    from microvib.disturbance.spectral_target import SpectralTarget
    from microvib.loop.random_control import RandomControl
    loop = _fake_loop(player, 10_000.0, example_rig.machine)
    target = _plateau(resolution=4.0, axes=(0, 1, 2))
    target = SpectralTarget(target.frequencies, 0.05 * target.cpsd)
    return RandomControl(loop, target, settings, lambda f: example_rig.response(f, 10_000.0), example_rig.machine)


def test_a_gain_tripling_mid_play_on_the_streaming_player_is_caught_within_one_block_and_ramped_down(example_rig):
    """The reference program's amplifiers triple their gain 3 s into a random play: the first measured block
    holding the step aborts the play, the drive ramps down after the blocks already sent, and the program
    ends its play (not killed)."""
    from microvib.loop.random_control import RandomSettings
    s = RandomSettings(play_duration=6.0, levels_db=(), full_level_plays=1, ramp=0.25, shutdown=0.1)
    player = StreamCommandPlayer(_serve("--gain-step", "3@3.0"), stall=20.0)
    control = _random_control(player, example_rig, s)
    plays = []
    stopped = control.run(plays)
    (play,) = plays
    assert play.aborted and "abort" in play.aborted and "player failed" not in play.aborted, stopped
    block = (control.frame.size - 1) / control.fs
    at = float(play.aborted.split(" at ")[1].split(" ")[0]) if "peak abort" in play.aborted else \
        float(play.aborted.split("block at ")[1].split("-")[0])
    assert 3.0 - block <= at <= 3.0 + block, play.aborted                       # the block that holds the step
    end = play.time[-1]
    assert end <= 3.0 + block * (player.lead + 1) + s.shutdown + 1e-9, end       # the lead's blocks, then the ramp
    assert np.max(np.abs(play.drive[-5:])) < 1e-3 * np.max(np.abs(play.drive[-int(s.shutdown * 1e4):][:50]))
    assert play.measured.shape == (play.time.size, 6)


def test_a_stalled_streaming_player_ends_the_play_and_keeps_what_it_measured(example_rig):
    from microvib.loop.random_control import RandomSettings
    s = RandomSettings(play_duration=6.0, levels_db=(), full_level_plays=1, ramp=0.25, shutdown=0.1)
    player = StreamCommandPlayer(_serve("--stall-after", "2.0"), stall=1.5)
    control = _random_control(player, example_rig, s)
    plays = []
    stopped = control.run(plays)
    (play,) = plays
    assert "answered nothing for 1.5 s" in play.aborted, stopped
    assert 1.5 <= play.time[-1] <= 2.5 and play.measured.shape == (play.time.size, 6)


def test_ctrl_c_in_a_streamed_play_ramps_the_drive_down_through_the_program_and_is_raised_after(example_rig,
                                                                                               monkeypatch):
    from microvib.loop import random_monitor
    from microvib.loop.random_control import RandomSettings
    s = RandomSettings(play_duration=4.0, levels_db=(), full_level_plays=1, ramp=0.25, shutdown=0.1)
    control = _random_control(StreamCommandPlayer(_serve(), stall=20.0), example_rig, s)
    kept = []
    control.loop.observer = types.SimpleNamespace(played=kept.append, playing=lambda *a: None)
    block = random_monitor.Monitor.block

    def interrupted(self, t, y):
        if t[0] >= 2.0:
            raise KeyboardInterrupt
        return block(self, t, y)
    monkeypatch.setattr(random_monitor.Monitor, "block", interrupted)
    with pytest.raises(KeyboardInterrupt):
        control.run([])
    (play,) = kept
    assert play.aborted == "interrupted; the drive ramped down"
    assert 2.0 < play.time[-1] <= 2.0 + 3 * 0.125 + s.shutdown + 1e-9
    assert np.max(np.abs(play.drive[-5:])) < 1e-3 * np.max(np.abs(play.drive[:20000]))
    assert play.measured.shape == (play.time.size, 6)


def test_a_tone_campaign_on_the_streaming_player_meets_its_tolerance_and_a_fault_in_a_play_aborts_it(tmp_path):
    """The campaign with --player-stream: the example tones meet the tolerance on the reference program; with
    the amplifiers' gain tripling 0.3 s into play 2, that play is aborted within a block, kept, and the
    campaign says so."""
    import json

    from typer.testing import CliRunner

    from microvib.cli import app
    tones = str(resources.files("microvib.data").joinpath("example_tones.csv"))
    common = ["campaign", "--target", tones, "--measurement", RIG, "--iterations", "3"]
    good = CliRunner().invoke(app, common + ["--player-stream", shlex.join(_serve()), "--out", str(tmp_path / "a")])
    assert good.exit_code == 0, good.output
    assert "the tolerance is met" in good.output
    bad = CliRunner().invoke(app, common + ["--player-stream", shlex.join(_serve("--gain-step", "3@0.3", "--fault-in",
                                                                               "play 2")),
                                            "--out", str(tmp_path / "b")])
    summary = json.loads((tmp_path / "b" / "summary.json").read_text())
    assert "play 2" in summary["stopped"] and "aborted: peak abort" in summary["stopped"], bad.output
    at = float(summary["stopped"].split(" at ")[1].split(" ")[0])
    assert 0.3 <= at <= 0.4 + 1e-9, summary["stopped"]
    assert (tmp_path / "b" / "measured_2.csv").is_file()
