"""Identification (microvib.loop.identification): the excitation, and H1 against the rig's known response."""

import numpy as np
import pytest
from typer.testing import CliRunner

from microvib.cli import app
from microvib.loop.identification import estimate_frf, random_excitation
from microvib.machine.rig import VirtualRig
from microvib.mechanics.small_motion import frequency_response

FS = 5000.0


def test_the_excitation_is_six_uncorrelated_band_limited_signals_of_the_stated_rms():
    t, u = random_excitation(sample_rate=FS, duration=8.0, band=(20.0, 400.0), level=[0.05, 0.1, 0.05, 0.1, 0.05, 0.1],
                             ramp=0.5, seed=3)
    from microvib.planning import raised_cosine_envelope
    steady = raised_cosine_envelope(t, t[-1], 0.5) >= 1.0
    np.testing.assert_allclose(np.sqrt(np.mean(u[steady] ** 2, axis=0)), [0.05, 0.1] * 3, rtol=1e-12)
    correlation = np.corrcoef(u[steady].T)
    assert np.max(np.abs(correlation - np.eye(6))) < 0.05
    f = np.fft.rfftfreq(steady.sum(), 1 / FS)
    power = np.abs(np.fft.rfft(u[steady] * np.hanning(steady.sum())[:, None], axis=0)) ** 2
    assert power[(f > 600)].sum() < 1e-4 * power.sum()


def test_h1_recovers_the_rigs_response_within_its_coherence_based_uncertainty(paper_model):
    t, u = random_excitation(sample_rate=FS, duration=6.0, band=(20.0, 400.0), level=0.05, ramp=0.2, seed=1)
    machine = paper_model.replace(damping=20.0)            # undamped modes would ring through the record
    rig = VirtualRig(machine, anti_alias_hz=1500.0, noise_density=1e-4, seed=2)
    frf = estimate_frf(t, u, rig.run(t, u).measured, resolution=5.0, window=(0.2, t[-1] - 0.2))
    f = frf.frequency_hz
    lines = np.nonzero((f >= 30) & (f <= 380))[0]
    hold = np.sinc(f[lines] / FS) * np.exp(-1j * np.pi * f[lines] / FS)
    filt = rig._chains(FS)[0].analog_response(f[lines])[:, 0]
    expected = frequency_response(machine, f[lines]) * (hold * filt)[:, None, None]
    np.testing.assert_allclose(rig.response(f[lines], FS), expected, rtol=1e-12)
    # within four standard errors, plus the estimator's own bias (Hann leakage), 3e-3 of the row's largest entry
    bias = 3e-3 * np.abs(expected).max(axis=2, keepdims=True)
    assert np.all(np.abs(frf.H[lines] - expected) <= 4 * frf.standard_error[lines] + bias)
    assert np.median(frf.coherence[lines]) > 0.8 and np.all(frf.condition[lines] < 10)


def test_excite_and_identify_commands_on_the_example_rig(tmp_path):
    from importlib import resources
    rig = resources.files("microvib.data").joinpath("example_rig.toml")
    runner = CliRunner()
    exc, meas, out = tmp_path / "exc.npy", tmp_path / "meas.npy", tmp_path / "frf.npz"
    assert runner.invoke(app, ["excite", "--sample-rate", "5000", "--duration", "3", "--band", "20", "400",
                               "--level", "0.05", "--ramp", "0.2", "--out", str(exc)]).exit_code == 0
    assert runner.invoke(app, ["rig", "run", "--rig", str(rig), "--drive", str(exc), "--out", str(meas)]).exit_code == 0
    r = runner.invoke(app, ["identify", "--drive", str(exc), "--measured", str(meas), "--resolution", "5",
                            "--out", str(out)])
    assert r.exit_code == 0, r.output
    data = np.load(out)
    assert data["H"].shape == (data["frequency_hz"].size, 6, 6) and data["coherence"].shape[1] == 6
    assert int(data["blocks"]) > 20


def test_excite_refuses_a_level_beyond_the_limits(tmp_path):
    from tests_helpers import model_with
    config = model_with(tmp_path, "max_force = 0.05")
    r = CliRunner().invoke(app, ["excite", "--config", str(config), "--sample-rate", "5000", "--duration", "1",
                                 "--ramp", "0.2", "--level", "0.05", "--out", str(tmp_path / "e.csv")])
    assert r.exit_code == 2 and "exceeds max_force" in r.output and not (tmp_path / "e.csv").exists()


@pytest.mark.parametrize("band", [(400.0, 20.0), (0.0, 3000.0)])
def test_a_bad_band_names_the_option(tmp_path, band):
    r = CliRunner().invoke(app, ["excite", "--sample-rate", "5000", "--band", str(band[0]), str(band[1]),
                                 "--out", str(tmp_path / "e.csv")])
    assert r.exit_code == 2 and "--band" in r.output
