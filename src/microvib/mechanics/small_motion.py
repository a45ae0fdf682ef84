"""Small-motion model about the nominal pose: frequency responses from leg forces to pose and wrench.

About the nominal pose the equations of motion are linear,
``M x'' + C x' + K x = J^T F`` (eqs. 43, 48), with ``K = k J^T J``, and the
base wrench is ``wrench_matrix @ x''`` (the paper's ``Theta``, eq. 68, with
our sign). The planner's ``frf`` method and the ``frf`` command use these.
"""

from __future__ import annotations

import numpy as np

from .dynamics import damping_matrix, mass_matrix, stiffness_matrix, wrench_matrix
from .model import Simulator


def _small_motion_matrices(model: Simulator):
    """``M, C, K`` (6, 6) and the leg Jacobian ``J`` (6, 6) at the nominal pose (eqs. 43, 48), computed once
    per machine (:meth:`~microvib.mechanics.model.KeepsDerived.derived`)."""
    def compute():
        M = mass_matrix(model, np.zeros(6))[0]
        return _read_only(M, damping_matrix(model), stiffness_matrix(model),
                          np.array(model.nominal_leg_jacobian))
    return model.derived("small_motion_matrices", compute)


def _wrench_matrix(model: Simulator) -> np.ndarray:
    """Eq. 68's ``Theta`` at the nominal pose, once per machine."""
    return model.derived("wrench_matrix", lambda: _read_only(wrench_matrix(model))[0])


def _read_only(*arrays):
    for a in arrays:
        a.setflags(write=False)
    return arrays


def motion_response(model: Simulator, frequencies) -> np.ndarray:
    """Small-motion frequency response from leg forces to platform pose, shape (k, 6, 6), complex.

    ``M x'' + C x' + K x = J^T F`` about the nominal pose (eqs. 43, 48), so
    ``X(w) = (K - w^2 M + i w C)^-1 J^T F``. Phasor convention: ``x(t) = Im(X e^{i w t})``.
    """
    freqs = np.atleast_1d(np.asarray(frequencies, dtype=float))
    w = 2 * np.pi * freqs[:, None, None]
    M, C, K, J = _small_motion_matrices(model)
    dynamic = K[None] - w**2 * M[None] + 1j * w * C[None]
    return np.linalg.solve(dynamic, np.broadcast_to(J.T, dynamic.shape))


def frequency_response(model: Simulator, frequencies) -> np.ndarray:
    """Small-motion frequency response from leg forces to base wrench, shape (k, 6, 6), complex.

    The wrench is ``wrench_matrix @ x''`` (eq. 70's ``Theta``), so
    ``G(w) = -w^2 Theta X(w)`` with ``X`` of :func:`motion_response`.
    Phasor convention: ``x(t) = Im(X e^{i w t})``.
    """
    freqs = np.atleast_1d(np.asarray(frequencies, dtype=float))
    w = 2 * np.pi * freqs[:, None, None]
    return -(w**2) * _wrench_matrix(model)[None] @ motion_response(model, freqs)


def command_response(model: Simulator, frequencies) -> np.ndarray:
    """Small-motion frequency response from the six amplifier commands [V] to the base wrench, (k, 6, 6), complex.

    For ``model.actuators`` (:mod:`microvib.mechanics.actuators`): a current amplifier
    gives ``F = K G u / (1 + i f / f_c)`` whatever the legs do; a voltage
    amplifier gives ``F = K (G u - K v) / (R + i w L)``, and the back-EMF term
    ``K^2 v / (R + i w L)`` with ``v = J x'`` closes a loop through the legs'
    motion: ``(K_s - w^2 M + i w C + i w J^T D J) X = J^T B u`` with
    ``D = diag(K^2 / (R + i w L))`` and ``B = diag(K G / (R + i w L))``.
    The wrench is ``-w^2 Theta X`` as in :func:`frequency_response`.
    """
    coils = model.actuators
    if coils is None:
        raise ValueError("the model has no actuators: its drive is leg forces (frequency_response)")
    freqs = np.atleast_1d(np.asarray(frequencies, dtype=float))
    w = 2 * np.pi * freqs[:, None, None]
    M, C, K, J = _small_motion_matrices(model)
    K_f, G = coils.force_constant, coils.amplifier_gain
    if coils.amplifier == "current":
        lag = 1.0 if coils.current_bandwidth is None else 1.0 / (1 + 1j * freqs / coils.current_bandwidth)
        gain = np.multiply.outer(np.atleast_1d(lag) * np.ones(freqs.size), K_f * G)          # (k, 6)
        back_emf = np.zeros((freqs.size, 6))
    else:
        impedance = coils.resistance[None] + 1j * 2 * np.pi * freqs[:, None] * coils.inductance[None]
        gain, back_emf = K_f * G / impedance, K_f**2 / impedance
    dynamic = (K[None] - w**2 * M[None] + 1j * w * C[None]
               + 1j * w * np.einsum("ji,kj,jl->kil", J, back_emf, J))
    inputs = np.einsum("ji,kj->kij", J, gain)                                             # J^T diag(gain)
    return -(w**2) * _wrench_matrix(model)[None] @ np.linalg.solve(dynamic, inputs)


def drive_response(model: Simulator, frequencies) -> np.ndarray:
    """Small-motion response from the model's drive to the base wrench, (k, 6, 6), complex.

    Leg-force commands (each leg gives ``force_gain`` times its command):
    :func:`frequency_response` times ``diag(force_gain)``; amplifier commands: :func:`command_response`.
    """
    freqs = np.atleast_1d(np.asarray(frequencies, dtype=float))

    def compute():
        if model.actuators is not None:
            return _read_only(command_response(model, freqs))[0]
        return _read_only(frequency_response(model, freqs) * model.force_gain[None, None, :])[0]
    if freqs.size > KEPT_LINES:             # a long response is not kept: memory, not time, is what it costs
        return compute()
    return model.derived(("drive_response", freqs.tobytes()), compute)


#: The longest :func:`drive_response` a machine keeps (:meth:`~microvib.mechanics.model.KeepsDerived.derived`), in lines: a fit's (some
#: hundred lines, evaluated thousands of times), not a long record's.
KEPT_LINES = 4096


def state_space(model: Simulator) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The small-motion model as a continuous state space ``(A, B, C, D)`` from the drive to the base wrench.

    The state is ``[x, x']`` (the pose's change and its rate, eqs. 43, 48) and, where the coils' currents
    follow their own equation, the six currents: ``M x'' + C x' + K x = J^T F``, the wrench ``Theta x''``
    (eq. 68, our sign). The leg force ``F`` is ``diag(force_gain) u`` for a drive of leg forces, ``K G u``
    for an ideal current amplifier, ``K i`` with ``i' = 2 pi f_c (G u - i)`` behind a current loop of
    bandwidth ``f_c``, and ``K i`` with ``L i' = G u - R i - K J x'`` behind a voltage amplifier. Its
    frequency response is
    :func:`drive_response` (tested); :class:`microvib.mechanics.lti.DiscreteLTI` runs it on a record.
    """
    M, Cd, K, J = _small_motion_matrices(model)
    Theta = _wrench_matrix(model)
    n = 6
    Fu, Fi, Iu, Ii, Iv = _force_and_current_maps(model)
    c = Fi.shape[1]
    Minv = np.linalg.inv(M)
    # x'' = M^-1 (J^T (Fi i + Fu u) - C x' - K x)
    acc_x, acc_v = -Minv @ K, -Minv @ Cd
    acc_i, acc_u = Minv @ J.T @ Fi, Minv @ J.T @ Fu
    A = np.zeros((2 * n + c, 2 * n + c))
    A[:n, n:2 * n] = np.eye(n)
    A[n:2 * n, :n], A[n:2 * n, n:2 * n], A[n:2 * n, 2 * n:] = acc_x, acc_v, acc_i
    A[2 * n:, n:2 * n], A[2 * n:, 2 * n:] = Iv, Ii
    B = np.zeros((2 * n + c, 6))
    B[n:2 * n], B[2 * n:] = acc_u, Iu
    C = Theta @ np.concatenate([acc_x, acc_v, acc_i], axis=1)
    return A, B, C, Theta @ acc_u


def _force_and_current_maps(model: Simulator):
    """The leg force ``F = Fu u + Fi i`` from the command ``u`` and the coils' current states ``i``, and the
    currents' own equation ``i' = Iu u + Ii i + Iv x'`` (see :func:`state_space`)."""
    coils = model.actuators
    Fu = np.zeros((6, 6))                 # force from the command
    Fi = np.zeros((6, 0))                 # force from the current states
    Iv, Iu, Ii = np.zeros((0, 6)), np.zeros((0, 6)), np.zeros((0, 0))
    if coils is None:
        Fu = np.diag(model.force_gain)
    elif coils.amplifier == "current" and coils.current_bandwidth is None:
        Fu = np.diag(coils.force_constant * coils.amplifier_gain)
    elif coils.amplifier == "current":
        wc = 2 * np.pi * coils.current_bandwidth
        Fi = np.diag(coils.force_constant)
        Iu, Ii, Iv = wc * np.diag(coils.amplifier_gain), -wc * np.eye(6), np.zeros((6, 6))
    else:
        Kf, R, L, G = coils.force_constant, coils.resistance, coils.inductance, coils.amplifier_gain
        Fi = np.diag(Kf)                  # a voltage amplifier's coils have inductance (Actuators checks)
        Iu, Ii, Iv = np.diag(G / L), -np.diag(R / L), -(Kf / L)[:, None] * model.nominal_leg_jacobian
    return Fu, Fi, Iu, Ii, Iv


def leg_force_map(model: Simulator) -> tuple[np.ndarray, np.ndarray]:
    """``(Fu, Fi)``: the leg forces ``F = Fu u + Fi i`` (6,) of :func:`state_space` from its drive ``u`` and its
    current states ``i`` (none, ``Fi`` of shape (6, 0), where the coils' currents are not states)."""
    return _force_and_current_maps(model)[:2]


def force_input(model: Simulator) -> tuple[np.ndarray, np.ndarray]:
    """What a leg force adds, in :func:`state_space`'s terms: its columns ``B_F`` (states per newton) and ``D_F``
    (wrench per newton), ``x'' = M^-1 J^T F`` and the wrench ``Theta M^-1 J^T F`` (eqs. 43, 48, 68)."""
    M, _, _, J = _small_motion_matrices(model)
    n_states = 12 + leg_force_map(model)[1].shape[1]
    per_force = np.linalg.solve(M, J.T)
    B_F = np.zeros((n_states, 6))
    B_F[6:12] = per_force
    return B_F, _wrench_matrix(model) @ per_force
