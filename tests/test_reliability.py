"""No command loses a file, reports success on a failed run, or answers bad input with a traceback.

One test (or one parametrised family) per defect found by an adversarial
review; each is named after what it protects.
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

from microvib.files.model_file import default_model_text
from microvib.files import read_drive, read_target, read_wrench
from tests_helpers import model_with, one_line_error, run

HEADER = "frequency_hz,Fx,Fy,Fz,Mx,My,Mz\n"
SHORT = ["--duration", "0.1", "--ramp", "0.02"]
WHEEL = """[wheel]
speed_rpm = {speed}

[[radial_force]]
harmonic = 1.0
coefficient = {coefficient}
unit = "g cm"
phase = 0.0
"""


def snapshot(folder: Path) -> dict:
    """Every file under ``folder`` with its bytes."""
    return {p: p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def small_drive(tmp_path_factory):
    """A short Table 4 drive with its sidecar."""
    folder = tmp_path_factory.mktemp("drive")
    assert run(["plan", *SHORT, "--out", folder / "d.csv"]).exit_code == 0
    return folder / "d.csv"


# --- data loss ---------------------------------------------------------------------------

@pytest.mark.parametrize("link", ["same", "symlink", "hardlink"])
def test_plan_never_overwrites_its_model_or_target(tmp_path, link):
    config = model_with(tmp_path, "")
    target = tmp_path / "t.csv"
    target.write_text(HEADER + "50,0.1,0.1,0,0,0,0\n")
    for victim, option in ((config, "--config"), (target, "--target")):
        out = {"same": victim, "symlink": tmp_path / f"s{victim.suffix}", "hardlink": tmp_path / f"h{victim.suffix}"}[link]
        if link == "symlink":
            out.unlink(missing_ok=True)
            out.symlink_to(victim)
        elif link == "hardlink":
            out.unlink(missing_ok=True)
            os.link(victim, out)
        before = snapshot(tmp_path)
        r = run(["plan", "--config", config, "--target", target, *SHORT, "--out", out])
        one_line_error(r, option, "same file")
        assert snapshot(tmp_path) == before


def test_simulate_and_verify_never_overwrite_the_drive_or_its_sidecar(tmp_path, small_drive):
    drive = tmp_path / "k.csv"
    drive.write_bytes(small_drive.read_bytes())
    (tmp_path / "k.json").write_bytes(small_drive.with_suffix(".json").read_bytes())
    before = snapshot(tmp_path)
    for command in ("simulate", "verify"):
        one_line_error(run([command, "--drive", drive, "--out", drive]), "--drive", "same file")
        one_line_error(run([command, "--drive", drive, "--out", tmp_path / "k.npy"]), "sidecar", "k.json")
        one_line_error(run([command, "--drive", drive, "--out", tmp_path / "k.json"]), "same file")
    assert snapshot(tmp_path) == before


def test_plan_output_cannot_be_its_own_sidecar(tmp_path):
    r = run(["plan", *SHORT, "--out", tmp_path / "drive.json"])
    one_line_error(r, "drive.json", "same file")
    assert list(tmp_path.iterdir()) == []


def test_an_output_under_a_file_is_a_clear_error(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    r = run(["plan", *SHORT, "--out", blocker / "drive.csv"])
    one_line_error(r, "cannot write")
    assert snapshot(tmp_path) == {blocker: b"x"}


def test_a_folder_that_refuses_writing_is_a_clear_error(tmp_path, monkeypatch):
    """A read-only folder (as root, chmod does not stop us: the refusal is simulated where it happens)."""
    import tempfile

    def refuse(*args, **kwargs):
        raise PermissionError(13, "Permission denied")
    monkeypatch.setattr(tempfile, "mkstemp", refuse)
    r = run(["plan", *SHORT, "--out", tmp_path / "ro" / "drive.csv"])
    one_line_error(r, "drive.csv", "Permission denied")


# --- success reported on a failed run ----------------------------------------------------

@pytest.mark.engine
def test_verify_fails_on_an_unstable_engine_run_and_writes_nothing(tmp_path, small_drive, monkeypatch):
    pytest.importorskip("mujoco", reason="MuJoCo engine not installed (pip install 'microvib[verify]')")
    time_, forces = read_drive(small_drive)
    huge = tmp_path / "huge.npy"
    np.save(huge, np.column_stack([time_, 1e5 * forces]))
    monkeypatch.chdir(tmp_path)
    before = snapshot(tmp_path)
    r = run(["verify", "--drive", huge, "--out", tmp_path / "w.csv"])
    one_line_error(r, "engine", "t = ")
    assert snapshot(tmp_path) == before            # no wrench, no sidecar, no MUJOCO_LOG.TXT


def test_verify_fails_when_a_joint_opens():
    from microvib.machine.engine import MAX_CONSTRAINT_GAP, _check_run
    from microvib.errors import EngineError
    violation = np.zeros((4, 18))
    violation[2, 6:9] = [0.0, 2 * MAX_CONSTRAINT_GAP, 0.0]      # leg 3, third step
    with pytest.raises(EngineError, match=r"leg 3 opened by 2e-06 m at t = 0\.2"):
        _check_run(np.array([0.0, 0.1, 0.2, 0.3]), [], np.ones((4, 25)), np.zeros((4, 6)), violation)


def test_simulate_of_an_extreme_drive_is_a_clear_error(tmp_path, small_drive):
    time_, forces = read_drive(small_drive)
    huge = tmp_path / "huge.npy"
    np.save(huge, np.column_stack([time_, 1e6 * forces]))
    r = run(["simulate", "--drive", huge, "--out", tmp_path / "w.npy"])
    one_line_error(r, "far too large")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["huge.npy"]


@pytest.mark.parametrize("method", ["frf", "paper", "exact"])
def test_every_method_checks_the_force_limit(tmp_path, method):
    config = model_with(tmp_path, "max_force = 0.5")
    r = run(["plan", "--config", config, "--method", method, "--duration", "0.2", "--ramp", "0.05",
             "--out", tmp_path / "d.csv"])
    one_line_error(r, "exceeds max_force = 0.5 N")
    assert not (tmp_path / "d.csv").exists() and not (tmp_path / "d.json").exists()


def test_frf_plan_checks_the_stroke_of_its_linear_motion(tmp_path):
    config = model_with(tmp_path, "max_stroke = 1e-7")
    one_line_error(run(["plan", "--config", config, "--method", "frf", "--duration", "0.2", "--ramp", "0.05",
                        "--out", tmp_path / "d.csv"]), "exceeds max_stroke")


def test_zero_order_hold_limit_is_checked_on_the_compensated_signal(tmp_path):
    common = ["--duration", "0.2", "--ramp", "0.05", "--sample-rate", "2000"]
    assert run(["plan", *common, "--out", tmp_path / "plain.csv"]).exit_code == 0
    assert run(["plan", *common, "--zoh", "--out", tmp_path / "held.csv"]).exit_code == 0
    peaks = {False: np.abs(read_drive(tmp_path / "plain.csv")[1]).max(),
             True: np.abs(read_drive(tmp_path / "held.csv")[1]).max()}
    assert abs(peaks[True] - peaks[False]) > 0.01 * peaks[False]     # compensation changes the peak
    config = model_with(tmp_path, f"max_force = {float(0.5 * (peaks[True] + peaks[False]))!r}")
    for zoh, peak in peaks.items():
        out = tmp_path / f"limited_{zoh}.csv"
        r = run(["plan", "--config", config, *common, *(["--zoh"] if zoh else []), "--out", out])
        if peak > max(peaks.values()) * 0.999:       # the signal with the larger peak is refused
            one_line_error(r, "exceeds max_force")
            assert not out.exists()
        else:
            assert r.exit_code == 0, r.output


@pytest.mark.parametrize("key,value", [("stiffness", "1e300"), ("upper_mass", "1e300"), ("damping", "1e300"),
                                       ("lower_mass", "1e-300")])
def test_physically_absurd_model_values_are_refused(tmp_path, key, value):
    text = default_model_text()
    lines = [f"{key} = {value}" if line.split("=")[0].strip() == key else line for line in text.splitlines()]
    if not any(line.startswith(f"{key} =") for line in lines):
        lines = [line + f"\n{key} = {value}" if line == "[legs]" else line for line in lines]
    config = tmp_path / "m.toml"
    config.write_text("\n".join(lines) + "\n")
    for command in (["modes"], ["plan", *SHORT, "--out", tmp_path / "d.csv"]):
        one_line_error(run([*command, "--config", config]), f"[legs.{key}]", "outside the range")
    assert not (tmp_path / "d.csv").exists()


@pytest.mark.parametrize("amplitude", ["1e300", "1e30"])
def test_absurd_target_amplitudes_are_a_clear_error(tmp_path, amplitude):
    target = tmp_path / "t.csv"
    target.write_text(HEADER + f"50,{amplitude},0,0,0,0,0\n")
    one_line_error(run(["plan", "--target", target, *SHORT, "--out", tmp_path / "d.csv"]), "far too large")
    assert not (tmp_path / "d.csv").exists()


# --- tracebacks instead of one-line errors ------------------------------------------------

@pytest.mark.parametrize("name", ["t.csv", "w.toml", "m.toml"])
def test_non_utf8_inputs_name_file_and_line(tmp_path, name):
    path = tmp_path / name
    path.write_bytes(b"# ok\n\xff\xfe\x00broken\n")
    option = "--config" if name == "m.toml" else "--target"
    r = run(["plan", option, path, *SHORT, "--out", tmp_path / "d.csv"])
    one_line_error(r, name, "UTF-8")
    assert not (tmp_path / "d.csv").exists()


@pytest.mark.parametrize("ramp", ["nan", "-0.1", "inf"])
def test_compare_refuses_a_bad_ramp(tmp_path, small_drive, ramp):
    wrench = tmp_path / "w.csv"
    assert run(["simulate", "--drive", small_drive, "--out", wrench]).exit_code == 0
    one_line_error(run(["compare", "--wrench", wrench, "--ramp", ramp]), "ramp")


@pytest.mark.parametrize("speed,coefficient,message", [(0.0, 0.716, "zero speed"), (3000.0, 0.0, "no harmonics")])
def test_compare_with_a_wheel_without_tones_is_a_clear_error(tmp_path, small_drive, speed, coefficient, message):
    wheel = tmp_path / "w.toml"
    wheel.write_text(WHEEL.format(speed=speed, coefficient=coefficient))
    wrench = tmp_path / "w.csv"
    assert run(["simulate", "--drive", small_drive, "--out", wrench]).exit_code == 0
    (tmp_path / "w.json").write_text(json.dumps({"ramp_s": 0.02}))     # no provenance: --target is believed
    one_line_error(run(["compare", "--wrench", wrench, "--target", wheel]), message)


def test_bench_without_the_engine_reports_none(monkeypatch):
    from microvib import bench, engine
    from microvib.errors import EngineMissing

    def missing():
        raise EngineMissing("the MuJoCo engine is not installed")
    monkeypatch.setattr(engine, "_mujoco", missing)
    result = bench.run_benchmarks(progress=lambda _: None, long_minutes=(), scale=0.001)
    assert result["vs_mujoco_ratio"] is None and result["verify_realtime_factor"] is None
    assert result["inverse_dynamics_samples_per_s"] > 0
    assert "MuJoCo" not in bench.format_benchmarks(result)


# --- inputs that should work --------------------------------------------------------------

BOM = "\ufeff"


def test_bom_and_leading_comment_accepted_in_every_csv_and_toml(tmp_path, small_drive):
    tones = tmp_path / "tones.csv"
    tones.write_text(BOM + "# exported from a spreadsheet\n" + HEADER + "50,0.1,0.1,0,0,0,0\n", encoding="utf-8")
    assert read_target(tones).frequencies.tolist() == [50.0]
    t = np.arange(2001) / 10_000
    series = tmp_path / "series.csv"
    series.write_text(BOM + "# measured\ntime,Fx,Fy,Fz,Mx,My,Mz\n"
                      + "".join(f"{x:.17g},{0.1 * np.sin(2 * np.pi * 50 * x):.17g},0,0,0,0,0\n" for x in t))
    target = read_target(series)
    assert type(target).__name__ == "SampledTarget" and target.samples.shape == (2001, 6)
    drive = tmp_path / "drive.csv"
    drive.write_text(BOM + "# comment\n" + small_drive.read_text())
    np.testing.assert_array_equal(read_drive(drive)[1], read_drive(small_drive)[1])
    wrench = tmp_path / "wrench.csv"
    wrench.write_text(BOM + "# comment\ntime,Fx,Fy,Fz,Mx,My,Mz\n0,0,0,0,0,0,0\n0.1,1,0,0,0,0,0\n")
    assert read_wrench(wrench)[1][1, 0] == 1.0
    config = tmp_path / "m.toml"
    config.write_text(BOM + default_model_text())
    wheel = tmp_path / "w.toml"
    wheel.write_text(BOM + WHEEL.format(speed=3000.0, coefficient=0.716))
    r = run(["plan", "--config", config, "--target", wheel, *SHORT, "--out", tmp_path / "d.csv"])
    assert r.exit_code == 0, r.output


def test_a_time_series_plans_at_its_own_sample_rate_and_is_judged_by_content(tmp_path):
    fs = 10_000
    t = np.arange(int(0.2 * fs) + 1) / fs
    values = np.zeros((t.size, 6))
    values[:, 0] = 0.1 * np.sin(2 * np.pi * 50 * t) * np.sin(np.pi * t / t[-1]) ** 2
    series = tmp_path / "s.csv"
    series.write_text("time,Fx,Fy,Fz,Mx,My,Mz\n" + "".join(",".join(repr(float(v)) for v in (x, *row)) + "\n"
                                                           for x, row in zip(t, values)))
    r = run(["plan", "--target", series, "--sample-rate", fs, "--duration", "0.2", "--ramp", "0.02",
             "--out", tmp_path / "d.csv"])
    assert r.exit_code == 0, r.output
    assert run(["plan", "--target", series, "--sample-rate", 2000, "--duration", "0.2", "--ramp", "0.02",
                "--out", tmp_path / "low.csv"]).exit_code == 0        # 50 Hz content: 2 kHz is enough
    values[:, 1] = 0.1 * np.sin(2 * np.pi * 3000 * t)
    series.write_text("time,Fx,Fy,Fz,Mx,My,Mz\n" + "".join(",".join(repr(float(v)) for v in (x, *row)) + "\n"
                                                           for x, row in zip(t, values)))
    line = one_line_error(run(["plan", "--target", series, "--sample-rate", 2000, "--duration", "0.2", "--ramp",
                               "0.02", "--out", tmp_path / "bad.csv"]), "--sample-rate", "Nyquist frequency 1000 Hz")
    reported = float(line.split("content at ")[1].split(" Hz")[0])
    assert abs(reported - 3000) <= fs / t.size          # within one bin of the offending tone


@pytest.mark.parametrize("kind", ["tones", "zero-speed wheel", "wheel without harmonics"])
def test_a_zero_target_plans_to_a_zero_drive(tmp_path, kind):
    if kind == "tones":
        target = tmp_path / "t.csv"
        target.write_text(HEADER + "50,0,0,0,0,0,0\n")
    else:
        target = tmp_path / "w.toml"
        text = WHEEL.format(speed=0.0, coefficient=0.716) if kind == "zero-speed wheel" else "[wheel]\nspeed_rpm = 3000\n"
        target.write_text(text)
    for extra in ([], ["--washout", "0.05"]):
        r = run(["plan", "--target", target, *SHORT, *extra, "--out", tmp_path / "d.npy"])
        assert r.exit_code == 0, r.output
        assert np.all(np.load(tmp_path / "d.npy")[:, 1:] == 0.0)


def test_target_kind_comes_from_the_header(tmp_path):
    odd = tmp_path / "odd.csv"
    odd.write_text("# a comment\nfreq,Fx\n1,2\n")
    line = one_line_error(run(["plan", "--target", odd, *SHORT, "--out", tmp_path / "d.csv"]), "odd.csv", "line 2")
    assert "tone table" in line and "time series" in line and "wheel" in line


def test_sample_rate_must_be_positive_before_nyquist_is_judged(tmp_path):
    line = one_line_error(run(["plan", "--sample-rate", "-20000", "--out", tmp_path / "d.csv"]), "--sample-rate")
    assert "positive" in line and "Nyquist" not in line


# --- quiet nonsense -----------------------------------------------------------------------

def test_compare_takes_the_target_from_the_provenance_and_refuses_another(tmp_path):
    target = tmp_path / "own.csv"
    target.write_text(HEADER + "40,0.05,0.05,0,0,0,0\n120,0,0,0.02,0,0,0.001\n")
    drive, wrench = tmp_path / "d.npy", tmp_path / "w.npy"
    assert run(["plan", "--target", target, "--duration", "0.3", "--ramp", "0.05", "--out", drive]).exit_code == 0
    assert run(["simulate", "--drive", drive, "--out", wrench]).exit_code == 0
    r = run(["compare", "--wrench", wrench, "--json"])
    assert r.exit_code == 0, r.output
    summary = json.loads(r.stdout[r.stdout.index("{"):])
    assert [t["frequency_hz"] for t in summary["tones"][::6]] == [40.0, 120.0]
    assert summary["max_difference_pct"] < 0.1       # against Table 4 it would be 100 % (other tones)
    from importlib import resources
    table4 = resources.files("microvib.data").joinpath("table4_tones.csv")
    one_line_error(run(["compare", "--wrench", wrench, "--target", table4]), "not the target")


def test_compare_refuses_tones_above_the_wrench_nyquist(tmp_path):
    wrench = tmp_path / "w.csv"
    t = np.arange(401) / 400.0
    wrench.write_text("time,Fx,Fy,Fz,Mx,My,Mz\n" + "".join(f"{x:.17g},0,0,0,0,0,0\n" for x in t))
    one_line_error(run(["compare", "--wrench", wrench, "--ramp", "0.1"]), "Nyquist")


# --- help text -----------------------------------------------------------------------------

def test_help_shows_units_in_brackets_and_the_verify_extra():
    plan_help = run(["plan", "--help"]).output
    assert "[s]" in plan_help and "[Hz]" in plan_help
    assert "microvib[verify]" in " ".join(run(["verify", "--help"]).output.split())


# --- interrupts and reproducibility -----------------------------------------------------

def _microvib():
    return [sys.executable, "-c", "from microvib.cli import main; main()"]


@pytest.mark.slow
@pytest.mark.parametrize("signum,status", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_an_interrupted_plan_leaves_no_file(tmp_path, signum, status):
    proc = subprocess.Popen(_microvib() + ["plan", "--duration", "300", "--ramp", "1", "--out",
                                           str(tmp_path / "d.npy")], stderr=subprocess.PIPE, cwd=tmp_path)
    deadline = time.monotonic() + 120
    while not list(tmp_path.glob(".d.npy.*.part")) and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.2)
    assert list(tmp_path.glob(".d.npy.*.part")), "the plan never started writing"
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == status, err.decode()
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_outputs_are_the_same_bytes_cold_and_warm(tmp_path):
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}      # empty: the kernels compile afresh
    outputs = []
    for run_name in ("cold", "warm"):
        out = tmp_path / f"{run_name}.csv"
        subprocess.run(_microvib() + ["plan", "--duration", "0.2", "--ramp", "0.05", "--out", str(out)],
                       check=True, env=env, capture_output=True)
        subprocess.run(_microvib() + ["simulate", "--drive", str(out), "--out", str(tmp_path / f"{run_name}_w.csv")],
                       check=True, env=env, capture_output=True)
        outputs.append((out.read_bytes(), (tmp_path / f"{run_name}_w.csv").read_bytes()))
    assert outputs[0] == outputs[1]
