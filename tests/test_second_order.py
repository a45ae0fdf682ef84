"""The linear motion's second-order residual (microvib.mechanics.second_order): zero at rest, quadratic in the
motion, the forward dynamics' own to third order; and the corrected fast path against the nonlinear rig with
voice coils behind voltage amplifiers (the back-EMF on the legs' true rates)."""

from __future__ import annotations

import dataclasses
from importlib import resources

import numpy as np
import pytest

from microvib import load_model
from microvib.files.measurement_table import rig_from_table
from microvib.files.targets import read_target
from microvib.machine.drive_path import DrivePath
from microvib.mechanics import compiled
from microvib.mechanics.kinematics import pose_rate_from_twist
from microvib.mechanics.second_order import Residual
from microvib.mechanics.small_motion import state_space
from microvib.planning.commands import commands_for_plan
from microvib.planning.exact import plan_exact
from tests_helpers import relative_rms_difference as _relative

DATA = resources.files("microvib.data")


def _motion(model, scale, samples=50, seed=3):
    """Random states of the linear system (micro-motion: 10 um, 50 urad, their rates) and drives, times ``scale``."""
    rng = np.random.default_rng(seed)
    n = state_space(model)[0].shape[0]
    y = np.zeros((samples, n))
    y[:, :3], y[:, 3:6] = 1e-5 * rng.standard_normal((samples, 3)), 5e-5 * rng.standard_normal((samples, 3))
    y[:, 6:12] = 2 * np.pi * 50.0 * y[:, :6] * rng.standard_normal((samples, 6))
    y[:, 12:] = 0.05 * rng.standard_normal((samples, n - 12))
    return scale * y, scale * rng.standard_normal((samples, 6))


@pytest.mark.parametrize("config", [None, "example_coils.toml"])
def test_residual_is_zero_at_rest_and_quadratic_in_the_motion(config):
    model = load_model(None if config is None else DATA / config).simulator
    residual = Residual(model)
    y, u = _motion(model, 1.0)
    assert np.abs(residual(np.zeros_like(y), np.zeros_like(u))).max() < 1e-12 * np.abs(residual(y, u)).max()
    small, large = residual(0.5 * y, 0.5 * u), residual(y, u)
    # r(s y) = s^2 r2(y) + s^3 r3(y): a quarter, to the relative size of the motion (about 1e-4 here)
    np.testing.assert_allclose(small, 0.25 * large, rtol=0, atol=2e-3 * np.abs(large).max())
    assert np.abs(large).max() > 0


def test_residual_from_one_inverse_dynamics_pass_is_the_forward_dynamics_to_third_order():
    """``M^-1 J^T (F - F_id)``, read off the inverse dynamics at the linear acceleration, against the forward
    dynamics' own ``nu' - a1``; and ``r_q`` against the angle rates' own equation: the same to a relative 1e-3
    of the (second-order) residual, which is itself 1e-4 of the linear terms."""
    model = load_model().simulator
    residual = Residual(model)
    y, u = _motion(model, 1.0)
    r = residual(y, u)
    pose, twist = y[:, :6], y[:, 6:12]
    linear_rate = y @ residual.A.T + u @ residual.B.T
    forward = compiled.twist_rate_for_forces(model, pose, twist, u @ residual.Fu.T) - linear_rate[:, 6:12]
    B_r, D_r = residual.inputs
    np.testing.assert_allclose(r @ B_r[6:12].T, forward, rtol=0, atol=1e-3 * np.abs(forward).max())
    assert np.abs(forward).max() < 1e-3 * np.abs(linear_rate[:, 6:12]).max()
    np.testing.assert_allclose(r @ B_r[:6].T, pose_rate_from_twist(pose, twist) - twist, rtol=1e-12, atol=0)
    wrench = compiled.inverse_dynamics_and_wrench(model, pose, twist, linear_rate[:, 6:12] + forward)[1]
    linear_wrench = y @ residual.C.T + u @ residual.D.T
    np.testing.assert_allclose(r @ D_r.T, wrench - linear_wrench, rtol=0,
                               atol=1e-3 * np.abs(wrench - linear_wrench).max())


def test_second_order_path_with_voltage_amplifiers_is_the_nonlinear_rig_on_a_run_up():
    """The paper's simulator behind voltage amplifiers (example_coils.toml) playing the amplifier commands of a
    run-up through its suspension modes on an ideal transducer: linear 5.1e-4 RMS off the nonlinear rig,
    second-order 2.6e-7 (measured), the back-EMF's residual on the legs' true rates included."""
    model = load_model(DATA / "example_coils.toml").simulator
    target = read_target(DATA / "run_up_through_modes.toml", model.mount_point)
    plan = plan_exact(model, target, sample_rate=10_000.0, duration=8.0, ramp=0.1)
    commands = commands_for_plan(model, plan.trajectory)[0]
    rig = rig_from_table(model, {}, DrivePath("zoh", 0.0))
    fast, second, slow = (dataclasses.replace(rig, fidelity=kind).run(plan.trajectory.time, commands)
                          for kind in ("linear", "second-order", "nonlinear"))
    linear_difference = np.max(_relative(fast.measured, slow.measured))
    assert linear_difference > 1e-4
    assert np.max(_relative(second.measured, slow.measured)) < 1e-3 * linear_difference


def test_on_an_ideal_transducer_at_low_frequency_both_estimates_run_low():
    """The paper's simulator on an ideal transducer (the wrench itself, no plate, no chain) playing the run-up
    through its suspension modes: there the wrench is small beside the springs' second-order force, and the
    linear machine is off by several times its own estimate (measured 7.0e-3 against 9e-4); the second-order
    one by 1.4e-5, its estimate (the linear one's times the correction's measured size) 6.3e-6: within the
    automatic choice's 1e-4, but the estimates are a guide to the order, not bounds."""
    model = load_model().simulator
    target = read_target(DATA / "run_up_through_modes.toml", model.mount_point)
    plan = plan_exact(model, target, sample_rate=10_000.0, duration=8.0, ramp=0.1)
    rig = rig_from_table(model, {}, DrivePath("zoh", 0.0))
    t, f = plan.trajectory.time, plan.trajectory.leg_forces
    fast, second, slow = (dataclasses.replace(rig, fidelity=kind).run(t, f)
                          for kind in ("linear", "second-order", "nonlinear"))
    linear_difference = np.max(_relative(fast.measured, slow.measured))
    second_difference = np.max(_relative(second.measured, slow.measured))
    assert linear_difference > 3 * fast.linearisation_error
    assert second_difference < 1e-4 and second_difference < 1e-2 * linear_difference
    assert 0.2 < second.linearisation_error / second_difference < 1.0
