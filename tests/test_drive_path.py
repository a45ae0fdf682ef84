"""The drive path (microvib.machine.drive_path): its response, its compensation, and where model files declare it."""

import numpy as np
import pytest
from typer.testing import CliRunner

from microvib.cli import app
from microvib.files.model_file import declared_path, default_model_text, load_model, model_file_text
from microvib.machine.drive_path import DrivePath
from microvib.errors import ModelError
from microvib.disturbance.spectrum import extract_tones

FS = 5000.0


def test_the_paths_response_is_the_holds_sinc_and_lag_and_the_delays_linear_phase():
    f = np.array([0.0, 120.0, 900.0])
    np.testing.assert_allclose(DrivePath("none").response(f, FS), 1.0)
    np.testing.assert_allclose(DrivePath("zoh").response(f, FS), np.sinc(f / FS) * np.exp(-1j * np.pi * f / FS))
    tau = 1.37e-3
    np.testing.assert_allclose(DrivePath("zoh", tau).response(f, FS),
                               np.sinc(f / FS) * np.exp(-1j * np.pi * f / FS - 2j * np.pi * f * tau))


@pytest.mark.parametrize("path", [DrivePath("none", 2.3e-3), DrivePath("zoh", -4e-4), DrivePath("zoh", 0.0)])
def test_a_compensated_drive_played_through_its_path_carries_the_planned_tones(path):
    """Compensate, then play through the path (its response on the transform, as hardware applies it): the
    tones in the steady part are the planned ones to 1e-9."""
    t = np.arange(int(1.0 * FS) + 1) / FS
    envelope = np.clip(np.minimum(t, t[-1] - t) / 0.1, 0, 1)[:, None]
    planned = envelope * (np.sin(2 * np.pi * 130.0 * t)[:, None] * [0.3, 0, 0.1, 0, 0, 0.2]
                          + np.cos(2 * np.pi * 710.0 * t)[:, None] * [0, 0.2, 0, 0.1, 0, 0])
    drive = path.compensate(planned, FS)
    pad = 200
    padded = np.concatenate([np.zeros((pad, 6)), drive, np.zeros((pad, 6))])
    f = np.fft.rfftfreq(padded.shape[0], 1 / FS)
    played = np.fft.irfft(np.fft.rfft(padded, axis=0) * path.response(f, FS)[:, None], n=padded.shape[0],
                          axis=0)[pad:-pad]
    window = (0.2, 0.8)
    np.testing.assert_allclose(extract_tones(t, played, [130.0, 710.0], window),
                               extract_tones(t, planned, [130.0, 710.0], window), rtol=0, atol=1e-9)


@pytest.mark.parametrize("kwargs,field", [({"hold": "foh"}, "drive.hold"), ({"delay": float("nan")}, "drive.delay"),
                                          ({"delay": 2.0}, "drive.delay"), ({"delay": "1ms"}, "drive.delay")])
def test_bad_paths_name_the_key(kwargs, field):
    with pytest.raises(ModelError) as info:
        DrivePath(**kwargs)
    assert info.value.field == field


def test_a_model_file_declares_its_path_and_a_written_model_keeps_it(tmp_path, paper_model):
    path = tmp_path / "m.toml"
    path.write_text(default_model_text() + '\n[drive]\nhold = "none"\ndelay = 1.25e-3\n')
    assert declared_path(load_model(path)) == DrivePath("none", 1.25e-3)
    assert declared_path(load_model()) is None
    back = tmp_path / "back.toml"
    back.write_text(model_file_text(paper_model, "written", None, DrivePath("zoh", -3e-5)))
    assert declared_path(load_model(back)) == DrivePath("zoh", -3e-5)
    bad = tmp_path / "bad.toml"
    bad.write_text(default_model_text() + '\n[drive]\nhold = 3\n')
    r = CliRunner().invoke(app, ["modes", "--config", str(bad)])
    assert r.exit_code == 2 and "drive.hold" in r.output and str(bad) in r.output


def test_plan_compensates_a_declared_path_and_refuses_zoh_beside_it(tmp_path):
    model = tmp_path / "m.toml"
    model.write_text(default_model_text() + '\n[drive]\nhold = "none"\ndelay = 1e-3\n')
    runner = CliRunner()
    plain, delayed = tmp_path / "plain.csv", tmp_path / "delayed.csv"
    assert runner.invoke(app, ["plan", "--duration", "0.3", "--out", str(plain)]).exit_code == 0
    r = runner.invoke(app, ["plan", "--config", str(model), "--duration", "0.3", "--out", str(delayed)])
    assert r.exit_code == 0 and "compensating the drive path" in r.output
    from microvib.files import read_drive
    t, a = read_drive(plain)
    _, b = read_drive(delayed)
    np.testing.assert_allclose(b, DrivePath("none", 1e-3).compensate(a, 20_000.0), rtol=0, atol=1e-12)
    assert np.max(np.abs(b - a)) > 0.05 * np.max(np.abs(a))        # played a millisecond early: not the same
    r = runner.invoke(app, ["plan", "--config", str(model), "--zoh", "--out", str(tmp_path / "z.csv")])
    assert r.exit_code == 2 and "leave --zoh out" in r.output and not (tmp_path / "z.csv").exists()
