"""The calibration's least squares on its residual projected onto the Jacobian's columns.

The fit (:mod:`.calibration`) minimises ``|r(z)|^2`` over ``p`` = 99 parameters with ``m`` of about 29 000
residual rows. ``scipy.optimize.least_squares`` (trust-region reflective, exact solver) takes the SVD of the
``m x p`` scaled Jacobian at every iteration: on 2 cores 0.2 s of each 0.45 s iteration, though a Gauss-Newton
step needs only the ``p x p`` triangle of ``J``'s QR factors and ``Q^T r``.

So the solver is given the residual in a basis of ``J``'s own column space. With ``Q`` (``m x p``, orthonormal
columns spanning ``J(z_0)``'s: the thin QR factor, :func:`_orthonormal_basis`)::

    r~(z) = [ Q^T r(z) ;  |r(z) - Q Q^T r(z)| ]          (p + 1 rows)
    J~(z) = [ Q^T J(z) ;  c(z)^T ],   c = J^T r_perp / |r_perp|,   r_perp = r - Q Q^T r

is an exact residual and its exact Jacobian: ``|r~|^2 = |r|^2`` at every ``z`` (Pythagoras), and the gradient
``J~^T r~ = J^T Q Q^T r + J^T r_perp = J^T r`` is the full problem's everywhere. At ``z_0`` itself
``c = 0`` and ``J~^T J~ = J^T J``: the trust-region step is the full problem's step. Away from ``z_0`` the
Gauss-Newton curvature ``J~^T J~`` misses the part of ``J`` that has left ``Q``'s span; when that part exceeds
:data:`DRIFT` of ``|J|`` (Frobenius), the basis is made again at the current point and the solver started
there afresh. The least-squares problem, its bounds and its stopping tests are the library's; only the basis
its steps are computed in moves. A fresh start begins from the library's first trust radius, so the iterates
are not the unprojected fit's; on Table 4 (example rig, 2026-12-22) the calibration ends at the same reduced
chi-square to 6 digits (0.3509798 against 0.3509797) in 11.2 s instead of 19.0 s, and at the paper's simulator
measured at 5 kHz (no credible fit there: 103.35 against 103.32, both stopped by their evaluations) in 19.6 s
instead of 42.4 s.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import qr, solve_triangular
from scipy.optimize import least_squares

#: The part of the Jacobian outside the basis, relative (Frobenius), beyond which the basis is made again. The
#: forward differences' own scatter moves about 1e-2 of the calibration's Jacobian from one point to the next
#: near its optimum (Table 4 on the example rig): the basis is made again for what the mechanics change, not that.
DRIFT = 0.1


class _Rebase(Exception):
    """The Jacobian at ``z`` has left the basis: start again there."""

    def __init__(self, z):
        super().__init__()
        self.z = z


def projected_least_squares(residual, jacobian, z0, *, bounds, xtol: float, ftol: float, max_nfev: int,
                            drift: float = DRIFT):
    """``least_squares(residual, z0, jac=jacobian, bounds=bounds, x_scale=1.0, xtol=xtol, ftol=ftol,
    max_nfev=max_nfev)`` (trust-region reflective), its steps computed on the residual projected onto the
    Jacobian's columns (the module's text). ``jacobian(z)`` is the full ``m x p`` one.

    Returns the library's result with ``x``, ``cost``, ``nfev`` (all the solver's evaluations over its
    restarts), ``status`` and ``message`` as it gives them, ``fun`` the full residual and ``jac`` the full
    Jacobian at ``x``, and ``rebases``: how often the basis was made again.
    """
    kept, evaluations = {}, [0]      # the full residual and Jacobian at the points last asked for

    def full_residual(z):
        key = z.tobytes()
        if kept.get("r_key") != key:
            kept["r_key"], kept["r"] = key, residual(z)
        return kept["r"]

    def full_jacobian(z):
        key = z.tobytes()
        if kept.get("J_key") != key:
            kept["J_key"], kept["J"] = key, jacobian(z)
        return kept["J"]

    z, rebases, Q = np.asarray(z0, dtype=float), 0, None
    while True:
        if Q is None or evaluations[0] < max_nfev:
            Q = _orthonormal_basis(full_jacobian(z))
        left = max_nfev - evaluations[0]

        def projected(x, Q=Q):
            evaluations[0] += 1
            r = full_residual(x)
            a = Q.T @ r
            return np.append(a, np.linalg.norm(r - Q @ a))

        def projected_jacobian(x, Q=Q, start=z.tobytes()):
            J = full_jacobian(x)
            A = Q.T @ J
            outside = np.sqrt(max(0.0, 1.0 - np.vdot(A, A) / _squared_norm(J)))    # |J - Q Q^T J| / |J|
            if x.tobytes() != start and outside > drift:
                raise _Rebase(x.copy())
            r = full_residual(x)
            perp = r - Q @ (Q.T @ r)
            size = np.linalg.norm(perp)
            c = J.T @ perp / size if size > 0 else np.zeros(J.shape[1])
            return np.vstack([A, c])

        try:        # a restart's first evaluation is the point just evaluated: not counted again
            if rebases:
                evaluations[0] -= 1
            solution = least_squares(projected, z, jac=projected_jacobian, bounds=bounds, x_scale=1.0, xtol=xtol,
                                     ftol=ftol, max_nfev=max(1, left + (1 if rebases else 0)))
        except _Rebase as rebase:
            z, rebases = rebase.z, rebases + 1
            continue
        solution.nfev = evaluations[0]
        solution.fun, solution.jac, solution.rebases = full_residual(solution.x), full_jacobian(solution.x), rebases
        return solution



def _squared_norm(a) -> float:
    """``|a|^2`` (Frobenius), summed in ``a``'s own memory order. ``np.vdot`` flattens in C order, so it copies an
    F-ordered array first; the calibration's Jacobian is one (its columns are built as rows), 29 000 x 99 on
    Table 4: 21 ms with the copy against 1.3 ms without (2 cores, one BLAS thread). The sum is the same to
    rounding."""
    flat = a.T if a.flags.f_contiguous and not a.flags.c_contiguous else a
    return float(np.vdot(flat, flat))


def _orthonormal_basis(J):
    """Orthonormal columns spanning ``J``'s (``m x p``, ``m >> p``): Cholesky QR twice (Fukaya et al. 2014:
    two BLAS-3 products instead of Householder's panels, orthonormal to rounding for ``cond(J)`` up to about
    1e7), Householder's QR where ``J^T J`` is too ill-conditioned for it."""
    try:
        Q = J
        for _ in range(2):
            R = np.linalg.cholesky(Q.T @ Q).T
            Q = Q @ solve_triangular(R, np.eye(R.shape[0]), check_finite=False)
        if np.all(np.isfinite(Q)) and np.linalg.norm(Q.T @ Q - np.eye(Q.shape[1])) < 1e-10:
            return Q
    except np.linalg.LinAlgError:
        pass
    return qr(J, mode="economic", check_finite=False)[0]
