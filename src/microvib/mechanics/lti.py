"""Continuous linear systems in time, integrated exactly for an input that is linear between samples.

A continuous system ``x' = A x + B u``, ``y = C x + D u`` driven by an input
that goes linearly from ``u(t_k+)`` just after sample ``k`` to ``u(t_k+1 -)``
just before the next (so it may jump at the samples, as a held drive makes
a wrench jump) advances over one step ``h`` exactly as

    x_k+1 = Phi x_k + (G0 - G1) u(t_k+) + G1 u(t_k+1 -),

with ``Phi = e^{A h}``, ``G0 = int_0^h e^{A s} ds B`` (a constant input) and
``G1 = (1/h) int_0^h e^{A (h - s)} s ds B`` (a ramp), all read off one
matrix exponential of ``[[A, B, 0], [0, 0, I], [0, 0, 0]] h`` (Van Loan,
"Computing integrals involving the matrix exponential", 1978). In the modal
coordinates of ``Phi`` each mode is a first-order complex recursion,
``xi_k+1 = lambda xi_k + v_k``, which one compiled loop (:func:`modal_recursion`) runs at C
speed and which stays accurate whatever the system's order (a polynomial
transfer function of high order would not). The output is read at the
samples, where the state is continuous; a feedthrough ``D`` reads the input
just after the sample.

Used for the rig's analog chain (:mod:`microvib.machine.measurement`) and for the
small-motion model's response to a measured record in the calibration
(:func:`microvib.mechanics.small_motion.state_space`).
"""

from __future__ import annotations

import numpy as np
from numba import njit
from scipy.linalg import expm

#: Eigenvector matrices conditioned worse than this are taken as a repeated pole (see :class:`DiscreteLTI`).
MAX_MODAL_CONDITION = 1e8


class DiscreteLTI:
    """``(A, B, C, D)`` (n states, m inputs, p outputs) discretised at ``step`` for inputs linear between samples.

    Where ``A`` has a full set of eigenvectors the step is integrated mode by
    mode in closed form (``e^{mu h}``, ``(e^{mu h} - 1) / mu``, ...); a
    repeated pole (two equal filter sections in series) makes that basis
    singular, and the step is then the matrix exponential's, its poles split
    by a relative 1e-7 of ``A``'s rows if need be, a change far below any
    tolerance of the systems modelled here.
    """

    def __init__(self, A, B, C, D=None, *, step: float):
        A, B, C = (np.atleast_2d(np.asarray(a, dtype=float)) for a in (A, B, C))
        n, m = B.shape
        self.step = h = float(step)
        self.outputs = C.shape[0]
        self.D = np.zeros((self.outputs, m)) if D is None else np.atleast_2d(np.asarray(D, dtype=float))
        mu, V = np.linalg.eig(A)
        if np.linalg.cond(V) <= MAX_MODAL_CONDITION:
            # modal: xi' = mu xi + V^-1 B u, each mode integrated in closed form over the step
            Vinv = np.linalg.inv(V)
            x = mu * h
            small = np.abs(x) < 1e-4
            safe = np.where(small, 1.0, x)
            e = np.exp(x)
            g0 = np.where(small, h * (1 + x / 2 + x**2 / 6), h * (e - 1) / safe)            # int_0^h e^{mu s} ds
            g1 = np.where(small, h * (0.5 + x / 6 + x**2 / 24), h * (e - 1 - x) / safe**2)  # (1/h) int e^{mu(h-s)} s ds
            VB = Vinv @ B
            self.poles = e
            self.ga = (g0 - g1)[:, None] * VB
            self.gb = g1[:, None] * VB
            self.cv = C @ V
            return
        for attempt in range(2):        # a defective A: the matrix exponential, poles split if need be
            M = np.zeros((n + 2 * m, n + 2 * m))
            M[:n, :n], M[:n, n:n + m], M[n:n + m, n + m:] = A, B, np.eye(m)
            E = expm(M * h)
            Phi, G0, G1 = E[:n, :n], E[:n, n:n + m], E[:n, n + m:] / h
            lam, V = np.linalg.eig(Phi)
            if np.linalg.cond(V) <= MAX_MODAL_CONDITION or attempt:
                break
            A = A * (1 + 1e-7 * np.arange(n) / n)[:, None]
        Vinv = np.linalg.inv(V)
        self.poles = lam                                    #: (n,) discrete poles
        self.ga = Vinv @ (G0 - G1)                          #: (n, m) modal gain on u(t_k+)
        self.gb = Vinv @ G1                                 #: (n, m) modal gain on u(t_k+1 -)
        self.cv = C @ V                                     #: (p, n)

    def start(self) -> "DiscreteLTIRun":
        """A run from rest."""
        return DiscreteLTIRun(self)

    def simulate(self, after, before=None) -> np.ndarray:
        """The output (k, p) at each sample of one whole input from rest (:meth:`DiscreteLTIRun.run`)."""
        return self.start().run(after, before)


class DiscreteLTIRun:
    """A :class:`DiscreteLTI` applied block by block, its state carried."""

    def __init__(self, system: DiscreteLTI):
        self.system = system
        self._xi = np.zeros(system.poles.size, dtype=complex)
        self._last_after = np.zeros(system.ga.shape[1])

    def run(self, after, before=None) -> np.ndarray:
        """Outputs (k, p) at the samples for inputs ``after`` (k, m), the input just after each sample, and
        ``before`` (k, m), just before it (None: the same, an input that does not jump). The first sample of
        the first block follows rest (no input before it)."""
        s = self.system
        after = np.asarray(after, dtype=float)
        before = after if before is None else np.asarray(before, dtype=float)
        previous = np.concatenate([self._last_after[None], after[:-1]])        # u(t_k-1 +)
        drive = previous @ s.ga.T + before @ s.gb.T                            # (k, n)
        xi = np.empty(drive.shape, dtype=complex)
        if xi.shape[0]:         # xi_k = lam xi_k-1 + drive_k: the recursion's start is the first sample's state
            forcing = np.concatenate([drive[1:].T, np.zeros((drive.shape[1], 1))], axis=1).astype(complex)
            xi = modal_recursion(s.poles.astype(complex), forcing, s.poles * self._xi + drive[0]).T
            self._xi = xi[-1].copy()
            self._last_after = after[-1].copy()
        return (xi @ s.cv.T).real + after @ s.D.T


@njit(cache=True)
def modal_recursion(poles, forcing, start):
    """``xi[j, k] = poles[j] xi[j, k-1] + forcing[j, k-1]``, ``xi[j, 0] = start[j]``: each mode's first-order
    recursion (one compiled loop; the modes' different poles would take one ``lfilter`` call each)."""
    modes, m = forcing.shape
    xi = np.empty((modes, m), dtype=np.complex128)
    for j in range(modes):
        lam, x = poles[j], start[j]
        for k in range(m):
            xi[j, k] = x
            x = lam * x + forcing[j, k]
    return xi
