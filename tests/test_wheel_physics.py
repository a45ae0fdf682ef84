"""The wheel on its mount as physics: the derived transmissibility, the modal form that holds it, and the rotor
integrated in MuJoCo, which knows neither (its whirls and what it passes come out of the integration)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy import signal

from microvib.disturbance.spectrum import extract_tones
from microvib.disturbance.wheel import Harmonics, SpeedProfile
from microvib.disturbance.wheel_modes import WheelMode, amplification, branch_gain, floor_gain, whirl_frequency
from microvib.disturbance.wheel_rotor import RotorOnMount, RotorWheel
from microvib.disturbance.wheel_spectra import to_wheel_frame
from microvib.disturbance.wheel_synthesis import measure

CENTRE = np.array([0.0, 0.0, 0.05])
ROTOR = RotorOnMount.from_modes(mass=0.8, transverse_inertia=4e-4, polar_inertia=5.6e-4, radial_hz=380.0,
                                radial_damping=0.015, axial_hz=240.0, axial_damping=0.02, rocking_hz=150.0,
                                rocking_damping=0.012)


def _harmonics(orders, coefficients, phases):
    return Harmonics(np.array(orders, float), np.array(coefficients, float), np.array(phases, float))


SOURCES = {"radial_force": _harmonics([1.0, 2.37, 5.1, 9.8], [3e-7, 3e-8, 2e-8, 1e-8], [0.3, 1.0, 2.0, 4.4]),
           "axial_force": _harmonics([1.0, 3.3, 7.05], [5e-8, 2e-8, 1e-8], [0.5, 2.5, 0.9]),
           "rocking_moment": _harmonics([1.0, 2.37, 7.7], [8e-9, 1e-9, 6e-10], [1.2, 0.1, 4.0]),
           "axial_moment": _harmonics([6.0], [3e-10], [0.7])}


def test_the_transmissibility_is_the_source_at_rest_and_falls_above_the_modes():
    f = np.array([1e-6, 2000.0])
    for e in (0.0, 0.02):
        t = replace(ROTOR, elastic_centre=e).transmissibility(f, 40.0)
        np.testing.assert_allclose(t[0], np.eye(2), atol=1e-9)            # a rigid mount passes the sources
        assert abs(t[1, 0, 0]) < 0.06 and abs(t[1, 1, 1]) < 0.06           # far above every mode: little
    assert abs(ROTOR.axial_transmissibility(1e-6) - 1) < 1e-9
    assert abs(ROTOR.axial_transmissibility(2400.0)) < 0.02


def test_the_decoupled_rotor_is_the_modal_form_exactly():
    """A rotor whose elastic centre is its centre of mass: the radial and axial modes as 'mount' modes and the
    rocking as 'rotor' whirls, each with a share of one, give its transmissibility to rounding, both branches."""
    modes = ROTOR.wheel_modes()
    f = np.geomspace(5.0, 2000.0, 400)
    for nu in (10.0, 60.0, 105.0):
        t_fwd, t_bwd = ROTOR.transmissibility(f, nu), ROTOR.transmissibility(-f, nu)
        np.testing.assert_allclose(branch_gain(modes, "radial_force", f, nu, "+"), t_fwd[:, 0, 0], rtol=1e-10)
        np.testing.assert_allclose(branch_gain(modes, "rocking_moment", f, nu, "+"), t_fwd[:, 1, 1], rtol=1e-10)
        np.testing.assert_allclose(np.abs(branch_gain(modes, "rocking_moment", f, nu, "-")), np.abs(t_bwd[:, 1, 1]),
                                   rtol=1e-10)
        np.testing.assert_allclose(amplification(modes, "axial_force", f, nu), ROTOR.axial_transmissibility(f),
                                   rtol=1e-10)
        # the whirls: roots of the determinant, the formula's frequencies (rounding of the quartic's roots)
        roots, _ = ROTOR.whirls(nu)
        rocking = sorted([whirl_frequency("forward_whirl", 150.0, ROTOR.gyroscopic, nu),
                          -whirl_frequency("backward_whirl", 150.0, ROTOR.gyroscopic, nu)])
        np.testing.assert_allclose(sorted(r for r in roots if abs(abs(r) - 380) > 50), rocking, rtol=1e-4)
    # a mount mode passes the mass-on-spring transmissibility; a 'rotor' whirl, one branch only
    m = WheelMode("axial", 100.0, 0.02, {"axial_force": 1.0}, 0.0, "mount")
    r = 2.0
    assert amplification((m,), "axial_force", 100.0 * r, 5.0) == pytest.approx((1 + 0.04j * r) / (1 - r**2 + 0.04j * r))
    assert abs(amplification((m,), "axial_force", 100.0, 5.0) - (1 + 0.04j) / 0.04j) < 1e-12
    whirl = WheelMode("backward_whirl", 100.0, 0.02, {"rocking_moment": 1.0}, 1.0, "rotor")
    assert amplification((whirl,), "rocking_moment", 80.0, 30.0) == 1.0
    assert floor_gain((whirl,), "rocking_moment", 1e-3, 30.0) == pytest.approx(1.0, rel=1e-5)


def test_an_old_wheel_files_modes_still_amplify_as_they_did():
    """A mode written before transmissions were named reads as the phenomenological amplification: one far from
    the mode, one plus its gain at it."""
    m = (WheelMode("axial", 100.0, 0.02, {"axial_force": 4.0}),)
    assert m[0].transmission == "resonant"
    assert abs(amplification(m, "axial_force", 100.0, 10.0) - 5.0) < 1e-12
    assert abs(abs(amplification(m, "axial_force", 10.0, 10.0)) - 1) < 0.01
    assert abs(abs(amplification(m, "axial_force", 1000.0, 10.0)) - 1) < 0.01


def test_coupled_modes_are_the_roots_of_the_determinant():
    rotor = replace(ROTOR, elastic_centre=0.03)
    freq, zeta = rotor.whirls(50.0)
    assert np.sum(freq > 0) == 2 and np.sum(freq < 0) == 2 and np.all(zeta > 0)
    for f in freq:
        t = rotor.transmissibility(np.array([f]), 50.0)[0]
        assert np.max(np.abs(t)) > 10                                      # a resonance there


@pytest.mark.engine
def test_the_engine_wheel_passes_what_the_derivation_says():
    """The rotor integrated in MuJoCo, decoupled and coupled, its imbalance its own mass distribution: every tone
    it puts on the table is the derived transmissibility times its source, to the engine's accuracy."""
    pytest.importorskip("mujoco", reason="MuJoCo engine not installed (pip install microvib[verify])")
    from microvib.machine.wheel_engine import record_engine_wheel, speed_loop_transmission

    rng = np.random.default_rng(7)
    for e in (0.0, 0.02):
        wheel = RotorWheel(replace(ROTOR, elastic_centre=e), SOURCES, {}, CENTRE)
        for rpm in (1500.0, 5400.0):
            rec = record_engine_wheel(wheel, speed_rpm=rpm, duration=1.5, rate=5000.0, rng=rng)
            nu = rpm / 60
            local = to_wheel_frame(rec.wrench, (0, 0, 1), CENTRE)
            orders = np.array(sorted({float(h) for hm in SOURCES.values() for h in hm.orders}))
            phasors = extract_tones(rec.time, local, orders * nu) * np.exp(-1j * orders * rec.angle[0])[:, None]
            w2 = (2 * np.pi * nu) ** 2
            for h, got in zip(orders, phasors):
                source = {}                                   # every channel's source at this order
                for channel, hm in SOURCES.items():
                    for hh, c, p in zip(hm.orders, hm.coefficients, hm.phases):
                        if hh == h:
                            source[channel] = c * w2 * np.exp(1j * p)
                # the wheel plane's forward circular parts, through the derived matrix
                plane = wheel.rotor.transmissibility(np.array([h * nu]), nu)[0] @ np.array(
                    [source.get("radial_force", 0), source.get("rocking_moment", 0)])
                expected = np.array([plane[0], plane[1], source.get("axial_force", 0) * ROTOR.axial_transmissibility(
                    h * nu), source.get("axial_moment", 0) * speed_loop_transmission(h * nu)])
                measured = np.array([(got[1] - 1j * got[0]) / 2, (got[4] - 1j * got[3]) / 2, got[2], got[5]])
                scale = np.array([1.0, 1.0, 1.0, 1.0]) * np.abs(expected)
                for k in range(4):
                    if scale[k] > 0:
                        assert abs(measured[k] - expected[k]) < 2e-3 * scale[k], (e, rpm, h, k, measured, expected)
                    else:                 # nothing where there is no source (leakage of the others' physics)
                        assert abs(measured[k]) < 1e-3 * np.abs(expected).max(), (e, rpm, h, k, measured)


@pytest.mark.engine
def test_the_whirls_come_out_of_the_integration():
    """The engine's floor alone: the forward and backward parts of its rocking moment peak where the gyroscopic
    rotor's whirls are, and their levels are the derived transmissibility's."""
    pytest.importorskip("mujoco", reason="MuJoCo engine not installed (pip install microvib[verify])")
    from microvib.machine.wheel_engine import record_engine_wheel

    wheel = RotorWheel(ROTOR, {}, {"rocking_moment": 1e-4, "radial_force": 1e-3}, CENTRE)
    nu = 90.0
    rec = record_engine_wheel(wheel, speed_rpm=60 * nu, duration=24.0, rate=5000.0, rng=np.random.default_rng(3))
    local = to_wheel_frame(rec.wrench, (0, 0, 1), CENTRE)
    f, p = signal.welch(local[:, 3] + 1j * local[:, 4], fs=5000.0, nperseg=8192, return_onesided=False)
    model = wheel.wheel_model()
    for branch, kind in (("+", "forward_whirl"), ("-", "backward_whirl")):
        side = f > 20 if branch == "+" else f < -20
        peak = abs(f[side][np.argmax(p[side])])
        fine = np.linspace(0.8, 1.2, 4001) * whirl_frequency(kind, 150.0, ROTOR.gyroscopic, nu)
        derived = fine[np.argmax(model.floor.at("rocking_moment", fine, model.modes, nu, branch))]
        assert abs(peak - derived) < 1.5 * (f[1] - f[0]), (branch, peak, derived)      # where the derivation peaks
        assert derived == pytest.approx(whirl_frequency(kind, 150.0, ROTOR.gyroscopic, nu), rel=0.01)
    # the levels: the derived PSD of each branch, averaged over bands of 32 lines (white source, ZOH at the steps)
    for branch in ("+", "-"):
        side = (f > 30) & (f < 1500) if branch == "+" else (f < -30) & (f > -1500)
        fa = np.abs(f[side])
        ratio = p[side] / (model.floor.at("rocking_moment", fa, model.modes, nu, branch) ** 2
                           * np.sinc(fa / (8 * 5000.0)) ** 2)
        bands = ratio[: ratio.size // 32 * 32].reshape(-1, 32).mean(axis=1)
        assert np.mean(ratio) == pytest.approx(1.0, abs=0.02)
        assert np.all(np.abs(bands - 1) < 0.35)


@pytest.mark.engine
def test_wheel_record_synthesis_agrees_with_the_engine():
    """`wheel record` synthesises the same physical wheel from its modal form: its tones and its floor (each branch
    of the rocking moment) are the engine's, within the floor's own scatter."""
    pytest.importorskip("mujoco", reason="MuJoCo engine not installed (pip install microvib[verify])")
    from microvib.machine.wheel_engine import record_engine_wheel

    wheel = RotorWheel(ROTOR, SOURCES, {"radial_force": 3e-5, "axial_force": 1e-5, "rocking_moment": 1e-6,
                                        "axial_moment": 1e-7}, CENTRE)
    nu = 70.0
    rng = np.random.default_rng(12)
    engine = record_engine_wheel(wheel, speed_rpm=60 * nu, duration=16.0, rate=5000.0, rng=rng)
    t, w, _, _ = measure(replace(wheel.wheel_model(), speed=SpeedProfile(0, 0)), duration=16.0, rate=5000.0,
                         rng=rng, speed_rpm=60 * nu)
    orders = np.array(sorted({float(h) for hm in SOURCES.values() for h in hm.orders}))
    a, noise = extract_tones(engine.time, engine.wrench, orders * nu, return_noise=True)
    b = extract_tones(t, w, orders * nu)
    clear = np.abs(a) > 200 * noise[None, :]                  # tones the floor moves by under 0.5 %
    assert np.sum(clear) >= 15
    np.testing.assert_allclose(np.abs(a[clear]), np.abs(b[clear]), rtol=0.01)
    for k, (lo, hi) in enumerate(((0, 2), (3, 5))):
        e = to_wheel_frame(engine.wrench, (0, 0, 1), CENTRE)
        s = to_wheel_frame(w, (0, 0, 1), CENTRE)
        fe, pe = signal.welch(e[:, lo] + 1j * e[:, lo + 1], fs=5000.0, nperseg=4096, return_onesided=False)
        _, ps = signal.welch(s[:, lo] + 1j * s[:, lo + 1], fs=5000.0, nperseg=4096, return_onesided=False)
        keep = (np.abs(fe) > 30) & (np.abs(fe) < 1500)
        ratio = pe[keep] / ps[keep]
        assert np.median(ratio) == pytest.approx(1.0, abs=0.08), k
