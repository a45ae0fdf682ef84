"""Time-series and run-up comparison: order tracking against known swept sines, RMS/TRAC against known errors."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from microvib.cli import app
from microvib.disturbance.order_tracking import compare_orders, track_orders
from microvib.disturbance.spectrum import compare_series, content_band
from microvib.disturbance.wheel import RPM, SpeedProfile

FS = 2000.0


def _sweep(duration=10.0, start_rpm=1200.0, end_rpm=3000.0):
    t = np.arange(int(duration * FS) + 1) / FS
    profile = SpeedProfile(start_rpm * RPM, end_rpm * RPM, duration)
    return t, profile.angle(t), profile.speed(t)


def test_order_tracking_recovers_a_swept_sine_of_known_amplitude_and_phase():
    """A harmonic C Omega^2 sin(h theta + phi) and a second order: each block's phasor is C Omega^2 e^{i phi}
    at the block's middle speed (the fit follows the amplitude's Omega^2, quadratic in t on a linear run-up)."""
    t, theta, omega = _sweep()
    c1, phi1, c2, phi2 = 1e-4, 0.3, 2e-5, -1.1
    signal = np.zeros((t.size, 2))
    signal[:, 0] = c1 * omega**2 * np.sin(theta + phi1) + c2 * omega**2 * np.sin(2 * theta + phi2)
    signal[:, 1] = 0.05 * np.sin(2 * np.pi * 3.0 * t)        # slow content off the orders: leaks little
    track = track_orders(t, signal, theta, omega, [1, 2], speed_step=100 * RPM)
    ok = np.isfinite(track.phasors[:, 0, 0])
    assert ok.sum() >= 15
    expected1 = c1 * track.speed[ok] ** 2 * np.exp(1j * phi1)
    expected2 = c2 * track.speed[ok] ** 2 * np.exp(1j * phi2)
    assert np.max(np.abs(track.phasors[ok, 0, 0] / expected1 - 1)) < 1e-4
    assert np.max(np.abs(track.phasors[ok, 1, 0] / expected2 - 1)) < 1e-4
    # through the Hann-weighted fit's side lobes: 17+ Hz from the orders over 0.55 s blocks
    assert np.max(np.abs(track.phasors[ok, :, 1])) < 5e-3 * 0.05


def test_order_comparison_reports_a_planted_gain_and_phase_against_speed():
    """Measured = target with Fx 2 % high and 1 deg late on order 1 and a leak into Fz, plus white noise."""
    t, theta, omega = _sweep()
    reference = np.zeros((t.size, 6))
    reference[:, 0] = 1e-4 * omega**2 * np.sin(theta)
    reference[:, 4] = 3e-5 * omega**2 * np.cos(theta)
    measured = reference.copy()
    measured[:, 0] = 1.02e-4 * omega**2 * np.sin(theta + np.radians(1.0))
    measured[:, 2] = 1e-6 * omega**2 * np.sin(theta)
    measured += np.random.default_rng(1).normal(scale=1e-4, size=measured.shape)
    cmp = compare_orders(t, reference, measured, theta, omega, [1.0], speed_step=100 * RPM)
    amp, phase = cmp.amplitude_error_pct[:, 0], cmp.phase_error_deg[:, 0]
    ok = np.isfinite(amp[:, 0])
    assert np.allclose(amp[ok, 0], 2.0, atol=0.05) and np.allclose(phase[ok, 0], 1.0, atol=0.05)
    assert np.all(np.abs(amp[ok, 4]) < 0.1)
    assert np.all(np.isnan(amp[:, 2]))                       # no target on Fz: leakage, not an error
    assert np.allclose(cmp.leakage_pct[ok, 0, 2], 1.0, atol=0.05)     # 1e-6 against the largest force 1e-4
    summary = cmp.summary(("Fx", "Fy", "Fz", "Mx", "My", "Mz"))
    assert set(summary["orders"][0]["channels"]) == {"Fx", "My"}
    assert summary["max_abs_amplitude_error_pct"] == pytest.approx(2.0, abs=0.06)


def test_series_comparison_rms_error_and_trac_against_known_errors():
    t = np.arange(20000) / 10000.0           # the 2 kHz tone below on a line of the record's transform
    rng = np.random.default_rng(2)
    from microvib.disturbance.spectrum import band_limited
    reference = band_limited(rng.normal(size=(t.size, 6)), 10000.0, (20.0, 200.0))
    reference[:, 5] = 0.0
    measured = reference * np.array([1.01, 1.0, 1.0, 1.0, 1.0, 1.0])
    measured[:, 1] += 0.02 * np.roll(reference[:, 1], 5)
    measured[:, 2] += np.sin(2 * np.pi * 2000.0 * t)          # out of the band: not an error of the drive
    cmp = compare_series(t, reference, measured, band=(10.0, 300.0), ramp=0.0)
    assert cmp.rms_error_pct[0] == pytest.approx(1.0, rel=1e-6) and cmp.trac[0] == pytest.approx(1.0, abs=1e-12)
    assert 1.5 < cmp.rms_error_pct[1] < 2.0 and cmp.trac[1] < 1.0
    assert cmp.rms_error_pct[2] < 1e-9
    assert np.isnan(cmp.rms_error_pct[5])
    assert cmp.frequencies.min() >= 10.0 and cmp.frequencies.max() <= 300.0
    summary = cmp.summary(max_lines=50)
    assert len(summary["error_spectrum"]["frequency_hz"]) <= 50
    assert summary["max_rms_error_pct"] == pytest.approx(cmp.rms_error_pct[1])


def test_content_band_holds_the_target_tones():
    t = np.arange(40000) / 4000.0
    reference = np.column_stack([np.sin(2 * np.pi * 37.0 * t), 0.01 * np.sin(2 * np.pi * 410.0 * t)])
    lo, hi = content_band(reference, 4000.0)
    assert lo <= 37.0 and 410.0 <= hi < 500.0


def test_compare_a_run_up_through_the_command_line(tmp_path):
    """plan -> rig run -> compare on a 3 s run-up: RMS/TRAC per channel, order tracking, the plots."""
    from importlib import resources
    runner = CliRunner()
    text = resources.files("microvib.data").joinpath("ithaco_e_wheel_run_up.toml").read_text()
    wheel = tmp_path / "run_up.toml"
    wheel.write_text(text.replace("duration = 20.0", "duration = 3.0"))
    drive, measured = tmp_path / "d.csv", tmp_path / "m.csv"
    rig = resources.files("microvib.data").joinpath("example_rig.toml")
    assert runner.invoke(app, ["plan", "--target", str(wheel), "--out", str(drive), "--duration", "3.4",
                               "--ramp", "0.2", "--sample-rate", "5000"]).exit_code == 0
    r = runner.invoke(app, ["rig", "run", "--rig", str(rig), "--drive", str(drive), "--out", str(measured)])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["compare", "--wrench", str(measured), "--json", "--speed-step", "200",
                            "--plot", str(tmp_path / "cmp.png")])
    assert r.exit_code == 0, r.output
    s = json.loads(r.stdout)
    # the design's plan on a machine that is not the design: errors of a few %, the shape kept
    assert 1.0 < s["max_rms_error_pct"] < 20.0 and 0.98 < s["min_trac"] < 1.0
    orders = s["order_tracking"]
    assert [o["order"] for o in orders["orders"]] == [1.0]
    assert set(orders["orders"][0]["channels"]) == {"Fx", "Fy", "Mx", "My"}
    assert 1.0 < orders["max_abs_amplitude_error_pct"] < 20.0
    assert (tmp_path / "cmp.png").stat().st_size > 0 and (tmp_path / "cmp_orders.png").stat().st_size > 0
    r = runner.invoke(app, ["compare", "--wrench", str(measured), "--band", "10", "4000"])
    assert r.exit_code != 0 and "--band" in r.output and "Nyquist" in r.output
    r = runner.invoke(app, ["compare", "--wrench", str(measured), "--speed-step", "0"])
    assert r.exit_code != 0 and "--speed-step" in r.output


def test_a_channel_with_next_to_no_target_shows_leakage_not_an_error():
    """A sampled target's rounding (1e-9 N beside 1 N) is no target: its channel reports leakage against the
    largest target of its kind, not an RMS error of 1e8 %."""
    t = np.arange(20000) / 10000.0
    reference = np.zeros((t.size, 6))
    reference[:, 0] = np.sin(2 * np.pi * 50 * t)
    reference[:, 2] = 1e-9 * np.sin(2 * np.pi * 50 * t)
    reference[:, 3] = 0.1 * np.sin(2 * np.pi * 50 * t)
    measured = reference.copy()
    measured[:, 2] += 0.01 * np.sin(2 * np.pi * 50 * t)
    measured[:, 5] += 0.001 * np.sin(2 * np.pi * 50 * t)
    cmp = compare_series(t, reference, measured, band=(10.0, 100.0), ramp=0.0)
    assert np.isnan(cmp.rms_error_pct[2]) and np.isnan(cmp.trac[2])
    assert cmp.leakage_pct[2] == pytest.approx(1.0, rel=1e-3)       # of the 1 N Fx
    assert cmp.leakage_pct[5] == pytest.approx(1.0, rel=1e-3)       # of the 0.1 N m Mx
    assert cmp.rms_error_pct[0] < 1e-9 and np.isnan(cmp.leakage_pct[0])
