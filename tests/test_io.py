"""Data files block by block, CSV and .npy, and their errors (microvib.files)."""

import numpy as np
import pytest
from typer.testing import CliRunner

from microvib.cli import app
from microvib.errors import InputFileError
from microvib.files import LEG_COLUMNS, SeriesReader, SeriesWriter, default_target, read_drive, write_columns

T4 = default_target()


@pytest.mark.parametrize("suffix", [".csv", ".npy"])
def test_series_round_trip_across_blocks(tmp_path, suffix):
    rng = np.random.default_rng(1)
    t = np.arange(1037) / 5000.0
    values = rng.normal(size=(t.size, 6)) * 10.0 ** rng.integers(-8, 3, size=(t.size, 6))
    path = tmp_path / f"drive{suffix}"
    with SeriesWriter(path, LEG_COLUMNS, rows=t.size) as out:
        for s in range(0, t.size, 100):
            out.write(t[s:s + 100], values[s:s + 100])
    reader = SeriesReader(path, LEG_COLUMNS)
    assert reader.rows == t.size and reader.sample_interval == pytest.approx(2e-4)
    blocks = list(reader.blocks(size=128))
    assert len(blocks) == 9
    np.testing.assert_array_equal(np.concatenate([b[1] for b in blocks]), values)   # exact: 17 digits or binary
    np.testing.assert_array_equal(read_drive(path)[0], t)


@pytest.mark.parametrize("precision", [9, 17])
def test_csv_rows_are_the_bytes_numpy_savetxt_writes(precision):
    import io

    from microvib.files.series import CSV_ROWS_AT_ONCE, csv_rows
    rng = np.random.default_rng(7)
    table = rng.normal(size=(2 * CSV_ROWS_AT_ONCE + 13, 7)) * 10.0 ** rng.integers(-300, 300, size=(1, 7))
    table[:4, 1] = [0.0, -0.0, np.inf, np.nan]
    table[4:6, 2] = [5e-324, np.finfo(float).max]
    reference = io.BytesIO()
    np.savetxt(reference, table, delimiter=",", fmt=f"%.{precision}g")
    assert csv_rows(table, precision) == reference.getvalue()


def _bad_csv(tmp_path, k, text):
    rows = [f"{i / 1000:.17g},{','.join(['1.0'] * 6)}" for i in range(300)]
    rows[k] = text
    path = tmp_path / "bad.csv"
    path.write_text("# a comment\ntime,f1,f2,f3,f4,f5,f6\n" + "\n".join(rows) + "\n")
    return path


def test_errors_in_a_later_block_name_the_line(tmp_path):
    path = _bad_csv(tmp_path, 250, "0.25,1,1,nan,1,1,1")
    with pytest.raises(InputFileError) as info:
        list(SeriesReader(path, LEG_COLUMNS).blocks(size=64))
    assert info.value.line == 253 and info.value.column == "f3" and "finite" in str(info.value)
    path = _bad_csv(tmp_path, 200, "0.2003,1,1,1,1,1,1")
    with pytest.raises(InputFileError) as info:
        list(SeriesReader(path, LEG_COLUMNS).blocks(size=64))
    assert info.value.line == 203 and info.value.column == "time" and "uniformly" in str(info.value)


def test_npy_errors_and_no_partial_output(tmp_path):
    bad = tmp_path / "bad.npy"
    np.save(bad, np.zeros((10, 5)))
    with pytest.raises(InputFileError, match=r"shape \(n, 7\)"):
        SeriesReader(bad, LEG_COLUMNS)
    arr = np.column_stack([np.arange(10) / 100.0, np.ones((10, 6))])
    arr[6, 2] = np.inf
    np.save(bad, arr)
    with pytest.raises(InputFileError) as info:
        list(SeriesReader(bad, LEG_COLUMNS).blocks())
    assert info.value.line == 7 and info.value.column == "f2"
    out = tmp_path / "short.npy"
    with pytest.raises(ValueError, match="expected 10"):
        with SeriesWriter(out, LEG_COLUMNS, rows=10) as w:
            w.write(arr[:5, 0], arr[:5, 1:])
    assert not out.exists() and list(tmp_path.glob(".short*")) == []


def test_cli_streams_npy_drive_through_simulate_and_compare(tmp_path):
    runner = CliRunner()
    drive, wrench = tmp_path / "drive.npy", tmp_path / "wrench.npy"
    r = runner.invoke(app, ["plan", "--duration", "0.12", "--ramp", "0.03", "--out", str(drive)])
    assert r.exit_code == 0, r.output
    assert np.load(drive).shape == (2401, 7)
    r = runner.invoke(app, ["simulate", "--drive", str(drive), "--out", str(wrench)])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["compare", "--wrench", str(wrench), "--json"])
    assert r.exit_code == 0, r.output
    write_columns(tmp_path / "same.csv", LEG_COLUMNS, np.load(drive)[:, 0], np.load(drive)[:, 1:])
    np.testing.assert_array_equal(read_drive(tmp_path / "same.csv")[1], np.load(drive)[:, 1:])


def test_outputs_get_the_usual_file_mode(tmp_path):
    import os
    import stat
    path = tmp_path / "drive.npy"
    write_columns(path, LEG_COLUMNS, np.arange(3.0), np.zeros((3, 6)))
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~mask
