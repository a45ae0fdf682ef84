"""The linear rig discretised exactly at the drive rate: machine, mount, transducer and analog chain in one system.

About its pose the machine is linear (:func:`~microvib.mechanics.small_motion.state_space`), and so are the mount,
the plate's channels, the sensors' resonances and the anti-alias filter (:mod:`~microvib.machine.measurement`). In
series they are one continuous system from the six drive inputs to the analog channels::

    x_m' = A_m x_m + B_m u,          wrench = C_m x_m + D_m u
    x_c' = A_c x_c + B_c P wrench,   channel_i = C_ci x_ci      (a flat channel: (P wrench)_i itself)

A held drive (the DAC's zero-order hold), delayed by ``tau = (d + delta / h) h`` (whole samples ``d``, the
fraction ``delta`` in ``[0, h)``), is over each sample interval ``[t_k, t_k + h)`` the sample ``u_(k-d-1)`` until
``t_k + delta`` and ``u_(k-d)`` after; so the state advances exactly as::

    x_k+1 = Phi x_k + Gamma_a u_(k-d-1) + Gamma_b u_(k-d),
    Phi = e^(A h),  Gamma_b = int_0^(h - delta) e^(A s) ds B,  Gamma_a = e^(A (h - delta)) int_0^delta e^(A s) ds B

(the step-invariant transform with a fractional delay: the modified z-transform). A flat channel reads the wrench
just before the sample (the ADC shares the DAC's clock), ``C_m x_k + D_m u_(k-d-1)``.

A smooth DAC's drive is the quintic spline through the samples read ``tau`` late (exactly, not rounded). Over
``[t_k, t_k + h)`` its argument runs over two pieces, split at the sample ``t_(k-d)``; on each, of length ``L``, the
spline is ``sum_j a_j s^j`` (its Taylor coefficients at the piece's start), and the piece adds
``sum_j int_0^L e^(A (L - s)) s^j ds B a_j`` to the state, carried to the interval's end: exact for the spline
(:meth:`SampledRig.run_smooth`). Each mode of ``A`` is
advanced in closed form (``e^(mu h)``, ``(e^(mu s) - 1) / mu``) by one first-order recursion (compiled); the
modes come from the blocks, the machine's and each channel's filter's, the
eigenvectors of the coupled system built from them (``A`` is block lower-triangular), so that alike channels'
repeated poles cost nothing in conditioning. Only the drive-rate samples are computed: no fine steps.

The rig rounds a held drive's delay to its fine step, and its nonlinear machine and analog chain integrate at that
step; this system uses the same rounded delay and is exact for the linear machine, so the two differ by the
linearisation (``|x| / L``) and by the fine chain's interpolation of the wrench, ``(pi f / f_fine)^2 / 3``.
"""

from __future__ import annotations

import copy

import numpy as np

from .._threads import one_blas_thread

from ..mechanics.lti import modal_recursion
from ..mechanics.second_order import Residual
from ..mechanics.small_motion import state_space
from .measurement import _cascade

#: Samples computed together (their modal states stay in the processor's cache).
CHUNK = 4096
#: The pose is read at every this many samples for the excursion (the motion is far below the drive rate).
POSE_EVERY = 4


def discretised(machine, analog, plate, step: float, delay: float, chain_key,
                second_order: bool = False) -> "SampledRig":
    """:class:`SampledRig` of ``machine`` behind ``analog`` and ``plate`` (None: the ideal transducer), started from
    rest. The discretisation is kept with the machine, by the chain's values (``chain_key``), the step, the
    delay and the order: the plays of a campaign, each rig with its own noise seed, share it."""
    def compute():
        P = np.eye(6) if plate is None else plate.channels_from_wrench(np.eye(6)).T
        return plate, SampledRig(machine, analog, P, step, delay, second_order)   # the plate held: its id is keyed
    key = ("sampled_rig", chain_key, float(step), float(delay), bool(second_order))
    return machine.derived(key, compute)[1].started()


class SampledRig:
    """The linear rig's drive (n, 6) to analog channels (n, k) at the drive rate, run block by block from rest.

    Parameters
    ----------
    machine : Simulator
    analog : MeasurementChain
        The rig's analog chain (its sections per channel; gains and noise are applied after, by the rig).
    channels_from_wrench : ndarray (k, 6)
        The transducer: the identity, or the plate's channels per wrench.
    step : float
        Drive sample interval ``h`` [s].
    delay : float
        The drive path's delay [s], as the rig plays it (rounded to its fine step).
    second_order : bool
        Add the second-order correction (:mod:`~microvib.mechanics.second_order`): the same system driven by the
        linear motion's residual, read at the samples and taken as linear between them (first-order hold).
    """

    def __init__(self, machine, analog, channels_from_wrench, step: float, delay: float,
                 second_order: bool = False):
        A_m, B_m, C_m, D_m = state_space(machine)
        P = np.asarray(channels_from_wrench, dtype=float)
        k, n_m = P.shape[0], A_m.shape[0]
        filters = [analog._sections(c) for c in range(k)]
        blocks = [None if not f else _cascade(f) for f in filters]
        n = n_m + sum(0 if b is None else b[0].shape[0] for b in blocks)
        A = np.zeros((n, n))
        B = np.zeros((n, 6))
        C = np.zeros((k, n))                    # analog channels from the state
        Dflat = np.zeros((k, 6))                # a flat channel's feedthrough (read just before the sample)
        A[:n_m, :n_m], B[:n_m] = A_m, B_m
        self.residual = Residual(machine) if second_order else None
        B_r, D_r = self.residual.inputs if second_order else (np.zeros((n_m, 0)), np.zeros((6, 0)))
        Bres, Dres = np.zeros((n, B_r.shape[1])), np.zeros((k, B_r.shape[1]))    # the residual's, likewise
        Bres[:n_m] = B_r
        offsets, at = [], n_m
        for c, b in enumerate(blocks):
            if b is None:
                C[c, :n_m], Dflat[c], Dres[c] = P[c] @ C_m, P[c] @ D_m, P[c] @ D_r
                offsets.append(None)
                continue
            Ac, Bc, Cc = b
            m = Ac.shape[0]
            A[at:at + m, at:at + m] = Ac
            A[at:at + m, :n_m] = np.outer(Bc, P[c] @ C_m)
            B[at:at + m] = np.outer(Bc, P[c] @ D_m)
            Bres[at:at + m] = np.outer(Bc, P[c] @ D_r)
            C[c, at:at + m] = Cc
            offsets.append((at, m))
            at += m
        V = self._eigenvectors(A, n_m, A_m, offsets)
        mu = np.einsum("ij,ji->i", np.linalg.solve(V, A), V)          # the diagonal of V^-1 A V
        whole = int(np.floor(delay / step + 1e-9))
        frac = delay - whole * step
        VB = np.linalg.solve(V, B)
        # a real system's modes come in conjugate pairs with conjugate vectors: run one of each, count it twice
        scale = np.max(np.abs(mu))
        upper, real = mu.imag > 1e-9 * scale, np.abs(mu.imag) <= 1e-9 * scale
        keep = upper | real
        weight = np.where(upper, 2.0, 1.0)[keep]
        VBres = np.linalg.solve(V, Bres)[keep]
        mu, VB, V = mu[keep], VB[keep], V[:, keep]
        e_rest = np.exp(mu * (step - frac))
        self.poles = np.exp(mu * step)
        gain_now = _integral(mu, step - frac)[:, None] * VB                       # Gamma_b, modal
        gain_before = (e_rest * _integral(mu, frac))[:, None] * VB                # Gamma_a, modal
        gains = np.concatenate([gain_before, gain_now], axis=1)                   # on [u_(k-d-1), u_(k-d)]
        self._gains = _split_complex(gains)
        self.output = (C @ V) * weight[None, :]
        self.flat = Dflat
        self.pose = V[:6] * weight[None, :]     # the pose x, for the strokes and the linearisation's error
        # the residual r_k, linear between samples: z_k+1 = Phi z_k + (Phi G_b + G_a) r_k, the state z_k + G_b r_k
        ramp = _power_integrals(mu, step, orders=2)
        after = ramp[:, 1] / step                                             # G_b: int e^(mu (h - s)) s / h ds
        self._machine_states = V[:n_m] * weight[None, :]
        self._res_modal = _split_complex(VBres)
        self._res_step, self._res_now = self.poles * after + ramp[:, 0] - after, after
        self._res_flat = Dres
        self._zeta = np.zeros(self.poles.size, dtype=complex)
        self.whole_delay = whole
        self._J = machine.nominal_leg_jacobian
        self._xi = np.zeros(self.poles.size, dtype=complex)
        self._history = np.zeros((whole + 1, 6))   # u_(k-d-1) .. u_(k-1) before this block's first sample
        self.largest_translation = self.largest_rotation = self.largest_stroke = 0.0
        self._squares = np.zeros((2, k))        # the correction's and the channels' sums of squares
        self._kinds = [slice(0, 3), slice(3, 6)] if k == 6 else [slice(0, k)]     # the wrench's, or one kind
        # the smooth DAC: on each sub-interval the spline's Taylor coefficients a_j, j = 0..5, weigh
        # int_0^L e^(mu (L - s)) s^j ds (then carried to the interval's end)
        first, second = _power_integrals(mu, frac), _power_integrals(mu, step - frac)     # (modes, 6) each
        smooth = np.concatenate([(e_rest[:, None] * first)[:, :, None] * VB[:, None, :],
                                 second[:, :, None] * VB[:, None, :]], axis=1).reshape(mu.size, -1)
        self._smooth = _split_complex(smooth)
        self.step, self.delay, self.fraction = float(step), float(delay), float(frac)

    def started(self) -> "SampledRig":
        """This discretisation from rest, as a run of its own: the modes' states, the delay line and the largest
        motion seen start again at zero (the matrices, which never change, are shared)."""
        run = copy.copy(self)
        run._xi, run._zeta = np.zeros_like(self._xi), np.zeros_like(self._zeta)
        run._history = np.zeros_like(self._history)
        run.largest_translation = run.largest_rotation = run.largest_stroke = 0.0
        run._squares = np.zeros_like(self._squares)
        return run

    def run_smooth(self, time, spline):
        """The analog channels (n, k) at ``time`` (n,) for a drive read by ``spline`` (a quintic
        :class:`~microvib.mechanics.simulation.DriveSignal`, zero outside its samples) ``delay`` late.

        Over ``[t_k, t_k + h)`` the spline's argument ``t - delay`` runs from ``t_k - delay`` to the sample
        ``t_(k-d)`` (length ``delta``) and on from it (length ``h - delta``): on each the spline is one quintic,
        whose Taylor coefficients at the sub-interval's start (the fifth derivative, constant there, read at its
        middle) make the exact step. A flat channel reads the wrench at the sample, ``u(t_k - delay)``."""
        t = np.asarray(time, dtype=float)
        starts = (t - self.delay, t - self.delay + self.fraction)
        lengths = (self.fraction, self.step - self.fraction)
        columns = []
        for start, length in zip(starts, lengths):
            for j in range(6):
                at = start + 0.5 * length if j == 5 else start
                columns.append(_derivative(spline, at, j) / _FACTORIAL[j])
        coefficients = np.stack(columns, axis=1).reshape(t.size, -1)       # (n, 2 x 6 orders x 6 legs)
        at_sample = columns[0]                                             # u(t_k - delay)
        out = np.empty((t.size, self.output.shape[0]))
        with one_blas_thread():
            for lo in range(0, t.size, CHUNK):
                hi = min(lo + CHUNK, t.size)
                block = coefficients[lo:hi].T
                forcing = _complex_product(self._smooth, block)
                xi = modal_recursion(self.poles, forcing, self._xi)
                self._xi = self.poles * xi[:, -1] + forcing[:, -1]
                self._track((self.pose @ xi[:, ::POSE_EVERY]).real.T)
                out[lo:hi] = (self.output @ xi).real.T + at_sample[lo:hi] @ self.flat.T
                if self.residual is not None:
                    out[lo:hi] += self._correction(xi, at_sample[lo:hi], out[lo:hi])
        return out

    @staticmethod
    def _eigenvectors(A, n_m, A_m, offsets):
        """Eigenvectors of the block lower-triangular ``A``: the machine's modes carried into each channel's filter
        through ``(mu I - A_c)^-1``, and each filter's own modes on its own states."""
        n = A.shape[0]
        V = np.zeros((n, n), dtype=complex)
        mu_m, W = np.linalg.eig(A_m)
        V[:n_m, :n_m] = W
        column = n_m
        for off in offsets:
            if off is None:
                continue
            at, m = off
            Ac, G = A[at:at + m, at:at + m], A[at:at + m, :n_m]
            for j, mu in enumerate(mu_m):       # the machine's mode j, seen through this channel's filter
                V[at:at + m, j] = np.linalg.solve(mu * np.eye(m) - Ac, G @ W[:, j])
            _, Wc = np.linalg.eig(Ac)
            V[at:at + m, column:column + m] = Wc
            column += m
        return V

    def run(self, drive):
        """The analog channels (n, k) at the drive's samples for the held drive (n, 6), continuing from the last."""
        drive = np.asarray(drive, dtype=float)
        joined = np.concatenate([self._history, drive])
        out = np.empty((drive.shape[0], self.output.shape[0]))
        with one_blas_thread():   # small products: a BLAS pool only spins
            for lo in range(0, drive.shape[0], CHUNK):          # in pieces that stay in the cache
                hi = min(lo + CHUNK, drive.shape[0])
                out[lo:hi] = self._chunk(joined[lo:hi], joined[lo + 1:hi + 1])
        self._history = joined[-(self.whole_delay + 1):]
        return out

    def _chunk(self, before, now):
        """``before`` (m, 6): ``u_(k-d-1)``, the sample played until ``t_k + delta``; ``now``: ``u_(k-d)`` after it.
        The output at sample k is the state there (reached from the interval before it) plus a flat channel's
        feedthrough of ``before``; the state at the next chunk's first sample is kept."""
        stacked = np.concatenate([before, now], axis=1).T                  # (12, m), real
        forcing = _complex_product(self._gains, stacked)                   # (modes, m)
        xi = modal_recursion(self.poles, forcing, self._xi)
        self._xi = self.poles * xi[:, -1] + forcing[:, -1]
        self._track((self.pose @ xi[:, ::POSE_EVERY]).real.T)
        out = (self.output @ xi).real.T + before @ self.flat.T
        if self.residual is not None:     # the drive just after each sample: the delayed one until t_k + delta
            out += self._correction(xi, before if self.fraction > 0 else now, out)
        return out

    @property
    def correction_size(self) -> float:
        """The second-order correction's size so far: its largest channel's RMS over the largest RMS of the
        channels of its kind (forces, moments; a plate's channels are one kind), the linear machine's own error
        on this drive measured."""
        ratios = [np.sqrt(self._squares[0, kind].max() / max(self._squares[1, kind].max(), 1e-300))
                  for kind in self._kinds]
        return float(max(ratios))

    def _correction(self, xi, drive, linear):
        """The second-order correction (m, k) of the channels at the samples whose linear modal states are ``xi``
        (modes, m) under ``drive`` (m, 6) just after them, ``linear`` (m, k) their linear values; its own state
        carried to the next chunk, its size and the channels' kept (:attr:`correction_size`)."""
        residual = self.residual((self._machine_states @ xi).real.T, drive).T        # (n + 6, m)
        modal = _complex_product(self._res_modal, residual)
        forcing = self._res_step[:, None] * modal
        zeta = modal_recursion(self.poles, forcing, self._zeta)
        self._zeta = self.poles * zeta[:, -1] + forcing[:, -1]
        zeta += self._res_now[:, None] * modal
        correction = (self.output @ zeta).real.T + residual.T @ self._res_flat.T
        self._squares += (np.sum(correction**2, axis=0), np.sum((linear + correction) ** 2, axis=0))
        return correction

    def _track(self, pose):
        if pose.size:
            self.largest_translation = max(self.largest_translation, float(np.max(np.abs(pose[:, :3]))))
            self.largest_rotation = max(self.largest_rotation, float(np.max(np.abs(pose[:, 3:]))))
            self.largest_stroke = max(self.largest_stroke, float(np.max(np.abs(pose @ self._J.T))))


def _split_complex(a):
    """``(a.real, a.imag)``, each contiguous (for real products, :func:`_complex_product`)."""
    return np.ascontiguousarray(a.real), np.ascontiguousarray(a.imag)


def _complex_product(gain, real):
    """``(gain_real + i gain_imag) @ real`` for a real right-hand side."""
    out = np.empty((gain[0].shape[0], real.shape[1]), dtype=complex)
    np.matmul(gain[0], real, out=out.real)
    np.matmul(gain[1], real, out=out.imag)
    return out


_FACTORIAL = np.array([1.0, 1.0, 2.0, 6.0, 24.0, 120.0])


def _derivative(spline, t, order: int):
    """The ``order``-th derivative (n, 6) of a :class:`~microvib.mechanics.simulation.DriveSignal`'s spline at
    ``t`` (n,), zero outside its samples (where the drive is zero)."""
    inside = (t >= spline.time[0]) & (t <= spline.time[-1])
    values = spline._spline(np.clip(t, spline.time[0], spline.time[-1]), nu=order)
    return np.where(inside[:, None], values, 0.0)


def _power_integrals(mu, length: float, orders: int = 6):
    """``int_0^length e^(mu (length - s)) s^j ds`` (modes, orders), by its series
    ``length^(j+1) sum_m (mu length)^m j! / (j + m + 1)!`` where ``|mu length|`` is small and by the recursion
    ``I_j = (j I_(j-1) - length^j) / mu`` elsewhere."""
    out = np.zeros((mu.size, orders), dtype=complex)
    if length <= 0:
        return out
    x = mu * length
    small = np.abs(x) < 4.0
    for j in range(orders):
        term = np.full(mu.size, 1.0 / (j + 1), dtype=complex)      # m = 0: j! / (j + 1)!
        total = term.copy()
        for m in range(1, 60):
            term = term * x / (j + m + 1)
            total += term
        series = length ** (j + 1) * total
        if j == 0:
            recursion = np.where(small, 0, (np.exp(x) - 1) / np.where(small, 1, mu))
        else:
            recursion = (j * out[:, j - 1] - length**j) / np.where(small, 1, mu)
        out[:, j] = np.where(small, series, recursion)
    return out


def _integral(mu, length: float):
    """``int_0^length e^(mu s) ds`` per mode (its series where ``mu length`` is small)."""
    x = mu * length
    small = np.abs(x) < 1e-6
    safe = np.where(small, 1.0, mu)
    return np.where(small, length * (1 + x / 2), (np.exp(x) - 1) / safe)
