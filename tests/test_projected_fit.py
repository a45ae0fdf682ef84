"""The calibration's least squares in the Jacobian's column space reaches the library's own optimum."""

import numpy as np
import pytest
from scipy.optimize import least_squares

from microvib.loop.projected_fit import projected_least_squares


def _problem(seed=3):
    """Two damped tones in noise (m = 4000 rows, 6 parameters, one bounded where the optimum lies beyond)."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 2.0, 4000)
    true = np.array([1.0, 2.5, 5.0, 0.6, 3.2, 11.0])

    def model(z):
        a1, d1, f1, a2, d2, f2 = z
        return (a1 * np.exp(-d1 * t) * np.sin(2 * np.pi * f1 * t)
                + a2 * np.exp(-d2 * t) * np.sin(2 * np.pi * f2 * t))
    data = model(true) + 0.05 * rng.standard_normal(t.size)

    def residual(z):
        return model(z) - data

    def jacobian(z):
        a1, d1, f1, a2, d2, f2 = z
        e1, e2 = np.exp(-d1 * t), np.exp(-d2 * t)
        s1, c1 = np.sin(2 * np.pi * f1 * t), np.cos(2 * np.pi * f1 * t)
        s2, c2 = np.sin(2 * np.pi * f2 * t), np.cos(2 * np.pi * f2 * t)
        return np.column_stack([e1 * s1, -t * a1 * e1 * s1, 2 * np.pi * t * a1 * e1 * c1,
                                e2 * s2, -t * a2 * e2 * s2, 2 * np.pi * t * a2 * e2 * c2])
    lower = np.array([0.0, 0.0, 4.0, 0.0, 0.0, 10.0])
    upper = np.array([5.0, 10.0, 6.0, 0.55, 10.0, 12.0])      # the second amplitude's bound binds
    return residual, jacobian, np.array([0.5, 1.0, 4.9, 0.3, 1.0, 11.1]), (lower, upper)


def test_the_projected_fit_reaches_the_librarys_optimum_and_returns_the_full_jacobian():
    residual, jacobian, z0, bounds = _problem()
    reference = least_squares(residual, z0, jac=jacobian, bounds=bounds, x_scale=1.0, xtol=1e-12, ftol=1e-14,
                              max_nfev=200)
    fit = projected_least_squares(residual, jacobian, z0, bounds=bounds, xtol=1e-12, ftol=1e-14, max_nfev=200)
    assert reference.status > 0 and fit.status > 0
    assert fit.rebases >= 1                          # the start is far: the basis was made again on the way
    assert fit.nfev <= 2 * reference.nfev            # without the new bases: 31 evaluations against 10
    uncertainty = np.sqrt(np.diag(np.linalg.inv(reference.jac.T @ reference.jac))) * 0.05
    assert np.max(np.abs(fit.x - reference.x) / uncertainty) < 1e-4
    assert fit.x[3] == pytest.approx(0.55, abs=1e-6)   # on its bound, as the library's
    assert 0.5 * np.sum(fit.fun ** 2) == pytest.approx(reference.cost, rel=1e-10)
    np.testing.assert_array_equal(fit.fun, residual(fit.x))
    np.testing.assert_array_equal(fit.jac, jacobian(fit.x))


def test_the_projected_fit_keeps_to_its_evaluations():
    residual, jacobian, z0, bounds = _problem(seed=4)
    calls = [0]

    def counted(z):
        calls[0] += 1
        return residual(z)
    fit = projected_least_squares(counted, jacobian, z0, bounds=bounds, xtol=1e-12, ftol=1e-14, max_nfev=5)
    assert fit.nfev <= 5 and calls[0] <= 5
    np.testing.assert_array_equal(fit.jac, jacobian(fit.x))


def test_the_jacobians_squared_norm_is_numpys_for_every_memory_order_and_copies_no_f_ordered_array():
    """``_squared_norm`` is ``np.vdot(a, a)`` to rounding whatever ``a``'s layout (C, F as the calibration builds its
    Jacobian, a strided view), and on an F-ordered array it allocates nothing of the array's size (numpy's vdot
    copies it to C order first)."""
    import tracemalloc

    from microvib.loop.projected_fit import _squared_norm
    rng = np.random.default_rng(11)
    c_order = rng.standard_normal((3000, 40))
    f_order = np.asfortranarray(c_order)
    for a in (c_order, f_order, c_order[::2, 1::3], f_order.T):
        assert _squared_norm(a) == pytest.approx(float(np.sum(a * a)), rel=1e-13)
    tracemalloc.start()
    _squared_norm(f_order)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert peak < f_order.nbytes / 10
