"""Small-motion model about the nominal pose: frequency responses from leg forces to pose and wrench.

About the nominal pose the equations of motion are linear,
``M x'' + C x' + K x = J^T F`` (eqs. 43, 48), with ``K = k J^T J``, and the
base wrench is ``wrench_matrix @ x''`` (the paper's ``Theta``, eq. 68, with
our sign). The planner's ``frf`` method and the ``frf`` command use these.
"""

from __future__ import annotations

import numpy as np

from .dynamics import damping_matrix, mass_matrix, stiffness_matrix, wrench_matrix
from .kinematics import leg_jacobian
from .model import Simulator


def _small_motion_matrices(model: Simulator):
    """``M, C, K`` (6, 6) and the leg Jacobian ``J`` (6, 6) at the nominal pose (eqs. 43, 48)."""
    M = mass_matrix(model, np.zeros(6))[0]
    return M, damping_matrix(model), stiffness_matrix(model), leg_jacobian(model, np.zeros(6))[0]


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
    return -(w**2) * wrench_matrix(model)[None] @ motion_response(model, freqs)


def command_response(model: Simulator, frequencies) -> np.ndarray:
    """Small-motion frequency response from the six amplifier commands [V] to the base wrench, (k, 6, 6), complex.

    For ``model.actuators`` (:mod:`microvib.actuators`): a current amplifier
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
    return -(w**2) * wrench_matrix(model)[None] @ np.linalg.solve(dynamic, inputs)


def drive_response(model: Simulator, frequencies) -> np.ndarray:
    """Small-motion response from the model's drive to the base wrench, (k, 6, 6), complex.

    Leg-force commands (each leg gives ``force_gain`` times its command):
    :func:`frequency_response` times ``diag(force_gain)``; amplifier commands: :func:`command_response`.
    """
    if model.actuators is not None:
        return command_response(model, frequencies)
    return frequency_response(model, frequencies) * model.force_gain[None, None, :]
