"""The fixed-step integrator's compiled loop (numba): classical RK4 over a drive table, the mass matrix in
leg-force space factorised (LU with partial pivoting, 6x6) and reused while the pose barely moves.

:func:`microvib.mechanics.compiled.integrate_fixed_step` wraps it; :mod:`microvib.mechanics.simulation`'s
docstring gives the method and its accuracy.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .kernels import _leg_rates, _leg_strokes, _mass_and_bias, _newton_euler, _newton_euler_scratch, _pose_rate


@njit(inline="always")
def _lu6(A, perm):
    """LU factorisation of ``A`` (6, 6) in place, partial pivoting; ``perm[i]`` is the row swapped in at step i."""
    for col in range(6):
        piv = col
        big = abs(A[col, col])
        for r in range(col + 1, 6):
            if abs(A[r, col]) > big:
                big, piv = abs(A[r, col]), r
        perm[col] = piv
        if piv != col:
            for c in range(6):
                A[col, c], A[piv, c] = A[piv, c], A[col, c]
        inv = 1.0 / A[col, col]
        for r in range(col + 1, 6):
            A[r, col] *= inv
            f = A[r, col]
            if f != 0.0:
                for c in range(col + 1, 6):
                    A[r, c] -= f * A[col, c]


@njit(inline="always")
def _lu_solve6(LU, perm, x):
    """Solve with the factors of :func:`_lu6`, ``x`` (6,) in place."""
    for col in range(6):                 # all the row swaps first: L holds its multipliers in their final rows
        piv = perm[col]
        if piv != col:
            x[col], x[piv] = x[piv], x[col]
    for col in range(6):
        for r in range(col + 1, 6):
            x[r] -= LU[r, col] * x[col]
    for r in range(5, -1, -1):
        acc = x[r]
        for c in range(r + 1, 6):
            acc -= LU[r, c] * x[c]
        x[r] = acc / LU[r, r]


@njit(cache=True)
def _fixed_step_loop(geo, par, y0, table, h, substeps, refactor, held, out, out_rate, out_wrench, Phi, perm, q_built,
                     W, guess, built_flag, coil_mode, coil, current, out_current, end_stop, contact):
    """Classical RK4 on ``[q, nu]`` with a step ``h``; the leg forces at the stages come from ``table``.

    ``table[j]`` holds the forces at ``t0 + j h / 2``; with ``held`` the forces
    are constant over each step (a zero-order hold) and the last stage reads
    the step's middle row, the left limit at its end. The leg forces are
    ``Phi(q) dnu/dt + bias(q, nu)`` with the mass matrix ``Phi = J^-T M`` and
    the velocity, spring and damper terms ``bias``. ``Phi`` depends on the
    pose only; it is built (seven Newton-Euler passes) and factorised when the
    pose has moved by more than ``refactor`` (translation over the shortest
    leg, rotation in rad) since it last was. In between, each stage takes one
    Newton step from the previous stage's ``dnu/dt``: one Newton-Euler pass
    gives the exact forces of that guess, and the stored factors solve for
    the rest; the error left is of the order of ``refactor`` times the
    relative change of ``dnu/dt`` between stages (see :mod:`microvib.mechanics.simulation`).
    The base wrench is affine in ``dnu/dt`` as well; its map ``W`` is built
    with ``Phi`` and corrects the guess's wrench the same way.

    ``out[k]`` is the state, ``out_rate[k]`` its ``dnu/dt`` and ``out_wrench[k]``
    the base wrench after ``k * substeps`` steps. ``Phi, perm, q_built, W,
    guess, built_flag`` are the integrator's own state (factors, the pose
    they belong to, the wrench map, the last ``dnu/dt``), read and updated, so
    that a run continued block by block is the same run.

    With ``coil_mode`` 1 (current amplifier with a bandwidth) or 2 (voltage
    amplifier) the table holds amplifier commands and ``current`` (6,), the
    coil currents, is integrated by the same RK4 stages (see
    :mod:`microvib.mechanics.actuators`): ``coil[j]`` = (K, R, L, G, 2 pi f_c) of leg j;
    the legs push with ``K i``. ``out_current`` gets the currents at the samples.

    ``end_stop`` = (stroke s [m], stiffness k [N/m]), with ``s > 0``, are the legs' end stops: a leg whose
    stroke ``x`` is past ``+-s`` is pushed back by ``-k (x -+ s)`` beside its drive, a hard elastic contact
    between its two parts (so it shows in the motion and the base wrench as any leg force does);
    ``contact[0]`` counts the steps that start with a leg on its stop.
    """
    R, I_B, J, rhs, axes = _newton_euler_scratch()
    bias, col, wr, unit = np.empty(6), np.empty(6), np.empty(6), np.zeros(6)
    wr_bias, wrench, wrench0, corr = np.empty(6), np.empty(6), np.empty(6), np.empty(6)
    y, stage_y = y0.copy(), np.empty(12)
    k = np.empty((4, 12))
    force, stage_i, kc, rates, Rl = np.empty(6), np.empty(6), np.zeros((4, 6)), np.empty(6), np.empty((3, 3))
    strokes = np.empty(6)
    length = par[8]
    for i in range(9, 14):
        length = min(length, par[i])
    built = built_flag[0] != 0
    steps = (out.shape[0] - 1) * substeps
    for step in range(steps + 1):
        last = step == steps                 # only the derivative at the final state, for out_rate
        for st in range(1 if last else 4):
            if st == 0:
                for i in range(12):
                    stage_y[i] = y[i]
            else:
                w = h if st == 3 else 0.5 * h
                for i in range(12):
                    stage_y[i] = y[i] + w * k[st - 1, i]
            q, nu = stage_y[:6], stage_y[6:]
            # the stage's drive: at the step's start, middle, middle, end; a held drive (zero-order hold)
            # stays at its step's value up to the end, so the last stage reads the middle row too
            row = 2 * step + (0 if st == 0 else (2 if st == 3 and not held else 1))
            if coil_mode == 0:                   # the table holds leg forces
                for j in range(6):
                    force[j] = table[row, j]
            else:                                # it holds amplifier commands; the coils carry currents
                for j in range(6):
                    stage_i[j] = current[j] if st == 0 else current[j] + (h if st == 3 else 0.5 * h) * kc[st - 1, j]
                    force[j] = coil[j, 0] * stage_i[j]                                   # F = K i
                if coil_mode == 2:               # voltage amplifier: L di/dt = G u - R i - K v
                    _leg_rates(geo, q, nu, Rl, rates)
                    for j in range(6):
                        kc[st, j] = (coil[j, 3] * table[row, j] - coil[j, 1] * stage_i[j]
                                     - coil[j, 0] * rates[j]) / coil[j, 2]
                else:                            # current amplifier with a bandwidth: di/dt = w_c (G u - i)
                    for j in range(6):
                        kc[st, j] = coil[j, 4] * (coil[j, 3] * table[row, j] - stage_i[j])
            if end_stop[0] > 0.0:               # the legs' end stops: a hard elastic contact past +-s
                _leg_strokes(geo, par, q, Rl, strokes)
                touching = False
                for j in range(6):
                    if strokes[j] > end_stop[0]:
                        force[j] -= end_stop[1] * (strokes[j] - end_stop[0])
                        touching = True
                    elif strokes[j] < -end_stop[0]:
                        force[j] -= end_stop[1] * (strokes[j] + end_stop[0])
                        touching = True
                if touching and st == 0 and not last:
                    contact[0] += 1
            moved = 0.0
            if built:
                for j in range(6):
                    moved = max(moved, abs(q[j] - q_built[j]) / (length if j < 3 else 1.0))
            if not built or moved > refactor:
                # Phi and W at this pose, then dnu/dt exactly
                _mass_and_bias(geo, par, q, nu, unit, R, I_B, J, rhs, axes, bias, wr_bias, col, wr, Phi, W)
                for j in range(6):
                    q_built[j] = q[j]
                _lu6(Phi, perm)
                built = True
                for j in range(6):
                    k[st, 6 + j] = force[j] - bias[j]
                _lu_solve6(Phi, perm, k[st, 6:])
                for a in range(6):
                    wrench[a] = wr_bias[a]
                    for j in range(6):
                        wrench[a] += W[a, j] * k[st, 6 + j]
            else:
                # one Newton step from the last stage's dnu/dt: exact forces for the guess (one pass), the
                # remaining force error solved with the stored Phi; what is left is (1 - Phi_0^-1 Phi) times
                # the change of dnu/dt between stages, second order in small quantities
                _newton_euler(geo, par, q, nu, guess, R, I_B, J, rhs, axes, col, wr)
                for j in range(6):
                    corr[j] = force[j] - col[j]
                _lu_solve6(Phi, perm, corr)
                for j in range(6):
                    k[st, 6 + j] = guess[j] + corr[j]
                for a in range(6):                      # the wrench of the guess, corrected the same way
                    wrench[a] = wr[a]
                    for j in range(6):
                        wrench[a] += W[a, j] * corr[j]
            for j in range(6):
                guess[j] = k[st, 6 + j]
            if st == 0:
                for a in range(6):
                    wrench0[a] = wrench[a]
            _pose_rate(q, nu, k[st, :6])
        if step % substeps == 0:
            out[step // substeps] = y
            out_rate[step // substeps] = k[0, 6:]
            out_wrench[step // substeps] = wrench0     # from stage 0, at the sample
            for j in range(6):
                out_current[step // substeps, j] = current[j]
        if last:
            break
        for i in range(12):
            y[i] += h / 6.0 * (k[0, i] + 2.0 * k[1, i] + 2.0 * k[2, i] + k[3, i])
        if coil_mode != 0:
            for j in range(6):
                current[j] += h / 6.0 * (kc[0, j] + 2.0 * kc[1, j] + 2.0 * kc[2, j] + kc[3, j])
    built_flag[0] = 1 if built else 0
