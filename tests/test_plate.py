"""The four-sensor force plate (microvib.machine.plate): the makers' formulae, frames, and the round trip."""

import numpy as np
import pytest
from typer.testing import CliRunner

from microvib.cli import app
from microvib.files.plate_file import load_plate, plate_from_dict
from microvib.errors import ModelError
from microvib.files import read_wrench, write_columns
from microvib.machine.plate import PLATE_CHANNELS, ForcePlate

A, B, DEPTH = 0.12, 0.2, 0.045


def by_hand(ch):
    """The Kistler formulae written out, then microvib's frame: {B} = {K} turned by pi about x, about O at the top."""
    fx12, fx34, fy14, fy23, fz1, fz2, fz3, fz4 = ch
    Fx, Fy, Fz = fx12 + fx34, fy14 + fy23, fz1 + fz2 + fz3 + fz4
    Mx = B * (fz1 + fz2 - fz3 - fz4)
    My = A * (-fz1 + fz2 + fz3 - fz4)
    Mz = B * (-fx12 + fx34) + A * (fy14 - fy23)
    az0 = -DEPTH
    Mx_top, My_top = Mx + Fy * az0, My - Fx * az0          # the makers' Mx', My'
    return np.array([Fx, -Fy, -Fz, Mx_top, -My_top, -Mz])


def test_channels_to_wrench_is_the_makers_formulae():
    plate = ForcePlate(A, B, DEPTH)
    rng = np.random.default_rng(12)
    channels = rng.normal(size=(20, 8))
    expected = np.array([by_hand(c) for c in channels])
    np.testing.assert_allclose(plate.wrench_from_channels(channels), expected, rtol=1e-13, atol=1e-14)


def test_a_downward_push_on_the_centre_loads_the_four_sensors_equally():
    plate = ForcePlate(A, B, DEPTH)
    push = np.array([[0.0, 0.0, -8.0, 0.0, 0.0, 0.0]])     # the simulator pushes its mount down (our Fz < 0)
    channels = plate.channels_from_wrench(push)[0]
    np.testing.assert_allclose(channels[4:], 2.0, rtol=1e-14)  # z_K is down: +2 N on each sensor
    np.testing.assert_allclose(channels[:4], 0.0, atol=1e-14)


@pytest.mark.parametrize("mount_x,mount_y,yaw", [(0.0, 0.0, 0.0), (0.03, -0.05, 0.0), (0.02, 0.01, 0.7)])
def test_round_trip_wrench_to_channels_to_wrench(mount_x, mount_y, yaw):
    plate = ForcePlate(A, B, DEPTH, mount_x, mount_y, yaw)
    rng = np.random.default_rng(3)
    wrench = rng.normal(size=(50, 6)) * [1, 1, 1, 0.1, 0.1, 0.1]
    channels = plate.channels_from_wrench(wrench)
    np.testing.assert_allclose(plate.wrench_from_channels(channels), wrench, rtol=0, atol=1e-13)
    # a rigid plate on equal sensors: the combinations the wrench leaves free are zero
    np.testing.assert_allclose(channels[:, 4] - channels[:, 5] + channels[:, 6] - channels[:, 7], 0.0, atol=1e-13)


def test_an_offset_mount_adds_the_moment_of_the_force_about_the_sensor_centre():
    """A force at O = (x, y, az0) in {K} shows at the sensor-plane centre as M = p x F."""
    plate = ForcePlate(A, B, DEPTH, mount_x=0.05, mount_y=-0.02)
    force_b = np.array([0.3, -0.4, 1.2])
    channels = plate.channels_from_wrench(np.concatenate([force_b, np.zeros(3)])[None])[0]
    F_k = plate.rotation_kb @ force_b
    M_k = np.cross(plate.mount_point, F_k)
    formulae = plate._formulae() @ channels
    np.testing.assert_allclose(formulae[:3], F_k, atol=1e-14)
    np.testing.assert_allclose(formulae[3:], M_k, atol=1e-14)


def test_plate_command_turns_channels_into_the_wrench(tmp_path):
    plate = load_plate(_plate_file(tmp_path, "mount_x = 0.01\nyaw = 30.0\n"))
    t = np.arange(200) / 1000.0
    wrench = np.column_stack([np.sin(2 * np.pi * k * t) * s for k, s in enumerate([1, 2, 3, 0.1, 0.2, 0.3], 1)])
    write_columns(tmp_path / "raw.npy", PLATE_CHANNELS, t, plate.channels_from_wrench(wrench))
    r = CliRunner().invoke(app, ["plate", "--plate", str(tmp_path / "plate.toml"), "--channels",
                                 str(tmp_path / "raw.npy"), "--out", str(tmp_path / "w.csv")])
    assert r.exit_code == 0, r.output
    time, measured = read_wrench(tmp_path / "w.csv")
    np.testing.assert_array_equal(time, t)
    np.testing.assert_allclose(measured, wrench, rtol=0, atol=1e-12)


def test_plate_command_errors_name_file_and_column(tmp_path):
    _plate_file(tmp_path, "")
    raw = tmp_path / "raw.csv"
    raw.write_text("time,fx12,fx34,fy14,fy23,fz1,fz2,fz3\n0,0,0,0,0,0,0,0\n")
    r = CliRunner().invoke(app, ["plate", "--plate", str(tmp_path / "plate.toml"), "--channels", str(raw),
                                 "--out", str(tmp_path / "w.csv")])
    assert r.exit_code == 2 and "'fz4'" in r.output and not (tmp_path / "w.csv").exists()


@pytest.mark.parametrize("table,field", [({"sensor_offset_x": 0.1, "sensor_offset_y": 0.2}, "plate.sensor_depth"),
                                         ({"sensor_offset_x": 0.1, "sensor_offset_y": 0.2, "sensor_depth": 0.04,
                                           "mountx": 0.0}, "plate.mountx"),
                                         ({"sensor_offset_x": 0.0, "sensor_offset_y": 0.2, "sensor_depth": 0.04},
                                          "plate.sensor_offset_x")])
def test_bad_plate_tables_name_the_key(table, field):
    with pytest.raises(ModelError) as info:
        plate_from_dict(table)
    assert info.value.field == field


def _plate_file(folder, extra):
    path = folder / "plate.toml"
    path.write_text(f"[plate]\nsensor_offset_x = {A}\nsensor_offset_y = {B}\nsensor_depth = {DEPTH}\n{extra}")
    return path


def test_layout_figure_draws_the_four_sensors_and_both_frames():
    from microvib.report.plots import plate_layout_figure
    ax = plate_layout_figure(ForcePlate(A, B, DEPTH, yaw=0.3)).get_axes()[0]
    texts = {t.get_text() for t in ax.texts}
    assert {"1", "2", "3", "4", "$x_K$", "$y_K$", "$x_B$", "$y_B$"} <= texts
    assert {"fx12", "fx34", "fy14", "fy23"} <= texts
