"""The wheel from its records: record files, synthesis, the ladder's statistics, and the fit against wheels whose
truth we know. The fit's validation on a wheel that obeys physics it did not write (a rotor integrated in MuJoCo)
is in tests/test_wheel_engine_fit.py; these wheels are synthesised from the modal form itself, the quick check."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy import signal

from microvib.disturbance.wheel import Harmonics, SpeedProfile, WheelModel
from microvib.disturbance.wheel_fit import fit_wheel
from microvib.disturbance.wheel_ladder import rice_fit, weighted_exponential_sf
from microvib.disturbance.wheel_modes import amplification, whirl_frequency
from microvib.disturbance.wheel_rotor import RotorOnMount, RotorWheel
from microvib.disturbance.wheel_synthesis import measure, tachometer
from microvib.errors import InputFileError, ModelError
from microvib.files.wheel_file import load_wheel, wheel_toml
from microvib.files.wheel_records import WheelRecord, read_record, read_records, write_record

CENTRE = np.array([0.0, 0.0, 0.05])


ROTOR = RotorOnMount.from_modes(mass=4.0, transverse_inertia=0.04, polar_inertia=0.044, radial_hz=320.0,
                                radial_damping=0.02, axial_hz=170.0, axial_damping=0.025, rocking_hz=90.0,
                                rocking_damping=0.02)


def truth_wheel(seed=3):
    """A rotor on its mount with non-integer harmonics, a splitting rocking mode, radial and axial modes (seeded),
    as the modal form that holds it exactly (:meth:`RotorOnMount.wheel_modes`)."""
    rng = np.random.default_rng(seed)
    ph = lambda n: rng.uniform(0, 2 * np.pi, n)  # noqa: E731
    radial = Harmonics(np.array([1.0, 2.0, 2.73, 4.0, 5.41]), np.array([7e-6, 1.2e-6, 1.0e-6, 8e-7, 6e-7]), ph(5))
    axial = Harmonics(np.array([1.0, 2.73, 3.6]), np.array([2e-6, 9e-7, 7e-7]), ph(3))
    rock = Harmonics(np.array([1.0, 2.0, 5.41]), np.array([3e-6, 5e-7, 3e-7]), ph(3))
    physical = RotorWheel(ROTOR, {"radial_force": radial, "axial_force": axial, "rocking_moment": rock},
                          {"radial_force": 5e-3, "axial_force": 5e-3, "rocking_moment": 2e-3}, CENTRE)
    return physical.wheel_model(), rng


@pytest.fixture(scope="module")
def ladder_fit():
    wheel, rng = truth_wheel()
    recs = []
    for rpm in np.linspace(900, 3000, 14):
        t, w, sp, _ = measure(wheel, duration=6.0, rate=4000.0, rng=rng, speed_rpm=rpm)
        w[:, 5] = np.nan                                   # a five-channel table
        recs.append(WheelRecord(f"{rpm:.0f}", t, w, sp, sp * t, True))
    return wheel, fit_wheel(recs, axis=(0, 0, 1), centre=CENTRE)


def test_the_saddlepoint_tail_of_a_weighted_sum_of_exponentials():
    """Against the exact laws, deep into the tail: equal weights, the gamma law; distinct weights, the
    hypoexponential law ``sum_i prod_(k != i) w_i / (w_i - w_k) exp(-s / w_i)``."""
    from scipy import stats

    for k in (1, 3, 20):
        for s_ in (3.0, 6.0, 12.0):
            exact = stats.gamma(k, scale=1 / k).sf(s_)
            assert weighted_exponential_sf([s_], np.full((k, 1), 1 / k))[0] == pytest.approx(exact, rel=0.03)
    w = np.array([0.5, 0.3, 0.1, 0.06, 0.04])
    for s_ in (3.0, 5.0, 8.0, 12.0, 20.0):
        exact = sum(np.prod([wi / (wi - wk) for k, wk in enumerate(w) if k != i]) * np.exp(-s_ / wi)
                    for i, wi in enumerate(w))
        assert weighted_exponential_sf([s_], w[:, None])[0] == pytest.approx(exact, rel=0.05)


def test_the_rice_fit_is_unbiased_where_segments_are_near_the_noise():
    """A harmonic at a ladder SNR of about 10 whose segments range from far under the noise to well over it: the
    Rice likelihood's C is unbiased and its standard error is the scatter (a least-squares fit of |P| is biased
    up by the noise-dominated segments)."""
    rng = np.random.default_rng(1)
    m = np.geomspace(0.05, 1.0, 20) ** 2
    sigma = np.full(20, 0.05)
    estimates, sigmas, naive = [], [], []
    for _ in range(1500):
        p = 0.6 * m * np.exp(1j * rng.uniform(0, 2 * np.pi, 20)) + sigma * (rng.standard_normal(20)
                                                                              + 1j * rng.standard_normal(20))
        c, sd, snr, _ = rice_fit(np.abs(p), m, sigma)
        estimates.append(c)
        sigmas.append(sd)
        naive.append(np.sum(np.abs(p) * m) / np.sum(m * m))
    assert snr == pytest.approx(0.6 * np.sqrt(np.sum(m**2)) / 0.05, rel=0.2)
    assert np.mean(estimates) == pytest.approx(0.6, rel=0.01)
    assert np.std(estimates) == pytest.approx(np.mean(sigmas), rel=0.1)
    assert np.mean(naive) > 0.6 * 1.015                    # what the Rice law removes


def test_whirl_branches_obey_the_rotor_equation():
    """f_fw f_bw = f0^2 and f_fw - f_bw = a nu: the two roots of w^2 - a Omega w - w0^2 = 0."""
    nu = np.linspace(0, 60, 7)
    fw, bw = (whirl_frequency(k, 80.0, 1.3, nu) for k in ("forward_whirl", "backward_whirl"))
    np.testing.assert_allclose(fw * bw, 80.0**2, rtol=1e-12)
    np.testing.assert_allclose(fw - bw, 1.3 * nu, rtol=1e-12, atol=1e-12)
    # the rotor equation itself, in rad/s
    for w in (2 * np.pi * fw, -2 * np.pi * bw):
        np.testing.assert_allclose(w**2 - 1.3 * 2 * np.pi * nu * w - (2 * np.pi * 80) ** 2, 0, atol=1e-6)


def test_synthesised_floor_has_its_asd_and_tones_their_amplitude():
    wheel, rng = truth_wheel()
    t, w, sp, _ = measure(wheel, duration=20.0, rate=4000.0, rng=rng, speed_rpm=1500.0)
    local = w[:, 2]                                        # Fz: axial force only (axis z)
    f, p = signal.welch(local, fs=4000.0, nperseg=4096)
    band = (f > 400) & (f < 1500)                          # far from tones, above the axial mode
    model = wheel.floor.at("axial_force", f[band], wheel.modes, 25.0) ** 2
    assert np.mean(p[band] / model) == pytest.approx(1.0, rel=0.05)
    assert np.mean(model) < 0.2 * 5e-3**2                   # the mount passes little of the source up there
    omega = 1500 * np.pi / 30
    amp = abs(np.fft.rfft(local * np.hanning(local.size))[int(round(omega / (2 * np.pi) * 20))]) / (local.size / 4)
    gain = abs(amplification(wheel.modes, "axial_force", omega / (2 * np.pi), omega / (2 * np.pi)))
    assert amp == pytest.approx(2e-6 * omega**2 * gain, rel=0.02)


def test_fit_finds_the_harmonics_and_nothing_else(ladder_fit):
    wheel, fit = ladder_fit
    true = sorted({float(h) for hm in wheel.channels.values() for h in hm.orders})
    found = [h.order for h in fit.harmonics]
    for h in found:
        assert min(abs(h - t) for t in true) < 0.005, f"order {h} is in no channel of the truth"
    for t in true:
        assert min(abs(h - t) for h in found) < 0.005, f"order {t} not found"
    assert all(0 < h.confidence <= 1 for h in fit.harmonics)


def test_fit_coefficients_modes_and_waterfall(ladder_fit):
    wheel, fit = ladder_fit
    for name, hm in wheel.channels.items():
        for h, c in zip(hm.orders, hm.coefficients):
            got = next(x for x in fit.harmonics if abs(x.order - h) < 0.005)
            assert got.coefficient[name] == pytest.approx(c, rel=max(0.02, 3 * got.coefficient_sigma[name] / c))
    kinds = {m.kind: m for m in fit.modes}
    assert set(kinds) == {"forward_whirl", "backward_whirl", "radial", "axial"}
    assert {kinds[k].transmission for k in ("forward_whirl", "backward_whirl")} == {"rotor"}
    for kind, f0, zeta in (("forward_whirl", 90.0, 0.02), ("backward_whirl", 90.0, 0.02), ("radial", 320.0, 0.02),
                           ("axial", 170.0, 0.025)):
        assert kinds[kind].frequency == pytest.approx(f0, rel=0.01)
        assert kinds[kind].damping == pytest.approx(zeta, rel=0.2)
    assert kinds["forward_whirl"].gyroscopic == pytest.approx(1.1, rel=0.02)
    for c in fit.channels:
        measured, model = fit.band_rms(c)
        expected = _truth_band_rms(wheel, fit, c)
        # the fitted model against the wheel's own band RMS (what the records scatter about), and against the records:
        # no further from them than the truth is (a lightly damped whirl's floor scatters by several percent a record)
        assert np.max(np.abs(model / expected - 1)) < 0.05, c
        assert np.max(np.abs(model / measured - 1)) < max(0.10, 1.5 * np.max(np.abs(expected / measured - 1))), c
    # the purely empirical model misses the crossings by more
    measured, empirical = fit.band_rms("radial_force", empirical=True)
    assert np.max(np.abs(empirical / measured - 1)) > 0.10


def _truth_band_rms(wheel, fit, channel):
    """The true wheel's band RMS of ``channel`` at each of the fit's speeds: its tones and its floor over the band."""
    f = np.linspace(fit.band[0], fit.band[1], 20001)
    axes = 2 if channel in ("radial_force", "rocking_moment") else 1
    out = []
    for nu in fit.speeds_hz:
        hm = wheel.channels.get(channel)
        tones = sum(axes * (c * (2 * np.pi * nu) ** 2 * abs(amplification(wheel.modes, channel, h * nu, nu))) ** 2 / 2
                    for h, c in zip(hm.orders, hm.coefficients) if fit.band[0] <= h * nu <= fit.band[1])
        floor = axes * np.trapezoid(wheel.floor.at(channel, f, wheel.modes, nu) ** 2, f)
        out.append(np.sqrt(tones + floor))
    return np.array(out)


def test_fit_written_and_read_back_reproduces_the_model(ladder_fit, tmp_path):
    _, fit = ladder_fit
    model = fit.model(speed_rpm=2000.0, position=(0, 0, 0.25))
    path = tmp_path / "wheel.toml"
    path.write_text(wheel_toml(model, name="fitted"))
    back = load_wheel(path, np.zeros(3))
    t = np.linspace(0, 0.5, 2001)
    np.testing.assert_allclose(back.wrench(t), model.wrench(t), rtol=1e-6, atol=1e-7 * np.abs(model.wrench(t)).max())
    assert len(back.modes) == len(model.modes) and back.floor is not None
    text = path.read_text().replace("speed_rpm = 2000", "speed_rpm = 3500")
    path.write_text(text)
    with pytest.raises(ModelError, match="outside the measured range"):
        load_wheel(path, np.zeros(3))


def test_a_held_out_speed_is_predicted_within_the_records_noise(ladder_fit):
    """The fitted model at 2100 rpm, a speed the ladder did not hold, against a 20 s record there."""
    from microvib.disturbance.wheel_check import check_model, model_at_speed

    wheel, fit = ladder_fit
    rng = np.random.default_rng(11)
    t, w, sp, _ = measure(wheel, duration=20.0, rate=4000.0, rng=rng, speed_rpm=2100.0)
    w[:, 5] = np.nan
    held = WheelRecord("2100", t, w, sp, sp * t, True)
    rows = check_model(held, fit.model(), spin_axis=(0, 0, 1), centre=CENTRE).rows(10.0)
    assert len(rows) >= 10
    for f, c, a, s, o, e in rows:
        assert abs(e) < 3.0 + 300 * s / a, f"{f:.4g} Hz axis {c}: {e:+.2f} % (record sigma {100 * s / a:.2f} %)"
    with pytest.raises(ValueError, match="outside the measured range"):
        model_at_speed(fit.model(), 3300.0)


def test_run_up_with_a_tacho_gives_the_wheels_angle(tmp_path):
    wheel, rng = truth_wheel()
    t, w, sp, ang = measure(wheel, duration=4.0, rate=4000.0, rng=rng, run_up=(1200.0, 2400.0))
    write_record(tmp_path / "run.csv", t, w, tacho=tachometer(ang))
    rec = read_record(tmp_path / "run.csv")
    assert not rec.steady
    keep = (t >= rec.time[0]) & (t <= rec.time[-1])
    # angles agree up to the pulse's phase, within what a pulse sampled at 4 kHz can tell: its edge lies
    # somewhere between two samples, half a sample of the top speed's angle
    offset = np.angle(np.mean(np.exp(1j * (ang[keep] - rec.angle))))
    half_sample = 2400 * np.pi / 30 * 0.5 / 4000.0
    assert np.max(np.abs(np.angle(np.exp(1j * (ang[keep] - rec.angle - offset))))) < half_sample
    write_record(tmp_path / "speed.csv", t, w, speed=sp)
    rec = read_record(tmp_path / "speed.csv")
    np.testing.assert_allclose(rec.angle, ang - ang[0], atol=1e-3)


def _write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return path


def _rows(n=40, speed=None, dt=1e-3, extra=""):
    head = "time,Fx,Fy,Fz,Mx,My" + (",speed_rpm" if speed is not None else "") + extra
    rows = [head]
    for k in range(n):
        rows.append(f"{k * dt:.6f},0.1,0.2,0.3,0.01,0.02" + (f",{speed[k]}" if speed is not None else ""))
    return rows


@pytest.mark.parametrize("case, message", [
    ("gap", "not uniformly sampled"), ("nan", "finite"), ("reverse", "not monotonic"), ("nospeed", "found none"),
    ("missing", "missing column 'My'"), ("tacho", "missed a pulse")])
def test_bad_records_name_the_file_and_line(tmp_path, case, message):
    if case == "gap":
        rows = ["# speed_rpm = 1500"] + _rows()
        rows[20] = rows[20].replace(rows[20].split(",")[0], "0.5")
    elif case == "nan":
        rows = ["# speed_rpm = 1500"] + _rows()
        rows[10] = rows[10].replace("0.2", "nan")
    elif case == "reverse":
        speed = list(np.linspace(1000, 2000, 40))
        speed[25] = 1100
        rows = _rows(speed=speed)
    elif case == "nospeed":
        rows = _rows()
    elif case == "missing":
        rows = ["# speed_rpm = 1500", "time,Fx,Fy,Fz,Mx", "0,1,2,3,4"]
    else:
        t = np.arange(4000) / 1000.0
        angle = 2 * np.pi * 10 * t
        pulses = tachometer(angle)
        pulses[(t > 1.95) & (t < 2.05)] = 0                 # the pulse at 2.0 s is lost
        rows = ["time,Fx,Fy,Fz,Mx,My,tacho"] + [f"{a:.4f},0,0,0,0,0,{p:g}" for a, p in zip(t, pulses)]
    path = _write(tmp_path, "bad.csv", "\n".join(rows) + "\n")
    with pytest.raises(InputFileError, match=message) as info:
        read_record(path)
    assert "bad.csv" in str(info.value)
    if case in ("gap", "nan", "reverse", "tacho"):
        assert info.value.line is not None


def test_records_of_different_rates_are_refused(tmp_path):
    a = _write(tmp_path, "a.csv", "\n".join(["# speed_rpm = 1500"] + _rows(dt=1e-3)) + "\n")
    b = _write(tmp_path, "b.csv", "\n".join(["# speed_rpm = 1600"] + _rows(dt=5e-4)) + "\n")
    with pytest.raises(InputFileError, match="share one sample rate"):
        read_records([a, b])
    sidecar = _write(tmp_path, "c.csv", "\n".join(_rows(dt=1e-3)) + "\n")
    _write(tmp_path, "c.csv.toml", "speed_rpm = 1700\n")
    assert read_record(sidecar).speed[0] == pytest.approx(1700 * np.pi / 30)


def test_cli_records_fit_and_target(tmp_path):
    """`wheel record` then `wheel fit` on the shipped demonstration wheel; the file written is a target."""
    from typer.testing import CliRunner

    from microvib.cli import app
    from microvib.files.targets import read_target

    runner = CliRunner()
    rec = runner.invoke(app, ["wheel", "record", "--out", str(tmp_path / "recs"), "--count", "8", "--duration", "4",
                              "--speeds", "1000", "3000", "--no-axial-moment"])
    assert rec.exit_code == 0, rec.output
    files = sorted(str(p) for p in (tmp_path / "recs").glob("*.csv"))
    out = runner.invoke(app, ["wheel", "fit", *files, "--centre", "0,0,0.05", "--out", str(tmp_path / "w.toml"),
                              "--report", str(tmp_path / "rep")])
    assert out.exit_code == 0, out.output
    assert "mode forward_whirl" in out.output and (tmp_path / "rep" / "index.html").is_file()
    target = read_target(tmp_path / "w.toml", np.zeros(3))
    assert target.modes and target.speed_range is not None
    held = runner.invoke(app, ["wheel", "record", "--out", str(tmp_path / "held"), "--count", "1", "--duration", "8",
                               "--speeds", "2100", "2100", "--seed", "5", "--no-axial-moment"])
    assert held.exit_code == 0, held.output
    chk = runner.invoke(app, ["wheel", "check", str(next((tmp_path / "held").glob("*.csv"))), "--wheel",
                              str(tmp_path / "w.toml"), "--centre", "0,0,0.05"])
    assert chk.exit_code == 0, chk.output
    assert "largest |error|" in chk.output
    bad = runner.invoke(app, ["wheel", "fit", files[0], "--out", files[0]])
    assert bad.exit_code == 2


def test_a_fitted_wheels_run_up_carries_the_crossings():
    """A run-up of a wheel with modes: each harmonic's tracked amplitude is C Omega^2 |A(h nu, nu)| at every speed,
    through the crossing too (the target a campaign plays)."""
    from microvib.disturbance.order_tracking import track_orders

    wheel, _ = truth_wheel()
    rpm = np.pi / 30
    run = replace(wheel, speed=SpeedProfile(1500 * rpm, 3000 * rpm, 30.0), floor=None)
    t = np.arange(0, 30.0, 1 / 4000.0)
    track = track_orders(t, run.wrench(t), run.speed.angle(t), run.speed.speed(t), run.harmonic_orders,
                         speed_step=25 * rpm)
    nu = track.speed / (2 * np.pi)
    expected = 1.2e-6 * track.speed**2 * np.abs(amplification(wheel.modes, "radial_force", 2 * nu, nu))
    got = np.abs(track.phasors[:, run.harmonic_orders.index(2.0), 1])            # Fy: the radial force's second axis, the harmonic's sin
    ok = np.isfinite(got)
    assert np.max(expected[ok]) > 2.5 * 1.2e-6 * (3000 * rpm) ** 2 / 4     # the crossing is in the run
    np.testing.assert_allclose(got[ok], expected[ok], rtol=0.02)


def test_fit_of_a_run_up_with_a_tacho(tmp_path):
    """One 60 s run-up, 900-3000 rpm, tacho only: the harmonics found in the wheel's angle, on the channels that
    hold them and no others, the modes from the floor."""
    wheel, rng = truth_wheel()
    t, w, sp, ang = measure(wheel, duration=60.0, rate=4000.0, rng=rng, run_up=(900.0, 3000.0))
    write_record(tmp_path / "run.csv", t, w, tacho=tachometer(ang), axial_moment=False)
    fit = fit_wheel(read_records([tmp_path / "run.csv"]), axis=(0, 0, 1), centre=CENTRE)
    for name, hm in wheel.channels.items():
        for h, c in zip(hm.orders, hm.coefficients):
            got = [x for x in fit.harmonics if abs(x.order - h) < 0.005]
            assert got and name in got[0].coefficient, (name, h)
            assert got[0].coefficient[name] == pytest.approx(c, rel=0.05)
    held = {(name, float(h)) for name, hm in wheel.channels.items() for h in hm.orders}
    for x in fit.harmonics:
        for name in x.coefficient:
            assert any(n == name and abs(h - x.order) < 0.005 for n, h in held), (name, x.order)
    kinds = {m.kind: m for m in fit.modes}
    assert kinds["forward_whirl"].frequency == pytest.approx(90.0, rel=0.01)
    assert kinds["axial"].frequency == pytest.approx(170.0, rel=0.01)
