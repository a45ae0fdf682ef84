"""The rig's fast path: the linear machine and chain discretised exactly at the drive rate, against the nonlinear
rig, the exact sampled zero-order-hold system, itself in blocks, and its fall-back where the motion is large."""

from __future__ import annotations

import dataclasses
from importlib import resources

import numpy as np
import pytest
from scipy import signal

from microvib import load_model, load_rig
from microvib.files.targets import read_target
from microvib.machine.drive_path import DrivePath
from microvib.machine.sampled_rig import SampledRig
from microvib.mechanics.small_motion import state_space
from microvib.planning.exact import plan_exact
from tests_helpers import relative_rms_difference as _relative

DATA = resources.files("microvib.data")


@pytest.fixture(scope="module")
def table4():
    design = load_model()
    target = read_target(DATA / "table4_tones.csv", design.simulator.mount_point)
    plan = plan_exact(design.simulator, target, sample_rate=20_000.0, duration=0.5, ramp=0.1)
    return plan.trajectory.time, plan.trajectory.leg_forces


@pytest.mark.parametrize("hold, delay", [("zoh", 0.0), ("zoh", 3.3e-4), ("none", 0.0), ("none", 2.1e-4)])
def test_fast_path_is_the_nonlinear_rig_on_table4(table4, hold, delay):
    """The example rig (plate, sensor resonances, anti-alias filter, cross talk, noise), held or smooth, late or
    not: the linear path measures what the nonlinear one does, noise and all, to within 1e-4 (measured: 3e-6
    held, 3e-5 smooth, the smooth one's the fine chain's interpolation of the wrench); the second-order one as
    well, closer held (measured 3e-7, the nonlinear rig's own integration)."""
    t, f = table4
    rig = dataclasses.replace(load_rig(DATA / "example_rig.toml").rig, path=DrivePath(hold, delay))
    fast = dataclasses.replace(rig, fidelity="linear").run(t, f)
    slow = dataclasses.replace(rig, fidelity="nonlinear").run(t, f)
    second = dataclasses.replace(rig, fidelity="second-order").run(t, f)
    assert fast.fidelity == "linear" and slow.fidelity == "nonlinear" and second.fidelity == "second-order"
    assert np.max(_relative(slow.measured, fast.measured)) < 1e-4
    assert fast.linearisation_error < 1e-4
    np.testing.assert_allclose(fast.raw, slow.raw, atol=1e-4 * np.abs(slow.raw).max())
    assert np.max(_relative(slow.measured, second.measured)) < 1e-4
    if hold == "zoh":
        assert np.max(_relative(slow.measured, second.measured)) < 0.3 * np.max(_relative(slow.measured,
                                                                                           fast.measured))
    # its estimate: the linear one's times the correction's measured size (the plate's channels: the noise, the
    # same in both plays, cancels), both far under the nonlinear rig's own integration here
    rms = lambda a: np.sqrt(np.mean(a**2, axis=0))      # noqa: E731
    correction = np.max(rms(second.raw - fast.raw)) / np.max(rms(second.raw))
    assert 0.8 < second.linearisation_error / (fast.linearisation_error * correction) < 1.25
    auto = dataclasses.replace(rig, fidelity="auto").run(t, f)
    assert auto.fidelity == "linear"


def _played(name, sample_rate, duration, kinds):
    """The example rig as built (plate, chain, noise) playing its design's exact plan of a shipped target, at
    each fidelity of ``kinds``."""
    design = load_model()
    target = read_target(DATA / name, design.simulator.mount_point)
    plan = plan_exact(design.simulator, target, sample_rate=sample_rate, duration=duration, ramp=0.1)
    t, f = plan.trajectory.time, plan.trajectory.leg_forces
    rig = load_rig(DATA / "example_rig.toml").rig
    return [dataclasses.replace(rig, fidelity=kind).run(t, f) for kind in kinds]


def test_fast_path_is_the_nonlinear_rig_on_the_example_tones():
    """The example tones (40-880 Hz): within 1e-4 RMS of the largest channel of its kind (measured 1.5e-6),
    under the fast path's own estimate of its error (1.1e-5), so that ``auto`` plays them linear."""
    fast, slow, auto = _played("example_tones.csv", 20_000.0, 0.5, ("linear", "nonlinear", "auto"))
    difference = np.max(_relative(slow.measured, fast.measured))
    assert difference < 1e-4 and difference <= fast.linearisation_error < 1e-4
    assert auto.fidelity == "linear"


@pytest.mark.parametrize("hold", ["zoh", "none"])
def test_second_order_path_is_the_nonlinear_rig_on_a_run_up_through_the_modes_and_auto_plays_it(hold):
    """A wheel's run-up through the suspension modes (1.7-40 Hz in 8 s), the largest motion of the shipped
    targets. The linear machine is off the nonlinear one by 1.0e-3 RMS on Fz (its second-order terms), as its
    own estimate says (8.1e-4); with the second-order correction by 2.0e-6 held and 9.7e-6 smooth (the
    nonlinear rig's own fine chain there). ``auto`` finds the linear estimate over its limit and plays the
    second-order machine: the same bytes."""
    design = load_model()
    target = read_target(DATA / "run_up_through_modes.toml", design.simulator.mount_point)
    plan = plan_exact(design.simulator, target, sample_rate=10_000.0, duration=8.0, ramp=0.1)
    t, f = plan.trajectory.time, plan.trajectory.leg_forces
    rig = dataclasses.replace(load_rig(DATA / "example_rig.toml").rig, path=DrivePath(hold, 0.0))
    fast, second, slow, auto = (dataclasses.replace(rig, fidelity=kind).run(t, f)
                                for kind in ("linear", "second-order", "nonlinear", "auto"))
    linear_difference = np.max(_relative(slow.measured, fast.measured))
    assert 0.5 < fast.linearisation_error / linear_difference < 2.0
    assert np.max(_relative(slow.measured, second.measured)) < 2e-5
    assert np.max(_relative(slow.measured, second.measured)) < 0.02 * linear_difference
    # its estimate (the linear one's times the correction's measured size, 3.9e-7) reads low against the 2.0e-6
    # measured held, in which the nonlinear rig's own integration (about 1e-6 at any amplitude) is, and the
    # 9.7e-6 smooth, the nonlinear rig's fine chain
    ratio = second.linearisation_error / np.max(_relative(slow.measured, second.measured))
    assert (0.1 if hold == "zoh" else 0.01) < ratio < 1.0
    assert auto.fidelity == "second-order"
    np.testing.assert_array_equal(auto.measured, second.measured)


def test_fast_path_is_the_exact_sampled_zero_order_hold_system():
    """Without delay, the fast path is scipy's zero-order-hold discretisation of the continuous machine and chain
    (cont2discrete, then dlsim), to rounding."""
    rig = load_rig(DATA / "example_rig.toml").rig
    fs = 10_000.0
    ideal = dataclasses.replace(rig, plate=None, cross_talk=None, sensitivity_error=0.0, natural_frequency=None,
                                damping_ratio=None, noise_density=0.0)
    analog = ideal._chains(fs)[0]
    sampled = SampledRig(rig.machine, analog, np.eye(6), 1 / fs, 0.0)
    # the same system built directly: machine, then each channel's mount and anti-alias filter
    A_m, B_m, C_m, D_m = state_space(rig.machine)
    u = np.random.default_rng(4).standard_normal((3000, 6))
    expected = np.empty((u.shape[0], 6))
    for c in range(6):
        sys_c = signal.StateSpace(A_m, B_m, C_m[c:c + 1], D_m[c:c + 1])
        for A, B, C in analog._sections(c):
            sys_c = _series(sys_c, A, B, C)
        d = signal.cont2discrete((sys_c.A, sys_c.B, sys_c.C, sys_c.D), 1 / fs, method="zoh")
        _, y, _ = signal.dlsim(d[:4] + (1 / fs,), u)
        expected[:, c] = y[:, 0]
    got = sampled.run(u)
    np.testing.assert_allclose(got, expected, atol=1e-9 * np.abs(expected).max())


def _series(sys1, A2, B2, C2):
    """``sys1`` (one output) followed by the strictly proper SISO filter ``(A2, B2, C2)``."""
    n1, n2 = sys1.A.shape[0], A2.shape[0]
    A = np.zeros((n1 + n2, n1 + n2))
    A[:n1, :n1], A[n1:, n1:], A[n1:, :n1] = sys1.A, A2, np.outer(B2, sys1.C[0])
    B = np.concatenate([sys1.B, np.outer(B2, sys1.D[0])])
    C = np.concatenate([np.zeros(n1), C2])[None, :]
    return signal.StateSpace(A, B, C, np.zeros((1, sys1.B.shape[1])))


def test_fast_path_in_blocks_is_the_fast_path_whole(table4):
    t, f = table4
    rig = dataclasses.replace(load_rig(DATA / "example_rig.toml").rig, fidelity="linear",
                              path=DrivePath("zoh", 2.7e-4))
    whole = rig.run(t, f).measured
    cuts = [0, 1234, 1235, 4000, t.size]
    pieces = list(rig.run_blocks([(t[a:b], f[a:b]) for a, b in zip(cuts, cuts[1:]) if b > a]))
    np.testing.assert_allclose(np.concatenate([p.measured for p in pieces]), whole, rtol=1e-12,
                               atol=1e-12 * np.abs(whole).max())
    # a smooth DAC's spline is built per block from its neighbours (as the nonlinear rig's): the same to its halo
    smooth = dataclasses.replace(rig, path=DrivePath("none", 2.7e-4))
    whole = smooth.run(t, f).measured
    pieces = list(smooth.run_blocks([(t[a:b], f[a:b]) for a, b in zip(cuts, cuts[1:]) if b > a]))
    np.testing.assert_allclose(np.concatenate([p.measured for p in pieces]), whole, atol=1e-6 * np.abs(whole).max())
    # the second-order correction's own state carried from block to block, as the linear one's (the correction
    # is some 1e-5 of the signal here: one dropped at a cut would show a million times over the tolerance)
    for path in (DrivePath("zoh", 2.7e-4), DrivePath("none", 2.7e-4)):
        second = dataclasses.replace(rig, fidelity="second-order", path=path)
        whole = second.run(t, f).measured
        pieces = list(second.run_blocks([(t[a:b], f[a:b]) for a, b in zip(cuts, cuts[1:]) if b > a]))
        np.testing.assert_allclose(np.concatenate([p.measured for p in pieces]), whole, rtol=1e-12,
                                   atol=1e-11 * np.abs(whole).max())


def test_a_kept_discretisation_starts_every_play_from_rest(table4):
    """Plays share the machine's discretisation (kept with it), never its state: a play after another is the
    play on a machine that played nothing, and the largest motion is each play's own."""
    t, f = table4
    rig = dataclasses.replace(load_rig(DATA / "example_rig.toml").rig, fidelity="linear",
                              path=DrivePath("zoh", 2.7e-4))
    first = rig.run(t, f)
    rig.run(t[:3000], 3.0 * f[:3000])                         # another drive between, three times the force
    again = rig.run(t, f)
    np.testing.assert_array_equal(again.measured, first.measured)
    assert again.linearisation_error == first.linearisation_error
    fresh = dataclasses.replace(rig, machine=dataclasses.replace(rig.machine))      # nothing kept
    np.testing.assert_array_equal(fresh.run(t, f).measured, first.measured)


def test_auto_plays_a_large_motion_on_the_nonlinear_machine(table4):
    """A drive far beyond micro-vibration (the legs moved by a hundredth of their length): auto says nonlinear,
    linear is refused where the legs reach their end stops."""
    t, f = table4
    rig = load_rig(DATA / "example_rig.toml").rig
    big = dataclasses.replace(rig, machine=rig.machine.replace(max_force=None), fidelity="auto")
    run = big.run(t[:2000], 3000 * f[:2000])
    assert run.fidelity == "nonlinear"


@pytest.mark.engine
@pytest.mark.parametrize("delay", [0.0, 2.1e-4])
def test_fast_path_is_the_engine_on_table4(table4, delay):
    """The linear machine sampled exactly against MuJoCo, which nobody here wrote, integrating the full nonlinear
    machine on its own: the same drive (the quintic spline both read; late, the engine player's by its transform,
    the rig's by reading its spline late), the wrench on an ideal transducer. They differ by the engine's step (RK4 at the drive rate) and the
    linearisation; the engine agrees with our own nonlinear model to 1e-3 of the peak (test_engine.py)."""
    pytest.importorskip("mujoco", reason="MuJoCo engine not installed (pip install microvib[verify])")
    from microvib.files.measurement_table import rig_from_table
    from microvib.machine.engine import EnginePlayer
    t, f = table4
    model = load_model().simulator
    fast = dataclasses.replace(rig_from_table(model, {}, DrivePath("none", delay)), fidelity="linear").run(t, f)
    engine = EnginePlayer(model, delay=delay).play(t, f)
    assert fast.fidelity == "linear"
    assert np.max(_relative(engine, fast.measured)) < 1e-3
