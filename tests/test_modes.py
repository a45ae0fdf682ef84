import json

import numpy as np
import pytest
from typer.testing import CliRunner

from microvib.cli import app
from microvib.mechanics.modes import PAPER_MODE_SHAPES, PAPER_THEORETICAL_HZ, normal_modes


def test_table3_frequencies_within_half_percent(paper_model):
    freqs = normal_modes(paper_model).frequencies_hz
    np.testing.assert_allclose(freqs, PAPER_THEORETICAL_HZ, rtol=5e-3)


def test_mode_names_in_paper_order(paper_model):
    assert normal_modes(paper_model).mode_names == ("shear x", "shear y", "twist z", "piston z", "tilt x", "tilt y")


def test_mode_shapes_have_the_couplings_of_eq74(paper_model):
    phi = normal_modes(paper_model).mode_shapes
    # Every entry that eq. (74) prints as 0 or +-1 is so here; the couplings have its magnitude.
    big = np.abs(PAPER_MODE_SHAPES) == 1
    np.testing.assert_allclose(np.abs(phi[big]), 1.0, atol=1e-12)
    zero = PAPER_MODE_SHAPES == 0
    assert np.abs(phi[zero]).max() < 1e-9
    # shear couples with tilt about the perpendicular horizontal axis, 0.89 in eq. (74)
    assert abs(phi[4, 0]) == pytest.approx(0.89, abs=0.03)
    assert abs(phi[3, 1]) == pytest.approx(0.89, abs=0.03)
    # tilt couples weakly with shear, 0.01 in eq. (74)
    assert abs(phi[1, 4]) == pytest.approx(0.01, abs=0.005)
    assert abs(phi[0, 5]) == pytest.approx(0.01, abs=0.005)
    # eq. (74) prints 0.02 for twist in the shear-y mode; the threefold symmetry makes it 0 here
    assert abs(phi[5, 1]) < 0.02


def test_modes_are_mass_orthogonal(eccentric_model):
    from microvib.mechanics.dynamics import mass_matrix, stiffness_matrix
    m = normal_modes(eccentric_model)
    M = mass_matrix(eccentric_model, np.zeros(6))[0]
    K = stiffness_matrix(eccentric_model)
    G = m.mode_shapes.T @ M @ m.mode_shapes
    assert np.abs(G - np.diag(np.diag(G))).max() < 1e-9 * np.abs(G).max()
    ratio = np.diag(m.mode_shapes.T @ K @ m.mode_shapes) / np.diag(G)
    np.testing.assert_allclose(np.sqrt(ratio) / (2 * np.pi), m.frequencies_hz, rtol=1e-10)


def test_cli_modes_json(paper_model):
    result = CliRunner().invoke(app, ["modes", "--json"])
    assert result.exit_code == 0, result.output
    out = json.loads(result.output)
    assert len(out["frequencies_hz"]) == 6
    assert np.array(out["mode_shapes"]).shape == (6, 6)
    assert out["mode_names"][0] == "shear x"


def test_cli_modes_table_shows_paper_rows():
    result = CliRunner().invoke(app, ["modes"])
    assert result.exit_code == 0
    assert "paper NASTRAN" in result.output and "paper theory" in result.output


@pytest.mark.parametrize("coils", [None, "current", "current with bandwidth", "voltage"])
def test_the_state_space_has_the_drive_response(paper_model, coils):
    """C (sI - A)^-1 B + D of small_motion.state_space equals drive_response, for force drives and every
    amplifier (back-EMF, current loop), to 1e-10."""
    from microvib.mechanics.actuators import Actuators
    from microvib.mechanics.small_motion import drive_response, state_space
    model = paper_model.replace(damping=7.0, force_gain=np.array([1.02, 0.99, 1.0, 0.97, 1.01, 1.03]))
    if coils is not None:
        act = Actuators(force_constant=np.linspace(11.5, 12.5, 6), resistance=3.2, inductance=2.5e-3,
                        amplifier="voltage" if coils.startswith("voltage") else "current", amplifier_gain=2.0,
                        current_bandwidth=800.0 if "bandwidth" in coils else None)
        model = model.replace(actuators=act, force_gain=np.ones(6))
    A, B, C, D = state_space(model)
    f = np.array([0.5, 4.7, 17.0, 120.0, 900.0])
    s = 2j * np.pi * f
    H = np.stack([C @ np.linalg.solve(z * np.eye(A.shape[0]) - A, B) + D for z in s])
    expected = drive_response(model, f)
    np.testing.assert_allclose(H, expected, rtol=0, atol=1e-10 * np.abs(expected).max())
