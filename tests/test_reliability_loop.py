"""The loop's commands (excite, identify, calibrate, iterate, campaign, rig run and draw) and the CommandPlayer
under an adversarial user: no lost file, no false success, no hang, no traceback, nothing left behind.

One test per class of defect; each is named after what it protects.
"""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from microvib.files.model_file import default_model_text, load_model
from tests_helpers import one_line_error, run

EXAMPLE_RIG = Path(__file__).resolve().parents[1] / "src" / "microvib" / "data" / "example_rig.toml"
QUICK = ["--sample-rate", "5000", "--excitation-duration", "1.5", "--iterations", "1", "--duration", "0.3"]


@pytest.fixture(scope="module")
def played(tmp_path_factory):
    """An excitation played on the example rig: drive, measurement, their sidecars."""
    folder = tmp_path_factory.mktemp("played")
    exc, meas = folder / "exc.csv", folder / "meas.csv"
    assert run(["excite", "--out", exc, "--sample-rate", "5000", "--duration", "2", "--band", "5", "1000",
                "--ramp", "0.1", "--level", "0.3"]).exit_code == 0
    assert run(["rig", "run", "--rig", EXAMPLE_RIG, "--drive", exc, "--out", meas]).exit_code == 0
    return exc, meas


# --- data loss ------------------------------------------------------------------------------------------------

def test_no_command_writes_over_an_inputs_sidecar(played, tmp_path):
    exc, meas = played
    before = exc.with_suffix(".json").read_bytes()
    one_line_error(run(["identify", "--drive", exc, "--measured", meas, "--out", exc.with_suffix(".json")]),
                   "the sidecar of --drive")
    one_line_error(run(["identify", "--drive", exc, "--measured", meas, "--out", meas.with_suffix(".json")]),
                   "the sidecar of --measured")
    assert exc.with_suffix(".json").read_bytes() == before


# --- false success --------------------------------------------------------------------------------------------

def test_a_measurement_of_another_drive_is_refused(played, tmp_path):
    exc, meas = played
    other = tmp_path / "other.csv"
    assert run(["excite", "--out", other, "--sample-rate", "5000", "--duration", "2", "--seed", "3"]).exit_code == 0
    one_line_error(run(["identify", "--drive", other, "--measured", meas, "--out", tmp_path / "f.npz"]),
                   "is the play of")
    assert not (tmp_path / "f.npz").exists()


def test_an_excitation_with_no_line_in_its_band_is_refused(tmp_path):
    one_line_error(run(["excite", "--out", tmp_path / "e.csv", "--duration", "0.002", "--band", "10", "200",
                        "--ramp", "0.0005"]), "--band", "lines")
    assert not (tmp_path / "e.csv").exists()


def test_a_wrench_beyond_any_micro_vibration_is_refused_naming_its_line(played, tmp_path):
    exc, meas = played
    lines = meas.read_text().splitlines()
    cells = lines[40].split(",")
    cells[3] = "1e300"
    lines[40] = ",".join(cells)
    bad = tmp_path / "bad.csv"
    bad.write_text("\n".join(lines) + "\n")
    one_line_error(run(["identify", "--drive", exc, "--measured", bad, "--out", tmp_path / "f.npz"]),
                   "line 41", "beyond any micro-vibration wrench")


@pytest.mark.parametrize("option,value", [("--rcond", "2"), ("--rcond", "nan"), ("--rcond", "-1"),
                                          ("--gain", "0"), ("--gain", "nan")])
def test_iterate_refuses_a_step_it_cannot_make(played, tmp_path, option, value):
    exc, meas = played
    one_line_error(run(["iterate", "--drive", exc, "--measured", meas, "--out", tmp_path / "d.csv", option, value]),
                   option)


def test_the_campaign_refuses_a_rig_of_another_drive_kind_before_anything(tmp_path):
    design = tmp_path / "coils.toml"
    design.write_text(default_model_text() + '\n[actuators]\nforce_constant = 12.0\nresistance = 3.2\n'
                      'inductance = 2.5e-3\namplifier = "current"\namplifier_gain = 2.0\n')
    one_line_error(run(["campaign", "--config", design, "--rig", EXAMPLE_RIG, "--out", tmp_path / "c"]),
                   "amplifier commands", "leg forces")
    assert not (tmp_path / "c").exists()


# --- tracebacks -----------------------------------------------------------------------------------------------

@pytest.mark.parametrize("args,fragment", [
    (["identify", "--resolution", "0"], "--resolution"), (["identify", "--resolution", "nan"], "--resolution"),
])
def test_bad_numbers_name_their_option(played, tmp_path, args, fragment):
    exc, meas = played
    one_line_error(run(["identify", "--drive", exc, "--measured", meas, "--out", tmp_path / "f.npz", *args[1:]]),
                   fragment)


def test_negative_seeds_are_refused(tmp_path):
    one_line_error(run(["excite", "--out", tmp_path / "e.csv", "--seed", "-1"]), "--seed")
    tolerances = EXAMPLE_RIG.parent / "example_tolerances.toml"
    one_line_error(run(["rig", "draw", "--tolerances", tolerances, "--seed", "-1", "--out", tmp_path / "r.toml"]),
                   "--seed")


def test_a_drive_far_too_large_for_the_rig_says_so(tmp_path):
    drive = tmp_path / "d.csv"
    assert run(["plan", "--duration", "0.1", "--ramp", "0.02", "--out", drive]).exit_code == 0
    data = np.loadtxt(drive, delimiter=",", skiprows=1)
    data[:, 1:] *= 1e6
    big = tmp_path / "big.csv"
    np.savetxt(big, data, delimiter=",", header="time,f1,f2,f3,f4,f5,f6", comments="")
    # A rig without a force limit takes the drive as given, and the simulation leaves the model's range.
    unlimited = tmp_path / "unlimited.toml"
    unlimited.write_text("\n".join(line for line in EXAMPLE_RIG.read_text().splitlines()
                                   if not line.startswith(("max_force", "max_stroke"))))
    one_line_error(run(["rig", "run", "--rig", unlimited, "--drive", big, "--out", tmp_path / "m.csv"]),
                   "far too large")
    assert not (tmp_path / "m.csv").exists()
    # The example rig's amplifiers saturate at max_force, as hardware does, and the run says how often.
    result = run(["rig", "run", "--rig", EXAMPLE_RIG, "--drive", big, "--out", tmp_path / "m.csv"])
    assert result.exit_code == 0, result.output
    clipped = int(result.output.split(";")[1].split()[0])
    assert clipped > 0.9 * data[:, 1:].size, result.output


def test_an_excitation_too_large_for_memory_is_refused_with_its_size(tmp_path):
    one_line_error(run(["excite", "--out", tmp_path / "e.npy", "--duration", "3600"]), "--duration", "GiB")


def test_a_campaign_below_a_file_is_refused(tmp_path):
    (tmp_path / "f").write_text("x")
    one_line_error(run(["campaign", "--out", tmp_path / "f" / "c"]), "is a file")


@pytest.mark.parametrize("option,value", [("--gain", "0"), ("--sample-rate", "nan"), ("--excitation-duration", "0"),
                                          ("--level", "-1"), ("--player-timeout", "0")])
def test_every_campaign_option_is_checked_before_any_work_or_folder(tmp_path, option, value):
    started = time.perf_counter()
    one_line_error(run(["campaign", "--out", tmp_path / "c", option, value]), option)
    assert not (tmp_path / "c").exists() and time.perf_counter() - started < 10


# --- a malformed FRF file, however malformed ------------------------------------------------------------------

def _valid_frf():
    f = np.arange(5.0, 200.0, 5.0)
    H = np.ones((f.size, 6, 6), complex) * 0.1
    return {"frequency_hz": f, "H": H, "coherence": np.ones((f.size, 6)), "standard_error": np.zeros((f.size, 6, 6))}


MUTATIONS = [
    lambda d: d.pop("H"),
    lambda d: d.pop("frequency_hz"),
    lambda d: d.update(H=d["H"][:, :3]),
    lambda d: d.update(H=d["H"][:-2]),
    lambda d: d.update(H=np.full_like(d["H"], np.nan)),
    lambda d: d.update(H=np.zeros_like(d["H"])),
    lambda d: d.update(H=np.array(["a"] * d["H"].size).reshape(d["H"].shape)),
    lambda d: d.update(frequency_hz=d["frequency_hz"][::-1]),
    lambda d: d.update(H=np.array([object()] * 4, dtype=object)),
    lambda d: d.update(frequency_hz=np.array([5.0])),
    lambda d: d.update(standard_error=np.zeros(3)),
]


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(mutation=st.sampled_from(range(len(MUTATIONS))), extra=st.sampled_from(["none", "npy", "csv", "truncate"]))
def test_a_hostile_frf_file_gets_one_line_and_no_drive(played, tmp_path, mutation, extra):
    exc, meas = played
    path = tmp_path / f"frf_{mutation}_{extra}.npz"
    out = tmp_path / f"d_{mutation}_{extra}.csv"
    data = _valid_frf()
    MUTATIONS[mutation](data)
    if extra == "npy":
        np.save(path.with_suffix(".npy"), np.zeros(3))
        os.replace(path.with_suffix(".npy"), path)
    elif extra == "csv":
        path.write_text("frequency_hz,H\n1,2\n")
    else:
        with open(path, "wb") as fh:
            np.savez(fh, **data)
        if extra == "truncate":
            path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    r = run(["iterate", "--drive", exc, "--measured", meas, "--out", out, "--frf", path])
    one_line_error(r)
    assert not out.exists() and not out.with_suffix(".json").exists()


# --- the campaign's player failing, partway or at once -------------------------------------------------------

PLAYER = """import sys, json, os
from pathlib import Path
from microvib.files.rig_file import load_rig
from microvib.files import read_drive, write_columns
counter = Path(sys.argv[3])
n = int(counter.read_text()) if counter.exists() else 0
counter.write_text(str(n + 1))
if n + 1 == int(sys.argv[4]):
    sys.exit(7)
t, d = read_drive(sys.argv[1])
y = load_rig(sys.argv[5]).rig.play(t, d)
write_columns(sys.argv[2], ("Fx", "Fy", "Fz", "Mx", "My", "Mz"), t, y)
"""


def _player(tmp_path, fail_at):
    script = tmp_path / "player.py"
    script.write_text(PLAYER)
    return f"{sys.executable} {script} {{drive}} {{measured}} {tmp_path / 'count'} {fail_at} {EXAMPLE_RIG}"


def test_a_campaign_whose_player_fails_at_once_leaves_nothing_and_does_not_block_a_rerun(tmp_path):
    out = tmp_path / "c"
    r = run(["campaign", "--out", out, "--player", "false {drive} {measured}", *QUICK])
    one_line_error(r, "exit status 1", "play 1")
    assert "nothing was measured" in r.output and not out.exists()


@pytest.mark.slow
def test_a_campaign_that_fails_partway_keeps_its_plays_and_goes_on_from_there(tmp_path):
    out = tmp_path / "c"
    r = run(["campaign", "--out", out, "--player", _player(tmp_path, 2), *QUICK])
    one_line_error(r, "exit status 7")
    assert "kept the excitation's measurement" in r.output
    assert (out / "excitation_measured.csv").is_file() and not (out / "summary.json").exists()
    count = int((tmp_path / "count").read_text())
    r = run(["campaign", "--out", out, "--player", _player(tmp_path, 0), *QUICK])
    assert r.exit_code in (0, 3), r.output                           # 3: one play, short of the tolerance
    assert int((tmp_path / "count").read_text()) == count + 1        # the excitation was not played again
    summary = json.loads((out / "summary.json").read_text())
    assert summary["plays"] and json.loads((out / "campaign.json").read_text())["state"] == "done"
    again = run(["campaign", "--out", out, "--player", _player(tmp_path, 0), *QUICK])
    one_line_error(again, "finished campaign")


def test_sigterm_during_a_play_says_what_is_kept(tmp_path):
    """SIGTERM while the player plays the excitation (the player marks its start: on a loaded machine the
    campaign may take long to get there, and a signal before it is another case)."""
    out, started = tmp_path / "c", tmp_path / "playing"
    player = (f"{sys.executable} -c 'import pathlib, time; pathlib.Path(\"{started}\").touch(); time.sleep(120)' "
              "{drive} {measured}")
    proc = subprocess.Popen([sys.executable, "-c", "from microvib.cli import main; main()", "campaign", "--out",
                             str(out), "--player", player, *QUICK], stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 300
    while not started.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.1)
    assert started.exists(), "the player never started"
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 143 and "interrupted (SIGTERM)" in err and "nothing was measured" in err, err
    assert not out.exists()


@pytest.mark.slow
def test_two_identical_campaigns_write_the_same_bytes_and_npy_keeps_the_same_values(tmp_path):
    """The same campaign twice, once with --data-format npy: the same calibrated model, response and report byte
    for byte (the report and summary naming .npy files where the other names .csv), every drive and measurement
    the same numbers; the .npy campaign keeps no CSV, names its files in summary.json, and compare reads them back
    as it reads the CSV."""
    runs = {"a": [], "b": ["--data-format", "npy"]}
    for name, options in runs.items():
        r = run(["campaign", "--out", tmp_path / name, *options, *QUICK])
        summary = json.loads((tmp_path / name / "summary.json").read_text())
        assert r.exit_code == (0 if summary["stopped"].startswith("the tolerance is met") else 3), r.output
    a, b = tmp_path / "a", tmp_path / "b"
    for name in ("calibrated.toml", "calibrated.json", "frf.npz"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    for name in ("summary.json", "report.html"):
        assert (b / name).read_text().replace(".npy", ".csv") == (a / name).read_text(), name
    summary = json.loads((b / "summary.json").read_text())
    assert summary["final_drive"].endswith(".npy") and summary["excitation"] == "excitation.npy"
    assert not list(b.glob("*.csv"))
    assert sorted(p.stem for p in b.glob("*.npy")) == sorted(p.stem for p in a.glob("*.csv"))
    for kept in b.glob("*.npy"):                     # 17 digits in the CSV: the same numbers, read back
        np.testing.assert_array_equal(np.load(kept), np.loadtxt(a / f"{kept.stem}.csv", delimiter=",", skiprows=1))
    r = run(["compare", "--wrench", b / summary["final_measured"], "--ramp", str(summary["settings"]["ramp"]),
             "--json"])
    assert r.exit_code == 0, r.output
    r_csv = run(["compare", "--wrench", a / summary["final_measured"].replace(".npy", ".csv"), "--ramp",
                 str(summary["settings"]["ramp"]), "--json"])
    assert r.stdout == r_csv.stdout
    one_line_error(run(["campaign", "--out", tmp_path / "d", "--data-format", "hdf5", *QUICK]), "--data-format")


# --- also -------------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("source", [None, EXAMPLE_RIG])
def test_config_show_prints_a_model_file_that_loads_back_as_the_same_model(tmp_path, source):
    r = run(["config", "show"] + ([] if source is None else ["--config", source]))
    assert r.exit_code == 0
    path = tmp_path / "shown.toml"
    path.write_text(r.stdout)
    back, original = load_model(path), load_model(source)
    for name in ("base_joints", "platform_joints", "platform_mass", "stiffness", "damping", "force_gain"):
        np.testing.assert_array_equal(getattr(back.simulator, name), getattr(original.simulator, name))
    assert back.values.get("measurement") == original.values.get("measurement")


def test_version():
    r = run(["--version"])
    assert r.exit_code == 0 and r.stdout.startswith("microvib ")


BAD_PLAYERS = {
    "exits 3": "import sys; sys.exit(3)",
    "writes nothing": "pass",
    "writes garbage": "import sys; open(sys.argv[2], 'w').write('not, a, wrench')",
    "writes NaN": ("import sys, numpy as np; t = np.loadtxt(sys.argv[1], delimiter=',', skiprows=1)[:, 0]; "
                   "w = np.full((t.size, 6), np.nan); np.savetxt(sys.argv[2], np.column_stack([t, w]), "
                   "delimiter=',', header='time,Fx,Fy,Fz,Mx,My,Mz', comments='')"),
    "shifts the time": ("import sys, numpy as np; t = np.loadtxt(sys.argv[1], delimiter=',', skiprows=1)[:, 0]; "
                        "np.savetxt(sys.argv[2], np.column_stack([t + 1e-3, np.zeros((t.size, 6))]), "
                        "delimiter=',', header='time,Fx,Fy,Fz,Mx,My,Mz', comments='')"),
}


@pytest.mark.parametrize("kind", sorted(BAD_PLAYERS))
def test_a_campaign_whose_player_misbehaves_says_how_and_leaves_nothing(tmp_path, kind):
    script = tmp_path / "player.py"
    script.write_text(BAD_PLAYERS[kind])
    out = tmp_path / "c"
    r = run(["campaign", "--out", out, "--player", f"{sys.executable} {script} {{drive}} {{measured}}", *QUICK])
    line = one_line_error(r, "play 1")
    assert "microvib-play-" not in line and "nothing was measured" in r.output and not out.exists()


def test_a_campaign_whose_player_hangs_stops_at_its_timeout(tmp_path):
    out = tmp_path / "c"
    player = f"{sys.executable} -c 'import time; time.sleep(60)' {{drive}} {{measured}}"
    started = time.perf_counter()
    r = run(["campaign", "--out", out, "--player", player, "--player-timeout", "2", *QUICK])
    one_line_error(r, "timeout of 2 s")
    assert time.perf_counter() - started < 30 and not out.exists()


def test_calibrate_refuses_a_measurement_of_nothing_and_a_band_with_no_excitation(played, tmp_path):
    """An all-zero measurement (a disconnected acquisition) is named, not a traceback; a --band outside the
    excitation's recorded band is refused before any fit, and one that overlaps it is cut to it, with a note."""
    exc, meas = played
    zero = tmp_path / "zero.csv"
    text = meas.read_text().splitlines()
    zero.write_text("\n".join([text[0]] + [line.split(",")[0] + ",0,0,0,0,0,0" for line in text[1:]]) + "\n")
    out = tmp_path / "cal.toml"
    line = one_line_error(run(["calibrate", "--drive", exc, "--measured", zero, "--measurement", EXAMPLE_RIG,
                               "--out", out]), "never change", "Fx")
    assert str(zero) in line and not out.exists()
    line = one_line_error(run(["calibrate", "--drive", exc, "--measured", meas, "--measurement", EXAMPLE_RIG,
                               "--band", "1500", "2000", "--out", out]), "--band 1500 2000", "excitation's band")
    assert not out.exists()


def test_bad_options_and_targets_are_refused_before_anything_is_announced(tmp_path):
    """plan --duration -1 says nothing of planning; campaign --target missing.csv says nothing of playing."""
    r = run(["plan", "--duration", "-1", "--out", tmp_path / "d.csv"])
    one_line_error(r, "duration")
    assert "planning" not in r.output
    r = run(["campaign", "--target", tmp_path / "missing.csv", "--out", tmp_path / "c"])
    assert r.exit_code == 2 and "playing on the rig" not in r.output and "missing.csv" in r.output, r.output
    assert not (tmp_path / "c").exists()


def test_messages_a_user_reads_say_what_they_mean(tmp_path):
    """Delays in a unit that fits them; a misspelt section among all the sections, [measurement] included;
    rig run says when its record aliases; reproduce's Table 5 cells carry no signed zeros."""
    from microvib.machine.drive_path import DrivePath, format_duration
    from microvib.report.reproduce import _table
    assert DrivePath("zoh", -6.52e-8).describe() == "a zero-order hold, delay -65.2 ns"
    assert format_duration(1.151e-3) == "+1.151 ms" and format_duration(0.0) == "+0 s"
    bad = tmp_path / "m.toml"
    from microvib.files.model_file import default_model_text
    bad.write_text(default_model_text() + "\n[measurment]\nkind = \"ideal\"\n")
    line = one_line_error(run(["modes", "--config", bad]), "measurment")
    assert "[measurement]" in line
    drive = tmp_path / "d.csv"
    r = run(["plan", "--sample-rate", "1000", "--duration", "0.3", "--ramp", "0.1", "--out", drive])
    assert r.exit_code == 0, r.output                  # Table 4 at 1 kHz; the example rig's filter is at 5 kHz
    r = run(["rig", "run", "--rig", EXAMPLE_RIG, "--drive", drive, "--out", tmp_path / "w.csv"])
    assert r.exit_code == 0 and "the record aliases" in r.output, r.output
    html = _table(["f", "v"], [[50.0, -0.0], [250.0, 0.00017], [500.0, -2e-7]], "{:.3g}")
    assert "<td>-0</td>" not in html and "<td>0</td>" in html and "<td>50</td>" in html
    assert "<td>0.00017</td>" in html and "<td>-2e-07</td>" in html
