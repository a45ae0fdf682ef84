"""UFF 58 and the Rattlesnake netCDF layout: what microvib writes is read by the other tools' own readers (pyuff,
SDynPy) to the last bit, what they write is read by microvib, and a bad file is one line naming it with nothing
written. The truths are the other tools' readers and writers, not ours."""

import json
import os
import sys

import numpy as np
import pytest

from microvib.files.series import read_drive, read_wrench
from tests_helpers import one_line_error, run

pyuff = pytest.importorskip("pyuff", reason="UFF 58 needs the optional extra: pip install 'microvib[interchange]'")
netCDF4 = pytest.importorskip("netCDF4", reason="netCDF needs the optional extra: pip install 'microvib[interchange]'")

from pathlib import Path  # noqa: E402

EXAMPLE_RIG = Path(__file__).resolve().parents[1] / "src" / "microvib" / "data" / "example_rig.toml"
WRENCH = ("Fx", "Fy", "Fz", "Mx", "My", "Mz")
DIRECTIONS = (1, 2, 3, 4, 5, 6)


def _sdynpy():
    os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")      # SDynPy imports Qt; the tests have no screen
    return pytest.importorskip("sdynpy", reason="SDynPy reads our files back: pip install sdynpy")


@pytest.fixture(scope="module")
def played(tmp_path_factory):
    """An excitation played on the example rig and its identified response."""
    folder = tmp_path_factory.mktemp("played")
    exc, meas, frf = folder / "exc.csv", folder / "meas.csv", folder / "frf.npz"
    assert run(["excite", "--out", exc, "--sample-rate", "5000", "--duration", "2", "--band", "5", "1000",
                "--ramp", "0.1", "--level", "0.3"]).exit_code == 0
    assert run(["rig", "run", "--rig", EXAMPLE_RIG, "--drive", exc, "--out", meas]).exit_code == 0
    r = run(["identify", "--drive", exc, "--measured", meas, "--out", frf])
    assert r.exit_code == 0, r.output
    return exc, meas, frf


def _export(source, fmt, out):
    r = run(["export", source, "--format", fmt, "--out", out])
    assert r.exit_code == 0, r.output
    return r


# --- what we write, read by their readers ----------------------------------------------------------------------

def test_a_measured_wrench_and_a_drive_in_uff_read_exactly_by_microvib_pyuff_and_sdynpy(played, tmp_path):
    exc, meas, _ = played
    t, w = read_wrench(meas)
    td, d = read_drive(exc)
    _export(meas, "uff", tmp_path / "meas.uff")
    _export(exc, "uff", tmp_path / "exc.uff")
    t2, w2 = read_wrench(tmp_path / "meas.uff")
    td2, d2 = read_drive(tmp_path / "exc.uff")
    assert np.array_equal(t2, t) and np.array_equal(w2, w) and np.array_equal(d2, d) and np.array_equal(td2, td)
    # pyuff's own reader: one function type 1 record per channel, at node 1 in X+..RZ+, N and N m
    sets = pyuff.UFF(str(tmp_path / "meas.uff")).read_sets()
    assert [int(s["func_type"]) for s in sets] == [1] * 6
    assert [(int(s["rsp_node"]), int(s["rsp_dir"])) for s in sets] == [(1, k) for k in DIRECTIONS]
    assert [s["ordinate_axis_units_lab"].strip() for s in sets] == ["N"] * 3 + ["N m"] * 3
    for k, s in enumerate(sets):
        assert np.array_equal(np.asarray(s["data"]), w[:, k]) and np.allclose(s["x"], t - t[0] + s["x"][0])
    # SDynPy's reader: a TimeHistoryArray with the same coordinates and values
    sdpy = _sdynpy()
    th = sdpy.data.from_unv(sdpy.uff.readunv(str(tmp_path / "meas.uff")))
    assert str(type(th).__name__) == "TimeHistoryArray"
    assert [str(c) for c in th.coordinate.flatten()] == ["1X+", "1Y+", "1Z+", "1RX+", "1RY+", "1RZ+"]
    # (SDynPy keeps the record's abscissa increment in single precision: its times drift by ~1e-8 of a step)
    assert np.array_equal(th.ordinate, w.T) and np.max(np.abs(th.abscissa[0] - t)) < 1e-3 * (t[1] - t[0])
    drive_sets = pyuff.UFF(str(tmp_path / "exc.uff")).read_sets()
    assert [(int(s["rsp_node"]), int(s["ordinate_spec_data_type"])) for s in drive_sets] == [(100 + j, 13)
                                                                                             for j in range(1, 7)]
    assert all(np.array_equal(np.asarray(s["data"]), d[:, j]) for j, s in enumerate(drive_sets))
    drives = sdpy.data.from_unv(sdpy.uff.readunv(str(tmp_path / "exc.uff")))
    assert [str(c) for c in drives.coordinate.flatten()] == [f"{100 + j}" for j in range(1, 7)]
    assert np.array_equal(drives.ordinate, d.T)


def test_a_record_in_netcdf_is_read_exactly_by_sdynpys_rattlesnake_reader(played, tmp_path):
    exc, meas, _ = played
    t, w = read_wrench(meas)
    _export(meas, "netcdf", tmp_path / "meas.nc")
    assert np.array_equal(read_wrench(tmp_path / "meas.nc")[1], w)
    sdpy = _sdynpy()
    data, table = sdpy.rattlesnake.read_rattlesnake_output(str(tmp_path / "meas.nc"))
    assert np.array_equal(data.ordinate, w.T)
    assert np.allclose(data.abscissa[0] - data.abscissa[0][0], t - t[0], rtol=0, atol=1e-9)
    assert [str(c) for c in data.coordinate.flatten()] == ["1X+", "1Y+", "1Z+", "1RX+", "1RY+", "1RZ+"]
    units = [str(u) for u in table["unit"]]
    assert units == ["N"] * 3 + ["N m"] * 3


def test_an_identified_response_in_uff_is_read_exactly_by_microvib_and_by_sdynpy(played, tmp_path):
    from microvib.files.frf import read_frf
    *_, frf = played
    _export(frf, "uff", tmp_path / "frf.uff")
    a, b = read_frf(frf), read_frf(tmp_path / "frf.uff")
    keep = np.all(np.isfinite(a["H"]), axis=(1, 2)) & (a["frequency_hz"] > 0)
    assert np.array_equal(b["frequency_hz"], a["frequency_hz"][keep]) and np.array_equal(b["H"], a["H"][keep])
    assert np.array_equal(b["coherence"], a["coherence"][keep])
    assert np.array_equal(b["standard_error"], a["standard_error"][keep])
    sdpy = _sdynpy()
    functions = sdpy.data.from_unv(sdpy.uff.readunv(str(tmp_path / "frf.uff")))
    kinds = {type(v).__name__: v for v in (functions if isinstance(functions, list) else [functions])}
    tf = kinds["TransferFunctionArray"]
    assert tf.size == 36
    for element in tf.flatten():
        response, reference = element.coordinate
        i = ("X+", "Y+", "Z+", "RX+", "RY+", "RZ+").index(str(response)[1:])
        j = int(str(reference)) - 101
        assert str(response)[0] == "1" and 0 <= j < 6
        assert np.array_equal(element.ordinate, a["H"][keep, i, j])
    coherence = kinds.get("MultipleCoherenceArray", kinds.get("CoherenceArray"))
    for element in coherence.flatten():
        i = ("X+", "Y+", "Z+", "RX+", "RY+", "RZ+").index(str(element.coordinate[0])[1:])
        assert np.array_equal(element.ordinate, a["coherence"][keep, i])
    # pyuff's own reader: the 36 responses, complex, from reference node 101-106 to node 1
    sets = [r for r in pyuff.UFF(str(tmp_path / "frf.uff")).read_sets() if int(r["func_type"]) == 4]
    assert len(sets) == 36
    for r in sets:
        i, j = abs(int(r["rsp_dir"])) - 1, int(r["ref_node"]) - 101
        assert int(r["rsp_node"]) == 1 and np.array_equal(np.asarray(r["data"]), a["H"][keep, i, j])


@pytest.mark.slow
def test_a_campaign_through_a_player_that_speaks_uff_is_the_campaign_through_one_that_speaks_csv(tmp_path):
    """The player is someone else's program: it reads the drive and writes its measurement with pyuff alone,
    its load cell at its own node with Fy along Y- and moments in N-m. Played on the same rig, the campaign is
    the one a CSV player gives."""
    summaries = {}
    for fmt, script in (("uff", PYUFF_PLAYER), ("csv", CSV_PLAYER)):
        player = tmp_path / f"player_{fmt}.py"
        player.write_text(script)
        out = tmp_path / f"c_{fmt}"
        r = run(["campaign", "--out", out, "--player", f"{sys.executable} {player} {{drive}} {{measured}} {EXAMPLE_RIG}",
                 "--player-format", fmt, "--sample-rate", "5000", "--excitation-duration", "1.5", "--iterations", "2",
                 "--duration", "0.3"])
        assert r.exit_code in (0, 3), r.output
        summaries[fmt] = json.loads((out / "summary.json").read_text())
    a, b = summaries["uff"], summaries["csv"]
    assert len(a["plays"]) == len(b["plays"]) == 2
    for pa, pb in zip(a["plays"], b["plays"]):
        assert pa["max_vector_error_pct"] == pytest.approx(pb["max_vector_error_pct"], rel=1e-9)


CSV_PLAYER = """import sys
from microvib.files.rig_file import load_rig
from microvib.files import read_drive, write_columns
t, d = read_drive(sys.argv[1])
write_columns(sys.argv[2], ("Fx", "Fy", "Fz", "Mx", "My", "Mz"), t, load_rig(sys.argv[3]).rig.play(t, d))
"""

PYUFF_PLAYER = """import sys
import numpy as np, pyuff
from microvib.files.rig_file import load_rig
drive, measured, rig = sys.argv[1:4]
sets = pyuff.UFF(drive).read_sets()
by_node = sorted((int(s["rsp_node"]), s) for s in sets)
t = np.asarray(by_node[0][1]["x"], dtype=float)
d = np.column_stack([np.asarray(s["data"], dtype=float) for _, s in by_node])
y = load_rig(rig).rig.play(t, d)
out = pyuff.UFF(measured)
for k in range(6):
    sign = -1.0 if k == 1 else 1.0
    record = pyuff.prepare_58(binary=1, id1=f"load cell {k + 1}", func_type=1, rsp_node=7, rsp_dir=int(sign * (k + 1)),
                              ref_node=0, ref_dir=0, data=sign * y[:, k], x=t, abscissa_spec_data_type=17,
                              ordinate_spec_data_type=9, ordinate_len_unit_exp=int(k >= 3),
                              ordinate_force_unit_exp=1, ordinate_axis_units_lab="N-m" if k >= 3 else "N",
                              rsp_ent_name="cell", ref_ent_name="NONE", orddenom_spec_data_type=0,
                              orddenom_len_unit_exp=0, orddenom_force_unit_exp=0, orddenom_temp_unit_exp=0,
                              orddenom_axis_units_lab="NONE", z_axis_spec_data_type=0, z_axis_len_unit_exp=0,
                              z_axis_force_unit_exp=0, z_axis_temp_unit_exp=0, z_axis_axis_units_lab="NONE",
                              abscissa_len_unit_exp=0, abscissa_force_unit_exp=0, abscissa_temp_unit_exp=0,
                              abscissa_axis_units_lab="s", ordinate_temp_unit_exp=0, ver_num=0, load_case_id=0,
                              id2="", id3="", id4="", id5="")
    out.write_sets(record, mode="add")
"""


# --- what they write, read by microvib --------------------------------------------------------------------------

def _sdynpy_writes(path, t, y, directions, units, node=7):
    sdpy = _sdynpy()
    dataset = sdpy.uff.dataset_58.Sdynpy_UFF_Dataset_58
    text = ""
    for k, (direction, unit) in enumerate(zip(directions, units)):
        moment = unit != "N"
        record = dataset("load cell", "", "", "", "", 1, 0, 0, 0, "cell", node, direction, "NONE", 0, 0, 17, 0, 0, 0,
                         "Time", "s", 9, int(moment), 1, 0, "Force", unit, 0, 0, 0, 0, "NONE", "NONE",
                         0, 0, 0, 0, "NONE", "NONE", 0.0, t, y[k])
        text += "    -1\n    58\n" + record.write_string() + "    -1\n"
    path.write_text(text)


def _pyuff_writes(path, t, y, directions, units, node=7, names=None, binary=0):
    """A load cell's records as pyuff writes them (ASCII unless ``binary``), every field a writer must give."""
    out = pyuff.UFF(str(path))
    for k, (direction, unit) in enumerate(zip(directions, units)):
        name = names[k] if names else "cell"
        out.write_sets(pyuff.prepare_58(
            binary=binary, id1=name if names else "load cell", func_type=1, rsp_node=node, rsp_dir=direction,
            ref_node=0, ref_dir=0, data=np.asarray(y[k], dtype=float), x=t, abscissa_spec_data_type=17,
            ordinate_spec_data_type=9, ordinate_len_unit_exp=int(unit != "N"), ordinate_force_unit_exp=1,
            ordinate_axis_units_lab=unit, rsp_ent_name=name, ref_ent_name="NONE", orddenom_spec_data_type=0,
            orddenom_len_unit_exp=0, orddenom_force_unit_exp=0, orddenom_temp_unit_exp=0,
            orddenom_axis_units_lab="NONE", z_axis_spec_data_type=0, z_axis_len_unit_exp=0,
            z_axis_force_unit_exp=0, z_axis_temp_unit_exp=0, z_axis_axis_units_lab="NONE",
            abscissa_len_unit_exp=0, abscissa_force_unit_exp=0, abscissa_temp_unit_exp=0,
            abscissa_axis_units_lab="s", ordinate_temp_unit_exp=0, ver_num=0, load_case_id=0, id2="", id3="",
            id4="", id5=""), mode="add")


def _netcdf_writes(path, rate, data, table):
    """A Rattlesnake-layout file written with netCDF4 alone: ``data`` (channels, samples), ``table`` the channel
    table's columns (name -> one string per channel)."""
    with netCDF4.Dataset(str(path), "w") as ds:
        ds.createDimension("response_channels", data.shape[0])
        ds.createDimension("time_samples", None)
        ds.sample_rate = rate
        ds.createVariable("time_data", "f8", ("response_channels", "time_samples"))[:, :] = data
        group = ds.createGroup("channels")
        for name, column in table.items():
            var = group.createVariable(name, str, ("response_channels",))
            for k, value in enumerate(column):
                var[k] = value


def test_a_load_cell_written_by_sdynpy_with_its_own_node_signs_and_units_is_read_as_the_wrench(tmp_path):
    t = np.arange(4000) / 5000.0
    w = np.random.default_rng(5).normal(size=(4000, 6))
    directions = [1, -2, 3, 4, 5, -6]
    stored = np.array([np.sign(dk) * w[:, k] for k, dk in enumerate(directions)])
    _sdynpy_writes(tmp_path / "cell.uff", t, stored, directions, ["N", "N", "N", "N-m", "N-m", "N-m"])
    t2, w2 = read_wrench(tmp_path / "cell.uff")
    assert np.max(np.abs(w2 - w)) < 1e-11 * np.max(np.abs(w))      # SDynPy writes ASCII, 13 significant digits
    assert np.allclose(t2, t, rtol=0, atol=1e-12)


def test_a_rattlesnake_layout_file_written_by_another_program_is_read_by_direction_and_unit(tmp_path):
    """Channels in another order, other names, a negative direction, 'N*m', and the controller's outputs
    recorded as channels with a feedback device (what Rattlesnake does)."""
    n = 3000
    rng = np.random.default_rng(8)
    w, d = rng.normal(size=(n, 6)), rng.normal(size=(n, 6))
    order = [("12", "RZ+", "N*m", 5, 1.0), ("12", "X+", "N", 0, 1.0), ("12", "Y-", "N", 1, -1.0),
             ("12", "Z+", "N", 2, 1.0), ("12", "RX+", "N*m", 3, 1.0), ("12", "RY+", "N*m", 4, 1.0)]
    path = tmp_path / "rattlesnake.nc"
    data = np.vstack([[sign * w[:, axis] for *_, axis, sign in order], d.T])
    _netcdf_writes(path, 2000.0, data, {
        "node_number": [node for node, *_ in order] + [str(50 + j) for j in range(6)],
        "node_direction": [direction for _, direction, *_ in order] + [""] * 6,
        "comment": [f"load cell {k}" for k in range(6)] + [f"shaker {j}" for j in range(6)],
        "unit": [unit for _, _, unit, *_ in order] + ["N"] * 6,
        "feedback_device": [""] * 6 + ["NI 9263"] * 6})
    t2, w2 = read_wrench(path)
    assert np.array_equal(w2, w) and np.allclose(np.diff(t2), 1 / 2000.0)
    assert np.array_equal(read_drive(path)[1], d)


# --- bad files --------------------------------------------------------------------------------------------------

def _bad(tmp_path, case):
    if case == "text as uff":
        p = tmp_path / "bad.uff"
        p.write_text("time,Fx\n0,1\n")
    elif case == "truncated uff":
        good = tmp_path / "good.uff"
        t = np.arange(100) / 100.0
        _pyuff_writes(good, t, np.ones((6, 100)), DIRECTIONS, ["N"] * 3 + ["N m"] * 3)
        p = tmp_path / "bad.uff"
        p.write_bytes(good.read_bytes()[: good.stat().st_size * 3 // 5])      # inside the fourth record
    elif case == "no moments":
        p = tmp_path / "bad.uff"
        _pyuff_writes(p, np.arange(100) / 100.0, np.ones((3, 100)), (1, 2, 3), ["N"] * 3)
    elif case == "moment in lbf in":
        p = tmp_path / "bad.uff"
        _pyuff_writes(p, np.arange(100) / 100.0, np.ones((6, 100)), DIRECTIONS, ["N"] * 3 + ["lbf in"] * 3)
    elif case == "two X+ force channels":
        p = tmp_path / "bad.uff"
        _pyuff_writes(p, np.arange(100) / 100.0, np.ones((7, 100)), (1, 1, 2, 3, 4, 5, 6),
                       ["N"] * 4 + ["N m"] * 3)
    elif case == "text as netcdf":
        p = tmp_path / "bad.nc"
        p.write_text("not netcdf")
    elif case == "a NaN in netcdf":
        p = tmp_path / "bad.nc"
        values = np.ones((6, 10001))
        values[3, 4321] = np.nan
        _netcdf_writes(p, 5000.0, values, {"node_number": ["1"] * 6,
                                            "node_direction": ["X+", "Y+", "Z+", "RX+", "RY+", "RZ+"],
                                            "unit": ["N"] * 3 + ["N m"] * 3})
    else:                                  # a netCDF file of another layout
        p = tmp_path / "bad.nc"
        with netCDF4.Dataset(str(p), "w") as ds:
            ds.createDimension("x", 3)
            ds.createVariable("temperature", "f8", ("x",))[:] = [1, 2, 3]
    return p


@pytest.mark.parametrize("case, fragment", [
    ("text as uff", "truncated, or not UFF"), ("truncated uff", "truncated, or not UFF"),
    ("no moments", "no channel for Mx"), ("moment in lbf in", "'lbf in'; microvib reads Mx in N m"),
    ("two X+ force channels", "2 channels have direction X+"), ("text as netcdf", "not a readable netCDF4 file"),
    ("a NaN in netcdf", "time_data sample 4322 of Mx is not finite"),
    ("netcdf of another layout", "no time_data")])
def test_a_bad_exchange_file_is_one_line_naming_it_and_nothing_is_written(played, tmp_path, case, fragment):
    exc, meas, _ = played
    bad = _bad(tmp_path, case)
    out = tmp_path / "out.npz"
    line = one_line_error(run(["identify", "--drive", exc, "--measured", bad, "--out", out]), fragment)
    assert str(bad.name) in line
    assert not out.exists()


def test_export_refuses_what_it_cannot_write_before_writing_anything(played, tmp_path):
    exc, meas, frf = played
    one_line_error(run(["export", meas, "--format", "hdf5", "--out", tmp_path / "m.h5"]), "--format")
    one_line_error(run(["export", frf, "--format", "netcdf", "--out", tmp_path / "f.nc"]), "Rattlesnake")
    other = tmp_path / "other.csv"
    other.write_text("time,temperature\n0,1\n0.1,2\n")
    one_line_error(run(["export", other, "--format", "uff", "--out", tmp_path / "o.uff"]), "temperature")
    assert not list(tmp_path.glob("*.uff")) and not list(tmp_path.glob("*.nc")) and not (tmp_path / "m.h5").exists()


# --- a wheel's records and a campaign, through the exchange files -----------------------------------------------

@pytest.mark.slow
def test_a_wheel_fitted_from_its_records_in_uff_and_netcdf_is_the_one_fitted_from_the_csv(tmp_path):
    assert run(["wheel", "record", "--out", tmp_path / "rec", "--count", "4", "--duration", "4", "--speeds", "1200",
                "3000", "--seed", "3"]).exit_code == 0
    csvs = sorted((tmp_path / "rec").glob("*.csv"))
    fits = {}
    for fmt, ext in (("csv", ".csv"), ("uff", ".uff"), ("netcdf", ".nc")):
        files = csvs if fmt == "csv" else []
        for c in csvs if fmt != "csv" else []:
            r = _export(c, fmt, c.with_suffix(ext))
            assert "its speed" in r.output                       # the constant speed goes to the sidecar
            files.append(c.with_suffix(ext))
        out = tmp_path / f"wheel_{fmt}.toml"
        r = run(["wheel", "fit", *files, "--out", out])
        assert r.exit_code == 0, r.output
        fits[fmt] = [line for line in out.read_text().splitlines() if not line.startswith("#")]
    assert fits["uff"] == fits["csv"] and fits["netcdf"] == fits["csv"]


@pytest.mark.slow
def test_an_exported_campaign_gives_the_same_comparison_and_the_same_next_drive(tmp_path):
    out = tmp_path / "c"
    r = run(["campaign", "--out", out, "--sample-rate", "5000", "--excitation-duration", "1.5", "--iterations", "1",
             "--duration", "0.3"])
    assert r.exit_code in (0, 3), r.output
    for fmt, ext in (("uff", ".uff"), ("netcdf", ".nc")):
        x = tmp_path / f"x_{fmt}"
        _export(out, fmt, x)
        index = json.loads((x / "export.json").read_text())
        assert {f"excitation{ext}", f"play_1{ext}", "frf.uff"} <= set(index["files"])
        # the campaign's target when none is given: the paper's Table 4, as compare's own default
        a = run(["compare", "--wrench", out / "measured_1.csv", "--ramp", "0.1"])
        b = run(["compare", "--wrench", x / f"play_1{ext}", "--ramp", "0.1"])
        assert a.exit_code == b.exit_code == 0, a.output + b.output
        assert a.output.replace(str(out / "measured_1.csv"), "F") == b.output.replace(str(x / f"play_1{ext}"), "F")
        # the next drive from the exported response: the same bytes as from the campaign's own
        drive, measured = tmp_path / "d1.csv", tmp_path / "m1.csv"
        if not drive.exists():
            assert run(["plan", "--config", out / "calibrated.toml", "--out", drive, "--sample-rate", "5000",
                        "--duration", "0.6", "--ramp", "0.1"]).exit_code == 0
            assert run(["rig", "run", "--rig", EXAMPLE_RIG, "--drive", drive, "--out", measured]).exit_code == 0
        for frf, name in ((out / "frf.npz", "npz"), (x / "frf.uff", "uff")):
            r = run(["iterate", "--config", out / "calibrated.toml", "--drive", drive, "--measured", measured,
                     "--frf", frf, "--out", tmp_path / f"next_{fmt}_{name}.csv"])
            assert r.exit_code == 0, r.output
        assert (tmp_path / f"next_{fmt}_npz.csv").read_bytes() == (tmp_path / f"next_{fmt}_uff.csv").read_bytes()


def test_a_plates_eight_channels_cross_both_formats_and_give_the_same_wrench(played, tmp_path):
    exc, *_ = played
    plate = Path(__file__).resolve().parents[1] / "src" / "microvib" / "data" / "example_plate.toml"
    raw = tmp_path / "raw.csv"
    r = run(["rig", "run", "--rig", EXAMPLE_RIG, "--drive", exc, "--out", tmp_path / "m.csv", "--raw", raw])
    assert r.exit_code == 0, r.output
    assert run(["plate", "--plate", plate, "--channels", raw, "--out", tmp_path / "w.csv"]).exit_code == 0
    reference = read_wrench(tmp_path / "w.csv")[1]
    for fmt, ext in (("uff", ".uff"), ("netcdf", ".nc")):
        _export(raw, fmt, tmp_path / f"raw{ext}")
        r = run(["plate", "--plate", plate, "--channels", tmp_path / f"raw{ext}", "--out", tmp_path / f"w_{fmt}.csv"])
        assert r.exit_code == 0, r.output
        assert np.array_equal(read_wrench(tmp_path / f"w_{fmt}.csv")[1], reference)
    sdpy = _sdynpy()
    channels = sdpy.data.from_unv(sdpy.uff.readunv(str(tmp_path / "raw.uff")))
    assert [str(c) for c in channels.coordinate.flatten()] == ["201X+", "203X+", "201Y+", "202Y+", "201Z+", "202Z+",
                                                                "203Z+", "204Z+"]


def test_a_record_that_fails_deep_inside_leaves_nothing_and_export_never_writes_over_its_source(played, tmp_path):
    """A value that is not finite 150 000 samples in: found while writing, after blocks are on disk; the export
    takes them back (no file, no temporary). A campaign folder whose second play is bad leaves no folder."""
    n = 200_000
    t = np.arange(n) / 5000.0
    w = np.random.default_rng(2).normal(size=(n, 6))
    w[150_000, 2] = np.nan
    bad = tmp_path / "long.csv"
    np.savetxt(bad, np.column_stack([t, w]), delimiter=",", header="time,Fx,Fy,Fz,Mx,My,Mz", comments="")
    for fmt, ext in (("uff", ".uff"), ("netcdf", ".nc")):
        out = tmp_path / f"long{ext}"
        one_line_error(run(["export", bad, "--format", fmt, "--out", out]), "long.csv", "150002")
        assert not out.exists() and [p.name for p in tmp_path.iterdir()] == ["long.csv"]
    exc, meas, frf = played
    folder = tmp_path / "campaign"
    folder.mkdir()
    (folder / "summary.json").write_text("{}")
    for name, source in (("excitation.csv", exc), ("excitation_measured.csv", meas), ("drive_1.csv", exc)):
        (folder / name).write_bytes(source.read_bytes())
    text = meas.read_text().splitlines()
    text[5000] = ",".join(["nan"] * 7)
    (folder / "measured_1.csv").write_text("\n".join(text) + "\n")
    one_line_error(run(["export", folder, "--format", "uff", "--out", tmp_path / "x"]), "measured_1.csv")
    assert not (tmp_path / "x").exists()
    copy = tmp_path / "m.csv"
    copy.write_bytes(meas.read_bytes())
    one_line_error(run(["export", copy, "--format", "uff", "--out", copy]), "the same file")
    assert copy.read_bytes() == meas.read_bytes()


def test_a_long_record_in_segments_reads_back_whole_and_a_cut_file_is_refused(tmp_path):
    from microvib.files.uff import write_time_uff
    t = np.arange(100) / 100.0
    w = np.random.default_rng(4).normal(size=(100, 6))
    path = tmp_path / "seg.uff"
    write_time_uff(path, [(t[:45], w[:45]), (t[45:], w[45:])], WRENCH, segment=30)
    assert len(pyuff.UFF(str(path)).read_sets()) == 24                # four segments of each of six channels
    t2, w2 = read_wrench(path)
    assert np.array_equal(t2, t) and np.array_equal(w2, w)
    data = path.read_bytes()
    for cut in (len(data) - 3, len(data) - 400, int(0.8 * len(data))):
        (tmp_path / "cut.uff").write_bytes(data[:cut])
        one_line_error(run(["compare", "--wrench", tmp_path / "cut.uff", "--ramp", "0.1"]), "cut.uff")


def test_channels_named_in_a_sidecar_and_by_name_with_their_signs(tmp_path):
    """Two X+ force channels: a sidecar names which is Fx (by position, or by name with its sign flipped); a
    channel named Fy but measured along Y- is taken with its sign flipped; two columns on one channel refused."""
    t = np.arange(200) / 1000.0
    w = np.random.default_rng(6).normal(size=(200, 6))
    spare = np.random.default_rng(7).normal(size=200)
    path = tmp_path / "cell.uff"
    rows = [("spare", 1, "N", spare), ("Fx", 1, "N", w[:, 0]), ("Fy", -2, "N", -w[:, 1]), ("Fz", 3, "N", w[:, 2]),
            ("Mx", 4, "N m", w[:, 3]), ("My", 5, "N m", w[:, 4]), ("Mz", 6, "N m", w[:, 5])]
    _pyuff_writes(path, t, [r[3] for r in rows], [r[1] for r in rows], [r[2] for r in rows], node=9,
                  names=[r[0] for r in rows], binary=1)
    assert np.array_equal(read_wrench(path)[1], w)          # by name; Fy's Y- flipped
    side = tmp_path / "cell.uff.channels.toml"
    side.write_text('[channels]\nFx = 1\n')                   # the spare channel is Fx, by its position
    assert np.array_equal(read_wrench(path)[1][:, 0], spare)
    side.write_text('[channels]\nFx = -1\n')
    assert np.array_equal(read_wrench(path)[1][:, 0], -spare)
    side.write_text('[channels]\nFx = 2\nFy = 2\n')
    one_line_error(run(["compare", "--wrench", path, "--ramp", "0.01"]), "Fy and Fx would both be channel 2")
