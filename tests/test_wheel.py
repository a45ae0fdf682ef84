import numpy as np
import pytest

from microvib.files.wheel_file import default_wheel_path, load_wheel
from microvib.errors import ModelError
from microvib.disturbance.spectrum import extract_tones
from microvib.disturbance.wheel import RPM, SpeedProfile, wheel_tone_table

U_S = 0.716e-5    # kg m  (0.716 g cm)
U_D = 29.536e-7   # kg m^2 (29.536 g cm^2)


@pytest.mark.parametrize("rpm", [1200.0, 3000.0])
def test_wheel_tones_at_speed_with_amplitude_C_omega_squared(rpm):
    import dataclasses
    wheel = load_wheel(default_wheel_path(), mount_point=[0, 0, 0])
    wheel = dataclasses.replace(wheel, speed=SpeedProfile(rpm * RPM, rpm * RPM), position=np.zeros(3))
    omega = rpm * RPM
    f = omega / (2 * np.pi)
    t = np.linspace(0.0, 10 / f, 5001)
    ph = extract_tones(t, wheel.wrench(t), [f, 2 * f])
    np.testing.assert_allclose(np.abs(ph[0, [0, 1]]), U_S * omega**2, rtol=1e-10)
    np.testing.assert_allclose(np.abs(ph[0, [3, 4]]), U_D * omega**2, rtol=1e-10)
    assert np.abs(ph[0, [2, 5]]).max() < 1e-12 and np.abs(ph[1]).max() < 1e-12
    # rotating: Fy lags Fx by 90 degrees, My lags Mx by 90 degrees
    assert np.angle(ph[0, 1] / ph[0, 0], deg=True) == pytest.approx(-90.0, abs=1e-8)
    assert np.angle(ph[0, 4] / ph[0, 3], deg=True) == pytest.approx(-90.0, abs=1e-8)


def test_wheel_offset_adds_moment_of_force():
    wheel = load_wheel(default_wheel_path(), mount_point=[0, 0, -0.05])
    t = np.linspace(0, 0.1, 101)
    w = wheel.wrench(t)
    arm = wheel.position - wheel.mount_point
    r = wheel.frame()
    assert r[2] == pytest.approx([0, 0, 1])
    no_offset = wheel.__class__(wheel.channels, wheel.speed, wheel.axis, wheel.mount_point, wheel.mount_point)
    np.testing.assert_allclose(w[:, 3:] - no_offset.wrench(t)[:, 3:], np.cross(arm, w[:, :3]), atol=1e-15)


def test_run_up_sweeps_frequency(tmp_path):
    text = default_wheel_path().read_text().replace("\nspeed_rpm = 3000.0 ", "\n# ")
    text = text.replace("seed = 1", "seed = 1\n[wheel.run_up]\nstart_rpm = 0.0\nend_rpm = 3000.0\nduration = 10.0\n")
    path = tmp_path / "runup.toml"
    path.write_text(text)
    wheel = load_wheel(path, [0, 0, 0])
    assert wheel.speed.speed(5.0) == pytest.approx(1500 * RPM)
    assert wheel.max_frequency == pytest.approx(50.0)
    with pytest.raises(ValueError, match="run-up"):
        wheel_tone_table(wheel)


def test_constant_speed_wheel_tone_table():
    wheel = load_wheel(default_wheel_path(), [0, 0, 0])
    table = wheel_tone_table(wheel)
    assert table.frequencies == pytest.approx([50.0])
    assert table.amplitudes[0, 0] == pytest.approx(U_S * (3000 * RPM) ** 2, rel=1e-9)


@pytest.mark.parametrize("edit,field", [
    (lambda s: s.replace('unit = "g cm"', 'unit = "furlong"'), "radial_force[0].unit"),
    (lambda s: s.replace("\nspeed_rpm = 3000.0", "\nspeed_rpm = 4000.0"), "wheel.speed_rpm"),
    (lambda s: s.replace("coefficient = 0.716", "coefficient = -0.716"), "radial_force[0].coefficient"),
    (lambda s: s.replace("seed = 1", "sed = 1"), "wheel.sed"),
])
def test_bad_wheel_file(tmp_path, edit, field):
    path = tmp_path / "w.toml"
    path.write_text(edit(default_wheel_path().read_text()))
    with pytest.raises(ModelError) as info:
        load_wheel(path, [0, 0, 0])
    assert info.value.field == field and str(path) in str(info.value)
