"""The wheel fit on a wheel that obeys physics it did not write: a rotor on its mount integrated in MuJoCo, the
published S2E table as its bearings' harmonics (slow: the engine integrates twelve records)."""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor
from importlib import resources

import numpy as np
import pytest

from microvib.disturbance.wheel import CHANNEL_AXES, Harmonics
from microvib.disturbance.wheel_fit import fit_wheel
from microvib.disturbance.wheel_modes import branch_gain
from microvib.disturbance.wheel_rotor import RotorOnMount, RotorWheel
from microvib.files.wheel_file import load_wheel
from microvib.files.wheel_records import WheelRecord

CENTRE = np.array([0.0, 0.0, 0.05])
SPEEDS = np.linspace(600.0, 6300.0, 12)
DURATION, RATE = 6.0, 5000.0
TOP = SPEEDS[-1] * np.pi / 30


def _wheel():
    s2e = load_wheel(resources.files("microvib.data") / "s2e_sample_wheel.toml", np.zeros(3))
    rng = np.random.default_rng(41)
    axial = Harmonics(np.array([1.0, 2.0, 2.9, 4.48, 6.44]), np.array([4e-8, 2e-8, 1.6e-8, 1.2e-8, 6e-9]),
                      rng.uniform(0, 2 * np.pi, 5))
    sources = {"radial_force": s2e.channels["radial_force"], "rocking_moment": s2e.channels["rocking_moment"],
               "axial_force": axial}
    floor = {c: float(np.sqrt(2e-5 * (hm.coefficients.max() * TOP**2) ** 2 / 2)) for c, hm in sources.items()}
    rotor = RotorOnMount.from_modes(mass=0.6, transverse_inertia=3.0e-4, polar_inertia=4.5e-4, radial_hz=420.0,
                                    radial_damping=0.015, axial_hz=260.0, axial_damping=0.02, rocking_hz=170.0,
                                    rocking_damping=0.012)
    return RotorWheel(rotor, sources, floor, CENTRE)


def _record(k):
    from microvib.machine.wheel_engine import record_engine_wheel

    rpm = float(SPEEDS[k])
    rec = record_engine_wheel(_wheel(), speed_rpm=rpm, duration=DURATION, rate=RATE, rng=np.random.default_rng([7, k]))
    rec.wrench[:, 5] = np.nan                                   # a five-channel table
    return WheelRecord(f"{rpm:.0f} rpm", rec.time, rec.wrench, rec.speed, rec.angle - rec.angle[0], True)


@pytest.mark.slow
@pytest.mark.engine
def test_the_fit_finds_an_integrated_rotors_harmonics_and_modes():
    pytest.importorskip("mujoco")
    with ProcessPoolExecutor(2) as pool:
        records = list(pool.map(_record, range(SPEEDS.size)))
    fit = fit_wheel(records, axis=(0, 0, 1), centre=CENTRE)
    wheel = _wheel()
    truth = wheel.wheel_model()
    nu = fit.speeds_hz
    w2 = (2 * np.pi * nu) ** 2
    detectable = 0
    for channel, hm in wheel.sources.items():
        for h, c in zip(hm.orders, hm.coefficients):
            f = h * nu
            inside = (f >= fit.band[0]) & (f <= fit.band[1])
            gain = np.abs(branch_gain(truth.modes, channel, f, nu, "+"))
            sigma = wheel.floor_asd[channel] * gain / np.sqrt(DURATION) / np.sqrt(len(CHANNEL_AXES[channel]))
            snr = np.sqrt(np.sum((c * w2 * gain / sigma)[inside] ** 2))
            got = [x for x in fit.harmonics if abs(x.order - h) < 0.005 and channel in x.coefficient]
            if snr >= 12:
                detectable += 1
                assert got, f"{channel} {h}: ladder SNR {snr:.1f}, not found"
            if got and snr >= 10:
                assert got[0].coefficient[channel] == pytest.approx(c, rel=max(0.02, 3 / snr)), (channel, h, snr)
    assert detectable >= 20
    held = {(c, float(h)) for c, hm in wheel.sources.items() for h in hm.orders}
    for x in fit.harmonics:
        for c in x.coefficient:
            assert any(cc == c and abs(hh - x.order) < 0.005 for cc, hh in held), f"false harmonic {x.order} on {c}"
    kinds = {m.kind: m for m in fit.modes}
    assert set(kinds) == {"forward_whirl", "backward_whirl", "radial", "axial"}
    assert {kinds[k].transmission for k in ("forward_whirl", "backward_whirl")} == {"rotor"}
    for mode in truth.modes:
        got = kinds[mode.kind]
        assert got.frequency == pytest.approx(mode.frequency, rel=0.01), mode.kind
        assert got.damping == pytest.approx(mode.damping, rel=0.2), mode.kind
    assert kinds["forward_whirl"].gyroscopic == pytest.approx(1.5, rel=0.02)
