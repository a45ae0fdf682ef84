"""The compiled per-sample kernels themselves (numba): one sample's Newton-Euler pass, momentum matrix, mass
matrix and bias, the fixed-step RK4 loop, and the parallel drivers over a trajectory.

:mod:`.compiled` wraps them for arrays with a leading sample axis; its docstring lists what each computes and
how the tests hold them to the numpy path. Everything here is private to that module.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

#: Samples per block of the parallel loops: each block owns its scratch arrays.
BLOCK = 512

# The parallel drivers are compiled with fastmath={"nnan", "ninf"} only: LLVM may assume finite numbers
# (the callers check inputs and outputs for finiteness), but may not reassociate, contract into FMAs or
# approximate. With full fast-math a freshly compiled kernel and the same kernel loaded from the cache
# rounded differently (3e-15 in a plan), so the same inputs gave different bytes on the first run;
# with these flags every run gives the same bits (tests/test_reliability.py), 5-10 % slower than full
# fast-math.


# --- 3-vector algebra on tuples -------------------------------------------------

@njit(inline="always")
def _add(a, b):
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


@njit(inline="always")
def _sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


@njit(inline="always")
def _mul(s, a):
    return (s * a[0], s * a[1], s * a[2])


@njit(inline="always")
def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@njit(inline="always")
def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@njit(inline="always")
def _row(arr, i):
    return (arr[i, 0], arr[i, 1], arr[i, 2])


@njit(inline="always")
def _matvec(M, a):
    return (M[0, 0] * a[0] + M[0, 1] * a[1] + M[0, 2] * a[2],
            M[1, 0] * a[0] + M[1, 1] * a[1] + M[1, 2] * a[2],
            M[2, 0] * a[0] + M[2, 1] * a[1] + M[2, 2] * a[2])


@njit(inline="always")
def _rotation(R, angles_sample):
    """``R`` of eq. (2) (X-Y-Z fixed angles, corrected as in kinematics.rotation_matrix), in place."""
    g, b, a = angles_sample
    cg, sg, cb, sb, ca, sa = np.cos(g), np.sin(g), np.cos(b), np.sin(b), np.cos(a), np.sin(a)
    R[0, 0] = ca * cb
    R[0, 1] = ca * sb * sg - sa * cg
    R[0, 2] = ca * sb * cg + sa * sg
    R[1, 0] = sa * cb
    R[1, 1] = sa * sb * sg + ca * cg
    R[1, 2] = sa * sb * cg - ca * sg
    R[2, 0] = -sb
    R[2, 1] = cb * sg
    R[2, 2] = cb * cg


@njit(inline="always")
def _inertia_in_base(I_B, R, I_P):
    """``R I R^T`` in place."""
    for i in range(3):
        for j in range(3):
            s = 0.0
            for a in range(3):
                for b in range(3):
                    s += R[i, a] * I_P[a, b] * R[j, b]
            I_B[i, j] = s


@njit
def _solve6(A, x):
    """Solve ``A y = x`` in place (Gaussian elimination, partial pivoting); A is destroyed."""
    n = 6
    for col in range(n):
        piv = col
        big = abs(A[col, col])
        for r in range(col + 1, n):
            if abs(A[r, col]) > big:
                big, piv = abs(A[r, col]), r
        if piv != col:
            for c in range(n):
                A[col, c], A[piv, c] = A[piv, c], A[col, c]
            x[col], x[piv] = x[piv], x[col]
        inv = 1.0 / A[col, col]
        for r in range(col + 1, n):
            f = A[r, col] * inv
            if f != 0.0:
                for c in range(col, n):
                    A[r, c] -= f * A[col, c]
                x[r] -= f * x[col]
    for r in range(n - 1, -1, -1):
        s = x[r]
        for c in range(r + 1, n):
            s -= A[r, c] * x[c]
        x[r] = s / A[r, r]


# --- one sample -----------------------------------------------------------------

@njit(inline="always")
def _newton_euler_scratch():
    """Work arrays of :func:`_newton_euler`: R, R I R^T, J^T, right-hand side, leg axes."""
    return np.empty((3, 3)), np.empty((3, 3)), np.empty((6, 6)), np.empty(6), np.empty((6, 3))


@njit(inline="always")
def _momentum_scratch():
    """Work arrays of :func:`_momentum_matrix`: R, R I R^T, one leg's momentum map, A."""
    return np.empty((3, 3)), np.empty((3, 3)), np.empty((6, 3)), np.empty((6, 6))


@njit
def _newton_euler(geo, par, q, nu, dnu, R, I_B, J, rhs, axes, out_forces, out_wrench):
    """Leg forces and base wrench at one sample (dynamics.newton_euler + mount_wrench).

    ``geo`` rows: base joints (0-5), platform joints in {P} (6-11), first
    u-joint axes (12-17), platform origin (18), mount point (19), platform
    centroid in {P} (20), platform inertia rows (21-23). ``par``: platform
    mass, upper mass, lower mass, upper centroid distance, lower centroid
    distance, leg inertia sum, stiffness, damping, nominal leg lengths (8-13).
    """
    m, mu, ml, ru, rl, isum, k, c = par[0], par[1], par[2], par[3], par[4], par[5], par[6], par[7]
    _rotation(R, (q[3], q[4], q[5]))
    origin = _add(_row(geo, 18), (q[0], q[1], q[2]))
    O = _row(geo, 19)
    v, w, dv, dw = (nu[0], nu[1], nu[2]), (nu[3], nu[4], nu[5]), (dnu[0], dnu[1], dnu[2]), (dnu[3], dnu[4], dnu[5])
    sum_known = (0.0, 0.0, 0.0)
    sum_known_moment = (0.0, 0.0, 0.0)
    base_force = (0.0, 0.0, 0.0)      # sum of the base's pull on the legs, less the actuator part
    base_moment = (0.0, 0.0, 0.0)
    for i in range(6):
        b = _row(geo, i)
        r = _matvec(R, _row(geo, 6 + i))                                   # R p_i
        leg = _sub(_add(origin, r), b)                                     # eq. (1)
        length = np.sqrt(_dot(leg, leg))                                   # eq. (5)
        u = _mul(1.0 / length, leg)
        vp = _add(v, _cross(w, r))                                         # eq. (3)
        ap = _add(_add(dv, _cross(dw, r)), _cross(w, _cross(w, r)))        # eq. (13)
        ldot = _dot(u, vp)                                                 # eq. (6)
        omega = _mul(1.0 / length, _cross(u, vp))                          # eq. (11)
        eps = _sub(_mul(1.0 / length, _cross(u, ap)), _mul(2.0 * ldot / length, omega))  # eq. (12)
        uddot = _sub(_cross(eps, u), _mul(_dot(omega, omega), u))
        upper_a = _sub(ap, _mul(ru, uddot))                                # eq. (19)
        lower_a = _mul(rl, uddot)                                          # eq. (21)
        dH_leg = _add(_add(_mul(mu * (length - ru), _cross(u, upper_a)),   # eq. (51)
                           _mul(ml * rl, _cross(u, lower_a))), _mul(isum, eps))
        a1 = _row(geo, 12 + i)
        a2 = _cross(u, a1)
        a2 = _mul(1.0 / np.sqrt(_dot(a2, a2)), a2)
        h = _cross(a1, a2)                                                 # u-joint moment axis
        moment_u = _dot(u, dH_leg) / _dot(u, h)                            # eq. (52)
        transverse = _mul(1.0 / length, _cross(_sub(dH_leg, _mul(moment_u, h)), u))  # eq. (56)
        axial = mu * _dot(u, upper_a) + k * (length - par[8 + i]) + c * ldot        # eq. (54)
        known = _add(transverse, _mul(axial, u))
        sum_known = _add(sum_known, known)
        sum_known_moment = _add(sum_known_moment, _cross(r, known))
        ru_ = _cross(r, u)
        for j in range(3):
            J[j, i] = u[j]                                                 # J^T, eq. (50)
            J[3 + j, i] = ru_[j]
            axes[i, j] = u[j]
        # eq. (57) without the actuator: on_leg_at_b = mu a_u + ml a_l - known + f u
        at_b = _sub(_add(_mul(mu, upper_a), _mul(ml, lower_a)), known)
        arm = _sub(b, O)
        base_force = _add(base_force, at_b)
        base_moment = _add(base_moment, _add(_cross(arm, at_b), _mul(moment_u, h)))
    # Platform (eq. 44) with the centroid acceleration of eq. (23) as docs/paper.md corrects it.
    rc = _matvec(R, _row(geo, 20))
    a_c = _add(_add(dv, _cross(dw, rc)), _cross(w, _cross(w, rc)))
    _inertia_in_base(I_B, R, geo[21:24])
    dH = _add(_matvec(I_B, dw), _cross(w, _matvec(I_B, w)))
    f_lin = _add(_mul(m, a_c), sum_known)
    f_ang = _add(_add(dH, _cross(rc, _mul(m, a_c))), sum_known_moment)
    for j in range(3):
        rhs[j] = f_lin[j]
        rhs[3 + j] = f_ang[j]
    _solve6(J, rhs)                                                        # J^T F = rhs
    for i in range(6):
        f = rhs[i]
        out_forces[i] = f
        u = _row(axes, i)
        arm = _sub(_row(geo, i), O)
        base_force = _add(base_force, _mul(f, u))
        base_moment = _add(base_moment, _mul(f, _cross(arm, u)))
    for j in range(3):                                                     # eqs. (59-60)
        out_wrench[j] = -base_force[j]
        out_wrench[3 + j] = -base_moment[j]


@njit(inline="always")
def _leg_momentum(u, length, upper, lower, vp, mu, ml, ru, rl, isum):
    """Linear and angular momentum (about O) of one leg for joint velocity ``vp`` (eqs. 11, 16, 20)."""
    omega = _mul(1.0 / length, _cross(u, vp))
    udot = _cross(omega, u)
    upper_v = _sub(vp, _mul(ru, udot))
    lower_v = _mul(rl, udot)
    p = _add(_mul(mu, upper_v), _mul(ml, lower_v))
    hh = _add(_add(_cross(upper, _mul(mu, upper_v)), _cross(lower, _mul(ml, lower_v))), _mul(isum, omega))
    return p, hh


@njit
def _momentum_matrix(geo, par, q, R, I_B, G, A):
    """``A(q)`` with ``[P; H_O] = A nu`` at one sample (dynamics.momentum_matrix), in place; ``G`` is scratch."""
    m, mu, ml, ru, rl, isum = par[0], par[1], par[2], par[3], par[4], par[5]
    _rotation(R, (q[3], q[4], q[5]))
    origin = _add(_row(geo, 18), (q[0], q[1], q[2]))
    O = _row(geo, 19)
    rc = _matvec(R, _row(geo, 20))
    arm_c = _sub(_add(origin, rc), O)
    _inertia_in_base(I_B, R, geo[21:24])
    for i in range(6):
        for j in range(6):
            A[i, j] = 0.0
    for j in range(3):
        e = (1.0 if j == 0 else 0.0, 1.0 if j == 1 else 0.0, 1.0 if j == 2 else 0.0)
        p = _mul(m, e)                                   # v = e_j
        hh = _cross(arm_c, p)
        pw = _mul(m, _cross(e, rc))                      # omega = e_j: v_c = e_j x R c
        hw = _add(_cross(arm_c, pw), (I_B[0, j], I_B[1, j], I_B[2, j]))
        for a in range(3):
            A[a, j] += p[a]
            A[3 + a, j] += hh[a]
            A[a, 3 + j] += pw[a]
            A[3 + a, 3 + j] += hw[a]
    for i in range(6):
        b = _row(geo, i)
        r = _matvec(R, _row(geo, 6 + i))
        joint = _add(origin, r)
        leg = _sub(joint, b)
        length = np.sqrt(_dot(leg, leg))
        u = _mul(1.0 / length, leg)
        upper = _sub(_sub(joint, _mul(ru, u)), O)        # upper centroid relative to O
        lower = _sub(_add(b, _mul(rl, u)), O)
        # G: momentum per unit joint velocity v_p = e_j; the twist enters through v_p = v + omega x r (eq. 3)
        for j in range(3):
            e = (1.0 if j == 0 else 0.0, 1.0 if j == 1 else 0.0, 1.0 if j == 2 else 0.0)
            p, hh = _leg_momentum(u, length, upper, lower, e, mu, ml, ru, rl, isum)
            for a in range(3):
                G[a, j] = p[a]
                G[3 + a, j] = hh[a]
        for j in range(3):
            e = (1.0 if j == 0 else 0.0, 1.0 if j == 1 else 0.0, 1.0 if j == 2 else 0.0)
            exr = _cross(e, r)
            for a in range(6):
                A[a, j] += G[a, j]
                A[a, 3 + j] += G[a, 0] * exr[0] + G[a, 1] * exr[1] + G[a, 2] * exr[2]


@njit(inline="always")
def _pose_rate(q, nu, out):
    """``dq/dt`` from the twist: ``omega = E(angles) d(angles)/dt`` solved in closed form."""
    b, a = q[4], q[5]
    cb, sb, ca, sa = np.cos(b), np.sin(b), np.cos(a), np.sin(a)
    wx, wy, wz = nu[3], nu[4], nu[5]
    g_rate = (ca * wx + sa * wy) / cb
    out[0], out[1], out[2] = nu[0], nu[1], nu[2]
    out[3] = g_rate
    out[4] = -sa * wx + ca * wy
    out[5] = wz + g_rate * sb


@njit(inline="always")
def _mass_and_bias(geo, par, q, nu, unit, R, I_B, J, rhs, axes, bias, wr_bias, col, wr, Phi, W):
    """``bias`` (forces at ``dnu/dt = 0``) and the columns of ``Phi`` (leg forces per unit ``dnu/dt``) and ``W``
    (base wrench per unit ``dnu/dt``) at ``(q, nu)``: seven Newton-Euler passes. Forces and wrench are affine
    in ``dnu/dt``, so these give both exactly."""
    for j in range(6):
        unit[j] = 0.0
    _newton_euler(geo, par, q, nu, unit, R, I_B, J, rhs, axes, bias, wr_bias)
    for j in range(6):
        unit[j] = 1.0
        _newton_euler(geo, par, q, nu, unit, R, I_B, J, rhs, axes, col, wr)
        unit[j] = 0.0
        for a in range(6):
            Phi[a, j] = col[a] - bias[a]
            W[a, j] = wr[a] - wr_bias[a]


@njit(cache=True)
def _state_derivative(geo, par, y, forces, out):
    """``d/dt [q, nu]`` at one state under given leg forces (the ODE of :func:`microvib.mechanics.simulation.simulate`)."""
    R, I_B, J, rhs, axes = _newton_euler_scratch()
    bias, col, wr, wr_bias, unit = np.empty(6), np.empty(6), np.empty(6), np.empty(6), np.zeros(6)
    Phi, W = np.empty((6, 6)), np.empty((6, 6))
    q, nu = y[:6], y[6:]
    _mass_and_bias(geo, par, q, nu, unit, R, I_B, J, rhs, axes, bias, wr_bias, col, wr, Phi, W)
    for j in range(6):
        out[6 + j] = forces[j] - bias[j]
    _solve6(Phi, out[6:])
    _pose_rate(q, nu, out[:6])



# --- parallel drivers -----------------------------------------------------------

@njit(parallel=True, cache=True, fastmath={"nnan", "ninf"})
def _id_wrench_loop(geo, par, pose, twist, twist_rate, forces, wrench):
    n = pose.shape[0]
    for blk in prange((n + BLOCK - 1) // BLOCK):
        R, I_B, J, rhs, axes = _newton_euler_scratch()
        for s in range(blk * BLOCK, min(n, blk * BLOCK + BLOCK)):
            _newton_euler(geo, par, pose[s], twist[s], twist_rate[s], R, I_B, J, rhs, axes, forces[s], wrench[s])


@njit(parallel=True, cache=True, fastmath={"nnan", "ninf"})
def _twist_from_momentum_loop(geo, par, pose, momentum, twist, pose_rate):
    n = pose.shape[0]
    for blk in prange((n + BLOCK - 1) // BLOCK):
        R, I_B, G, A = _momentum_scratch()
        for s in range(blk * BLOCK, min(n, blk * BLOCK + BLOCK)):
            _momentum_matrix(geo, par, pose[s], R, I_B, G, A)
            for j in range(6):
                twist[s, j] = momentum[s, j]
            _solve6(A, twist[s])
            _pose_rate(pose[s], twist[s], pose_rate[s])


@njit(parallel=True, cache=True, fastmath={"nnan", "ninf"})
def _twist_rate_for_wrench_loop(geo, par, pose, twist, wrench_wanted, twist_rate, forces, wrench):
    n = pose.shape[0]
    for blk in prange((n + BLOCK - 1) // BLOCK):
        R, I_B, J, rhs, axes = _newton_euler_scratch()
        _, _, G, A = _momentum_scratch()
        zero = np.zeros(6)
        for s in range(blk * BLOCK, min(n, blk * BLOCK + BLOCK)):
            # wrench = -A dnu/dt - (dA/dt) nu and the second term is the wrench at dnu/dt = 0
            _newton_euler(geo, par, pose[s], twist[s], zero, R, I_B, J, rhs, axes, forces[s], wrench[s])
            for j in range(6):
                twist_rate[s, j] = wrench[s, j] - wrench_wanted[s, j]
            _momentum_matrix(geo, par, pose[s], R, I_B, G, A)
            _solve6(A, twist_rate[s])
            _newton_euler(geo, par, pose[s], twist[s], twist_rate[s], R, I_B, J, rhs, axes, forces[s], wrench[s])


@njit(parallel=True, cache=True, fastmath={"nnan", "ninf"})
def _twist_rate_for_forces_loop(geo, par, pose, twist, forces_given, twist_rate):
    n = pose.shape[0]
    for blk in prange((n + BLOCK - 1) // BLOCK):
        y, dy = np.empty(12), np.empty(12)
        for s in range(blk * BLOCK, min(n, blk * BLOCK + BLOCK)):
            y[:6], y[6:] = pose[s], twist[s]
            _state_derivative(geo, par, y, forces_given[s], dy)
            twist_rate[s] = dy[6:]


@njit(inline="always")
def _leg_rates(geo, q, nu, R, out):
    """Leg extension rates (6,) at ``(q, nu)`` (eq. 6), into ``out``."""
    _rotation(R, (q[3], q[4], q[5]))
    origin = _add(_row(geo, 18), (q[0], q[1], q[2]))
    v, w = (nu[0], nu[1], nu[2]), (nu[3], nu[4], nu[5])
    for i in range(6):
        r = _matvec(R, _row(geo, 6 + i))
        leg = _sub(_add(origin, r), _row(geo, i))
        out[i] = _dot(leg, _add(v, _cross(w, r))) / np.sqrt(_dot(leg, leg))


@njit(inline="always")
def _leg_strokes(geo, par, q, R, out):
    """Each leg's stroke (6,), its length less the nominal (eqs. 1, 5), at pose ``q``, into ``out``."""
    _rotation(R, (q[3], q[4], q[5]))
    origin = _add(_row(geo, 18), (q[0], q[1], q[2]))
    for i in range(6):
        leg = _sub(_add(origin, _matvec(R, _row(geo, 6 + i))), _row(geo, i))
        out[i] = np.sqrt(_dot(leg, leg)) - par[8 + i]


@njit(parallel=True, cache=True, fastmath={"nnan", "ninf"})
def _leg_motion_loop(geo, par, pose, twist, stroke, rate):
    n = pose.shape[0]
    for blk in prange((n + BLOCK - 1) // BLOCK):
        R = np.empty((3, 3))
        for s in range(blk * BLOCK, min(n, blk * BLOCK + BLOCK)):
            q, nu = pose[s], twist[s]
            _rotation(R, (q[3], q[4], q[5]))
            origin = _add(_row(geo, 18), (q[0], q[1], q[2]))
            v, w = (nu[0], nu[1], nu[2]), (nu[3], nu[4], nu[5])
            for i in range(6):
                r = _matvec(R, _row(geo, 6 + i))
                leg = _sub(_add(origin, r), _row(geo, i))                 # eq. (1)
                length = np.sqrt(_dot(leg, leg))                          # eq. (5)
                stroke[s, i] = length - par[8 + i]
                rate[s, i] = _dot(leg, _add(v, _cross(w, r))) / length    # eq. (6)


@njit(cache=True)
def _cumulative_integral(rate, first, dt, start, weights, out):
    """``out[0] = start``, ``out[j+1] = out[j] + int`` of ``rate`` over interval ``first + j`` (six-point rule).

    ``weights[p]`` integrates interval ``[k, k+1]`` from the six samples
    starting at ``k - p`` (p = 2 inside, shifted at the ends of ``rate``).
    """
    m, c = rate.shape
    for j in range(c):
        out[0, j] = start[j]
    for k in range(first, m - 1):
        s0 = min(max(k - 2, 0), m - 6)
        p = k - s0
        for j in range(c):
            acc = 0.0
            for i in range(6):
                acc += weights[p, i] * rate[s0 + i, j]
            out[k - first + 1, j] = out[k - first, j] + dt * acc
