"""microvib reproduce: runs end to end, writes a report that renders and figures with the right lines."""

import json
import shutil
import subprocess

import numpy as np
import pytest
from typer.testing import CliRunner

from microvib import plots
from microvib.cli import app
from microvib.files import default_target
from microvib.mechanics.modes import normal_modes


@pytest.fixture(scope="module")
def report_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    result = CliRunner().invoke(app, ["reproduce", "--out", str(out)])
    assert result.exit_code == 0, result.output
    return out


def test_reproduce_writes_everything(report_dir):
    for name in ("report.html", "summary.json", "table3.csv", "table5.csv", "drive.csv", "wrench_microvib.csv",
                 "geometry.png", "mode_shapes.png", "time_domain.png", "frequency_domain.png", "legs.png"):
        assert (report_dir / name).stat().st_size > 0, name
    summary = json.loads((report_dir / "summary.json").read_text())
    np.testing.assert_allclose(summary["table3"]["microvib_hz"], summary["table3"]["paper_theoretical_hz"], rtol=5e-3)
    assert summary["table5"]["exact_microvib"]["max_difference_pct"] < 0.01
    assert summary["table5"]["paper_method_rerun"]["max_difference_pct"] > 0.05
    html = (report_dir / "report.html").read_text()
    assert html.count("data:image/png;base64,") == 5
    assert "Table 5" in html and "Table 3" in html


def test_report_renders_in_headless_chromium(report_dir, tmp_path):
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    if browser is None:
        pytest.skip("chromium not installed (.ci/run installs Debian's chromium)")
    shot = tmp_path / "shot.png"
    subprocess.run([browser, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
                    f"--screenshot={shot}", "--window-size=1200,3000", (report_dir / "report.html").as_uri()],
                   check=True, capture_output=True, timeout=120)
    import matplotlib.image
    pixels = matplotlib.image.imread(shot)[..., :3]
    assert pixels.std() > 0.05                          # not blank
    assert (pixels.mean(axis=2) < 0.5).mean() > 0.01    # dark ink: text, lines


def _labels(ax):
    return [line.get_label() for line in ax.get_lines()]


def test_time_and_frequency_figures_have_their_lines():
    t = np.linspace(0, 0.1, 2001)
    w = np.sin(2 * np.pi * 50 * t)[:, None] * np.ones(6)
    fig = plots.time_domain_figure(t, {"target": w, "microvib simulation": w, "MuJoCo engine": w})
    axes = fig.get_axes()
    assert len(axes) == 6
    for ax in axes:
        assert _labels(ax) == ["target", "microvib simulation", "MuJoCo engine"]
    from microvib.disturbance.spectrum import amplitude_spectrum
    fig = plots.frequency_domain_figure({"microvib simulation": amplitude_spectrum(t, w)}, default_target())
    for ax in fig.get_axes():
        assert _labels(ax)[0] == "microvib simulation"
    assert "target tones" in _labels(fig.get_axes()[0])


def test_geometry_and_mode_figures(paper_model):
    fig = plots.geometry_figure(paper_model)
    top = fig.get_axes()[1]
    assert len(top.get_lines()) == 6 + 2            # six legs, two joint circles
    fig = plots.mode_shapes_figure(paper_model, normal_modes(paper_model))
    axes = fig.get_axes()
    assert len(axes) == 6
    for ax in axes:
        assert len(ax.get_lines()) == 2 * (6 + 2)   # nominal and deformed: legs and two rings
    fig = plots.legs_figure(np.arange(10.0), np.ones((10, 6)), np.ones((10, 6)) * 1e-6)
    assert all(len(ax.get_lines()) == 6 for ax in fig.get_axes())
