"""Players: an external command plays a drive file and writes a measurement file (microvib.files.players)."""

import sys

import numpy as np
import pytest

from microvib.errors import MicrovibError
from microvib.planning import plan_exact
from microvib.files.players import CommandPlayer
from microvib.mechanics.simulation import DriveSignal, simulate

MICROVIB = [sys.executable, "-c", "from microvib.cli import main; main()"]


@pytest.mark.parametrize("suffix", [".csv", ".npy"])
def test_a_command_player_plays_through_the_users_command(paper_model, suffix):
    from microvib.files import default_target
    plan = plan_exact(paper_model, default_target(), sample_rate=5000.0, duration=0.1, ramp=0.02)
    player = CommandPlayer(MICROVIB + ["simulate", "--drive", "{drive}", "--out", "{measured}"], suffix=suffix)
    measured = player.play(plan.time, plan.leg_forces)
    expected = simulate(paper_model, DriveSignal(plan.time, plan.leg_forces), plan.time).wrench
    np.testing.assert_allclose(measured, expected, rtol=0, atol=1e-12 * np.abs(expected).max())


def test_player_commands_that_fail_say_why():
    t, drive = np.arange(10) / 100.0, np.zeros((10, 6))
    with pytest.raises(MicrovibError, match="must contain"):
        CommandPlayer(["cat", "{drive}"])
    with pytest.raises(MicrovibError, match="exit status 3"):
        CommandPlayer([sys.executable, "-c", "import sys; sys.exit(3)", "{drive}", "{measured}"]).play(t, drive)
    with pytest.raises(MicrovibError, match="no measurement"):
        CommandPlayer([sys.executable, "-c", "pass", "{drive}", "{measured}"]).play(t, drive)
    with pytest.raises(MicrovibError, match="not found"):
        CommandPlayer(["no-such-acquisition-program", "{drive}", "{measured}"]).play(t, drive)


# --- every way someone else's program can fail ---------------------------------------------------------

PY = sys.executable
T, DRIVE = np.arange(50) / 1000.0, np.zeros((50, 6))
WRITE = ("import sys, numpy as np; t = np.loadtxt(sys.argv[1], delimiter=',', skiprows=1)[:, 0]; "
         "w = np.zeros((t.size, 6)); {change}; "
         "np.savetxt(sys.argv[2], np.column_stack([t, w]), delimiter=',', header='time,Fx,Fy,Fz,Mx,My,Mz', "
         "comments='')")


def _player(code, **kwargs):
    return CommandPlayer([PY, "-c", code, "{drive}", "{measured}"], **kwargs)


@pytest.mark.parametrize("code,message", [
    ("import sys; sys.exit(3)", "exit status 3"),
    ("pass", "wrote no measurement"),
    ("import sys; open(sys.argv[2], 'w').write('garbage, not a table')", "not a wrench file"),
    (WRITE.format(change="t = t[:-5]; w = w[:-5]"), "samples at other times"),
    (WRITE.format(change="t = t + 0.0005"), "samples at other times"),
    (WRITE.format(change="w[3, 2] = float('nan')"), "not a wrench file"),
    (WRITE.format(change="w[3, 2] = 1e300"), "beyond any micro-vibration wrench"),
])
def test_a_players_bad_measurement_is_named_with_the_play_and_never_a_temporary_file(code, message):
    with pytest.raises(MicrovibError) as info:
        _player(code).play(T, DRIVE)
    text = str(info.value)
    assert message in text and "play 1" in text and "microvib-play-" not in text, text


def test_a_player_that_hangs_is_stopped_at_its_timeout_with_its_children():
    import time as _time
    started = _time.perf_counter()
    with pytest.raises(MicrovibError, match="ran past its timeout of 1 s"):
        _player("import subprocess, time; subprocess.Popen(['sleep', '30']); time.sleep(30)", timeout=1.0).play(T, DRIVE)
    assert _time.perf_counter() - started < 10


def test_a_player_that_leaves_a_child_holding_its_output_is_done_when_it_exits():
    """A DAQ daemon started by the player keeps its stdout open for 30 s: the play ends when the player does."""
    import time as _time
    code = ("import subprocess, sys; subprocess.Popen(['sleep', '30']); " + WRITE.format(change="w[:] = 1.0"))
    started = _time.perf_counter()
    measured = _player(code, timeout=20.0).play(T, DRIVE)
    assert _time.perf_counter() - started < 10 and np.all(measured == 1.0)


def test_a_player_that_cannot_run_is_refused_before_any_play(tmp_path):
    script = tmp_path / "acquire.sh"
    script.write_text("#!/bin/sh\nexit 0\n")                 # not executable
    for argv, message in (([str(script), "{drive}", "{measured}"], "not executable"),
                          ([str(tmp_path), "{drive}", "{measured}"], "a folder"),
                          ("acquire 'unbalanced {drive} {measured}", "cannot be split"),
                          ([], "empty")):
        with pytest.raises(MicrovibError, match=message):
            CommandPlayer(argv)
    with pytest.raises(MicrovibError, match="timeout"):
        _player("pass", timeout=0.0)
