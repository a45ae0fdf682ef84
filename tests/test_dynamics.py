import numpy as np
import pytest
from reference import reference_inverse_dynamics
from tests_helpers import motion as _motion
from tests_helpers import time_derivative

from microvib import dynamics as dyn
from microvib import kinematics as kin
from microvib.mechanics.simulation import simulate


def test_base_wrench_is_minus_momentum_rate(any_model):
    """Newton-Euler base wrench (eqs. 51-60) == -d/dt of the total momentum of the 13 bodies."""
    t = np.linspace(0.0, 0.2, 7)
    q, tw, twr = _motion(5, t)
    wrench = dyn.base_wrench(any_model, q, tw, twr)
    rate = time_derivative(lambda tk: dyn.momentum(any_model, *_motion(5, tk)[:2]), t, 2e-4)
    np.testing.assert_allclose(wrench, -rate, rtol=1e-6, atol=1e-6 * np.abs(wrench).max())


def test_momentum_matrix_is_linear_map(any_model):
    q, tw, _ = _motion(2, np.array([0.01, 0.05]))
    A = dyn.momentum_matrix(any_model, q)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", A, tw), dyn.momentum(any_model, q, tw), rtol=1e-12,
                               atol=1e-15)


def test_inverse_dynamics_is_consistent_with_mass_matrix(any_model):
    """J^T (F(q, nu, a) - F(q, nu, 0)) == M(q) a: Newton-Euler agrees with the Lagrangian M (eq. 48)."""
    rng = np.random.default_rng(4)
    q, tw, _ = _motion(9, np.array([0.02, 0.09, 0.13]))
    acc = rng.normal(size=(3, 6)) * 20
    J = kin.leg_jacobian(any_model, q)
    diff = dyn.inverse_dynamics(any_model, q, tw, acc) - dyn.inverse_dynamics(any_model, q, tw, 0 * acc)
    lhs = np.einsum("nji,nj->ni", J, diff)
    rhs = np.einsum("nij,nj->ni", dyn.mass_matrix(any_model, q), acc)
    np.testing.assert_allclose(lhs, rhs, rtol=1e-10, atol=1e-12 * np.abs(rhs).max())


def test_mass_matrix_from_kinetic_energy_by_differencing(any_model):
    """M is the Hessian of T in the twist: check it against the body-by-body kinetic energy."""
    q, _, _ = _motion(1, np.array([0.03]))
    rng = np.random.default_rng(0)
    M = dyn.mass_matrix(any_model, q)[0]
    assert np.allclose(M, M.T, rtol=0, atol=1e-14)
    assert np.all(np.linalg.eigvalsh(M) > 0)
    for _ in range(5):
        tw = rng.normal(size=(1, 6))
        lk = kin.leg_kinematics(any_model, q, tw)
        R = lk.platform.rotation[0]
        vc = tw[0, :3] + np.cross(tw[0, 3:], R @ any_model.platform_com)
        T = 0.5 * any_model.platform_mass * vc @ vc + 0.5 * tw[0, 3:] @ R @ any_model.platform_inertia @ R.T @ tw[0, 3:]
        T += 0.5 * any_model.upper_mass * np.sum(lk.upper_com_velocity**2)
        T += 0.5 * any_model.lower_mass * np.sum(lk.lower_com_velocity**2)
        T += 0.5 * any_model.leg_inertia_sum * np.sum(lk.angular_velocity**2)
        assert dyn.kinetic_energy(any_model, q, tw)[0] == pytest.approx(T, rel=1e-12)


def test_vectorised_equals_per_sample_reference(any_model):
    t = np.linspace(0.0, 0.3, 25)
    q, tw, twr = _motion(13, t)
    ref_forces, ref_wrench = reference_inverse_dynamics(any_model, q, tw, twr)
    np.testing.assert_allclose(dyn.inverse_dynamics(any_model, q, tw, twr), ref_forces, rtol=1e-11,
                               atol=1e-11 * np.abs(ref_forces).max())
    np.testing.assert_allclose(dyn.base_wrench(any_model, q, tw, twr), ref_wrench, rtol=1e-11,
                               atol=1e-11 * np.abs(ref_wrench).max())


def test_upward_acceleration_pushes_mount_down(paper_model):
    wrench = dyn.base_wrench(paper_model, np.zeros(6), np.zeros(6), [0, 0, 1.0, 0, 0, 0])[0]
    assert wrench[2] < 0
    assert np.allclose(wrench[[0, 1, 3, 4, 5]], 0, atol=1e-12)
    assert -wrench[2] > paper_model.platform_mass   # the legs move too


def test_forward_then_inverse_dynamics_returns_driving_forces(any_model):
    """Simulate under smooth leg forces; inverse dynamics of the result gives them back."""
    amp = np.array([1.0, -0.7, 0.5, 0.9, -1.2, 0.4])
    freq = np.array([7.0, 13.0, 29.0, 41.0, 53.0, 71.0])

    def force(t):
        return amp * np.sin(2 * np.pi * freq * t) * np.sin(np.pi * min(t, 0.05) / 0.1) ** 2

    t = np.linspace(0.0, 0.15, 1501)
    traj = simulate(any_model, force, t, integrator="reference")
    assert np.abs(traj.pose[:, :3]).max() > 1e-5
    # Accelerations by differentiating the simulated twist (quintic spline), not from the integrator.
    from scipy.interpolate import make_interp_spline
    twist_rate = make_interp_spline(t, traj.twist, k=5).derivative()(t)
    forces = dyn.inverse_dynamics(any_model, traj.pose, traj.twist, twist_rate)
    inner = slice(20, -20)
    np.testing.assert_allclose(forces[inner], traj.leg_forces[inner], atol=1e-5 * np.abs(amp).max())


def test_free_undamped_vibration_conserves_energy(paper_model):
    q0 = np.array([2e-3, -1e-3, 1.5e-3, 8e-3, -5e-3, 1e-2])
    t = np.linspace(0.0, 0.5, 201)
    traj = simulate(paper_model, lambda _t: np.zeros(6), t, initial_pose=q0, integrator="reference")
    energy = dyn.kinetic_energy(paper_model, traj.pose, traj.twist) + dyn.potential_energy(paper_model, traj.pose)
    assert np.abs(traj.twist).max() > 1e-3
    assert np.ptp(energy) / energy[0] < 1e-8


def test_damping_dissipates_energy(eccentric_model):
    q0 = np.array([2e-3, -1e-3, 1.5e-3, 8e-3, -5e-3, 1e-2])
    t = np.linspace(0.0, 0.3, 61)
    traj = simulate(eccentric_model, lambda _t: np.zeros(6), t, initial_pose=q0, integrator="reference")
    energy = dyn.kinetic_energy(eccentric_model, traj.pose, traj.twist) + dyn.potential_energy(eccentric_model, traj.pose)
    assert np.all(np.diff(energy) < 0)


def test_bounded_motion_gives_no_dc_force(paper_model):
    """The base wrench is purely inertial: over whole periods of a periodic motion it averages to zero."""
    t = np.linspace(0.0, 1.0, 4001)[:-1]     # one period of every component (integer Hz)
    w = 2 * np.pi * np.array([3.0, 5.0, 7.0, 2.0, 4.0, 6.0])
    a = np.array([2e-3, 1e-3, 1e-3, 1e-2, 1e-2, 1e-2])
    q, qd, qdd = a * np.sin(w * t[:, None]), a * w * np.cos(w * t[:, None]), -a * w**2 * np.sin(w * t[:, None])
    tw, twr = kin.twist_from_pose_rates(q, qd, qdd)
    wrench = dyn.base_wrench(paper_model, q, tw, twr)
    assert np.abs(wrench.mean(axis=0)).max() < 1e-9 * np.abs(wrench).max()
