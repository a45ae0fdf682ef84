"""Normal modes of the simulator about its nominal pose (paper §4.1, eqs. 73-74).

For small motions about the nominal pose the velocity-product terms vanish
and the free, undamped motion obeys ``M(0) x'' + K x = 0`` with
``K = k J^T J`` (eq. 73). The natural frequencies solve
``det(K - w^2 M) = 0``; at the nominal pose the twist equals the pose rate,
so the mode shapes are in pose coordinates ``[x, y, z, gamma, beta, alpha]``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from .dynamics import mass_matrix, stiffness_matrix
from ..errors import MicrovibError
from .model import Simulator

#: Name of the mode whose motion is dominated by each pose coordinate.
COORDINATE_MODE_NAMES = ("shear x", "shear y", "piston z", "tilt x", "tilt y", "twist z")

#: Paper, Table 3 [Hz].
PAPER_THEORETICAL_HZ = (4.79, 4.79, 7.33, 16.43, 17.45, 17.45)
PAPER_NASTRAN_HZ = (4.86, 4.86, 7.32, 15.99, 16.73, 16.73)
#: Paper, eq. (74): mode shapes, one column per mode.
PAPER_MODE_SHAPES = np.array([
    [1, 0, 0, 0, 0, -0.01],
    [0, -1, 0, 0, -0.01, 0],
    [0, 0, 0, 1, 0, 0],
    [0, -0.89, 0, 0, -1, 0],
    [0.89, 0, 0, 0, 0, 1],
    [0, 0.02, 1, 0, 0, 0],
])


@dataclass(frozen=True)
class Modes:
    """Natural frequencies and mode shapes, in ascending frequency."""

    frequencies_hz: np.ndarray   #: (6,) [Hz]
    mode_shapes: np.ndarray      #: (6, 6), column j is mode j, largest entry +-1 (eq. 74)
    mode_names: tuple[str, ...]  #: dominant motion of each mode
    energy_share: np.ndarray     #: (6, 6), share of each coordinate in each mode's kinetic energy
    #: (6,) modal damping ratios from the legs' dampers and a voltage amplifier's back-EMF, or None (not known)
    damping_ratios: np.ndarray | None = None

    @classmethod
    def from_shapes(cls, frequencies_hz, shapes, energy_share) -> "Modes":
        """Modes from unnormalised shapes (columns): each scaled so its largest entry is +1 (eq. 74).

        ``energy_share(shapes)`` gives, for the normalised shapes, each
        coordinate's share of each mode's kinetic energy (6, 6); the name of
        a mode is that of its largest share.
        """
        frequencies_hz = np.asarray(frequencies_hz, dtype=float)
        if not (np.all(np.isfinite(frequencies_hz)) and np.all(np.isfinite(shapes))):
            raise MicrovibError("the modal analysis gave non-finite frequencies or shapes: check the model's "
                                "masses, inertias and stiffness")
        big = np.argmax(np.abs(shapes), axis=0)
        shapes = shapes / shapes[big, np.arange(shapes.shape[1])]
        share = energy_share(shapes)
        names = tuple(COORDINATE_MODE_NAMES[k] for k in np.argmax(np.abs(share), axis=0))
        return cls(frequencies_hz, shapes, names, share)

    def as_dict(self) -> dict:
        return {
            "frequencies_hz": self.frequencies_hz.tolist(),
            "damping_ratios": None if self.damping_ratios is None else self.damping_ratios.tolist(),
            "mode_shapes": self.mode_shapes.tolist(),
            "mode_names": list(self.mode_names),
            "coordinates": ["x", "y", "z", "gamma", "beta", "alpha"],
        }


def _align_degenerate(vectors: np.ndarray, mass: np.ndarray, freqs: np.ndarray, rtol=1e-6) -> np.ndarray:
    """Rotate each cluster of (numerically) equal frequencies onto the pose axes.

    A symmetric hexapod has repeated frequencies (shear x/y, tilt x/y); an
    eigensolver returns any basis of such an eigenspace. Choose the basis
    whose members each have zero component along the other members' dominant
    coordinates, as in the paper's eq. (74).
    """
    out = vectors.copy()
    i = 0
    while i < len(freqs):
        j = i + 1
        while j < len(freqs) and abs(freqs[j] - freqs[i]) <= rtol * abs(freqs[i]):
            j += 1
        if j - i > 1:
            block = out[:, i:j]
            share = np.sum((block.T @ np.diag(np.diag(mass))) * block.T, axis=0)
            coords = np.sort(np.argsort(share)[::-1][: j - i])
            aligned = block @ np.linalg.inv(block[coords, :])
            out[:, i:j] = aligned
        i = j
    return out


def normal_modes(model: Simulator) -> Modes:
    """Natural frequencies, mode shapes and names at the nominal pose (eqs. 73-74)."""
    M = mass_matrix(model, np.zeros(6))[0]
    K = stiffness_matrix(model)
    eigvals, vectors = scipy.linalg.eigh(K, M)
    freqs = np.sqrt(np.clip(eigvals, 0.0, None)) / (2.0 * np.pi)
    vectors = _align_degenerate(vectors, M, freqs)

    def energy_share(shapes):
        energy = shapes * (M @ shapes)
        return energy / energy.sum(axis=0)
    modes = Modes.from_shapes(freqs, vectors, energy_share)
    return dataclasses.replace(modes, damping_ratios=modal_damping_ratios(model, modes, M))


def leg_damping(model: Simulator) -> np.ndarray:
    """Viscous damping of each leg (6,) [N s/m]: its damper, plus ``K^2 / R`` of a voltage amplifier's back-EMF.

    The back-EMF's force is ``-K^2 v / (R + i w L)``: a damper of ``K^2 / R`` for ``w L << R`` (at the
    modes, ``w L / R`` is below 0.1 for coils like those of the examples).
    """
    damping = np.full(6, model.damping)
    coils = model.actuators
    if coils is not None and coils.amplifier == "voltage":
        damping = damping + coils.force_constant**2 / coils.resistance
    return damping


def modal_damping_ratios(model: Simulator, modes: Modes, M: np.ndarray) -> np.ndarray:
    """``zeta_j = phi_j^T C phi_j / (2 w_j phi_j^T M phi_j)`` with ``C = J^T diag(c) J`` (light damping).

    The undamped shapes diagonalise ``M`` and ``K`` but not, in general, ``C``; the ratio is the
    first-order (light-damping) estimate, exact for proportional damping.
    """
    J = model.nominal_leg_jacobian
    C = J.T @ np.diag(leg_damping(model)) @ J
    phi = modes.mode_shapes
    w = 2 * np.pi * modes.frequencies_hz
    return np.einsum("ij,ik,kj->j", phi, C, phi) / (2 * w * np.einsum("ij,ik,kj->j", phi, M, phi))
