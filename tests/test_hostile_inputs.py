"""Property-based: every reader, fed malformed and hostile content, gives a valid result or one clear error.

The only outcomes allowed are a result or the package's own
:class:`~microvib.errors.MicrovibError` with a one-line message; and a
failing command never leaves a new or changed file behind.
"""

import tempfile
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from microvib.cli import app
from microvib.files.model_file import default_model_text, load_model
from microvib.files.wheel_file import load_wheel
from microvib.errors import MicrovibError
from microvib.files import read_drive, read_sampled_target, read_target, read_tone_table, read_wrench

SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])

TONES = "frequency_hz,Fx,Fy,Fz,Mx,My,Mz\n50,0.1,0.1,0.05,0.01,0.01,0.002\n100,0.1,0,0,0,0,0\n"
SERIES = "time,Fx,Fy,Fz,Mx,My,Mz\n" + "".join(f"{k / 1000:.17g},{0.1 * np.sin(k / 10):.17g},0,0,0,0,0\n"
                                               for k in range(20))
DRIVE = SERIES.replace("Fx,Fy,Fz,Mx,My,Mz", "f1,f2,f3,f4,f5,f6")
WHEEL = ('[wheel]\nspeed_rpm = 3000\nseed = 1\n\n[[radial_force]]\nharmonic = 1.0\ncoefficient = 0.716\n'
         'unit = "g cm"\n\n[[rocking_moment]]\nharmonic = 1.0\ncoefficient = 29.5\nunit = "g cm^2"\n')

HOSTILE_TOKENS = ["nan", "inf", "-inf", "1e300", "-1e300", "1e-320", "0", "-0", "", " ", ",", ",,", "\"", "'",
                  "#", "\ufeff", "\x00", "\r", "\n", "[", "]", "=", "[[", "true", "0x10", "1_0", "é", "\\", "{}"]


@st.composite
def mutated(draw, base: str):
    """``base`` with a few random edits: tokens, characters or lines inserted, deleted or replaced."""
    text = base
    for _ in range(draw(st.integers(1, 4))):
        pos = draw(st.integers(0, len(text)))
        kind = draw(st.sampled_from(["insert", "delete", "replace", "line", "truncate"]))
        piece = draw(st.one_of(st.sampled_from(HOSTILE_TOKENS), st.text(max_size=6)))
        if kind == "insert":
            text = text[:pos] + piece + text[pos:]
        elif kind == "delete":
            text = text[:pos] + text[pos + draw(st.integers(1, 8)):]
        elif kind == "replace":
            text = text[:pos] + piece + text[pos + len(piece):]
        elif kind == "line":
            lines = text.split("\n")
            lines.insert(draw(st.integers(0, len(lines))), piece)
            text = "\n".join(lines)
        else:
            text = text[:pos]
    return text


def hostile(base: str):
    """Mutated text of ``base``, random text, or random bytes (encoded for writing)."""
    return st.one_of(mutated(base).map(lambda s: s.encode("utf-8", "surrogatepass")),
                     st.text(max_size=200).map(lambda s: s.encode("utf-8", "surrogatepass")),
                     st.binary(max_size=200))


def only_result_or_own_error(read, data: bytes, suffix: str):
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / f"input{suffix}"
        path.write_bytes(data)
        try:
            read(path)
        except MicrovibError as exc:
            message = str(exc)
            assert message and "\n" not in message, repr(message)
            assert str(path) in message, message          # names the file


@SETTINGS
@given(hostile(default_model_text()))
def test_model_file_reader(data):
    only_result_or_own_error(load_model, data, ".toml")


@SETTINGS
@given(hostile(WHEEL))
def test_wheel_file_reader(data):
    only_result_or_own_error(lambda p: load_wheel(p, np.zeros(3)), data, ".toml")


@SETTINGS
@given(hostile(TONES))
def test_tone_table_reader(data):
    only_result_or_own_error(read_tone_table, data, ".csv")
    only_result_or_own_error(read_target, data, ".csv")


@SETTINGS
@given(hostile(SERIES))
def test_time_series_reader(data):
    only_result_or_own_error(read_sampled_target, data, ".csv")
    only_result_or_own_error(read_target, data, ".csv")


@SETTINGS
@given(hostile(DRIVE))
def test_drive_and_wrench_csv_readers(data):
    only_result_or_own_error(read_drive, data, ".csv")
    only_result_or_own_error(read_wrench, data.replace(b"f1,f2,f3,f4,f5,f6", b"Fx,Fy,Fz,Mx,My,Mz"), ".csv")


def _npy_bytes(array) -> bytes:
    import io
    buf = io.BytesIO()
    np.save(buf, array, allow_pickle=False)
    return buf.getvalue()


VALID_NPY = _npy_bytes(np.column_stack([np.arange(20) / 1000.0, np.zeros((20, 6))]))


@SETTINGS
@given(st.one_of(
    st.binary(max_size=300),
    st.tuples(st.integers(0, len(VALID_NPY)), st.binary(max_size=16)).map(
        lambda e: VALID_NPY[:e[0]] + e[1] + VALID_NPY[e[0] + len(e[1]):]),
    st.integers(0, len(VALID_NPY)).map(lambda n: VALID_NPY[:n]),
    st.sampled_from([np.zeros((5, 7), dtype=np.float32), np.zeros((5, 6)), np.zeros(7), np.array([["a"] * 7] * 3),
                     np.full((4, 7), np.nan), np.column_stack([[0, 1, 1, 2.0], np.zeros((4, 6))]),
                     np.zeros((1, 7)), np.zeros((0, 7)), np.zeros((3, 7), dtype=complex)]).map(_npy_bytes)))
def test_drive_and_wrench_npy_readers(data):
    only_result_or_own_error(read_drive, data, ".npy")
    only_result_or_own_error(read_wrench, data, ".npy")


# --- the command line leaves nothing behind when it fails ----------------------------------------

COMMANDS = {
    "plan": lambda f: ["plan", "--config", f["model.toml"], "--target", f["target.csv"], "--duration", "0.05",
                       "--ramp", "0.01", "--out", f["out/drive.csv"]],
    "plan-wheel": lambda f: ["plan", "--target", f["wheel.toml"], "--duration", "0.05", "--ramp", "0.01",
                             "--out", f["out/drive.npy"]],
    "simulate": lambda f: ["simulate", "--drive", f["drive.csv"], "--out", f["out/wrench.csv"]],
    "compare": lambda f: ["compare", "--wrench", f["drive.csv"], "--ramp", "0.001"],
    "frf": lambda f: ["frf", "--config", f["model.toml"], "--freq", "10", "--out", f["out/frf.csv"]],
}


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(command=st.sampled_from(sorted(COMMANDS)), model=hostile(default_model_text()), target=hostile(TONES),
       wheel=hostile(WHEEL), drive=hostile(DRIVE))
def test_a_failing_command_leaves_no_new_or_changed_file(command, model, target, wheel, drive):
    with tempfile.TemporaryDirectory() as folder:
        root = Path(folder)
        files = {"model.toml": model, "target.csv": target, "wheel.toml": wheel, "drive.csv": drive}
        for name, data in files.items():
            (root / name).write_bytes(data)
        paths = {name: str(root / name) for name in [*files, "out/drive.csv", "out/drive.npy", "out/wrench.csv",
                                                     "out/frf.csv"]}
        before = {p: p.read_bytes() for p in root.rglob("*") if p.is_file()}
        result = CliRunner().invoke(app, COMMANDS[command](paths))
        after = {p: p.read_bytes() for p in root.rglob("*") if p.is_file()}
        if result.exit_code != 0:
            assert result.exit_code == 2 and (result.exception is None or isinstance(result.exception, SystemExit)), \
                result.output
            errors = [line for line in result.output.splitlines() if line.startswith("error: ")]
            assert len(errors) == 1, result.output
            assert after == before
