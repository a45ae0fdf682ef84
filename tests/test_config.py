"""Each model-file validation rule gives a clear error naming the key and the file."""

import tomllib

import numpy as np
import pytest
from typer.testing import CliRunner

from microvib.cli import app
from microvib.files.model_file import default_model_text, load_model
from microvib.errors import ModelError


def write_model(tmp_path, edit):
    values = tomllib.loads(default_model_text())
    edit(values)
    path = tmp_path / "model.toml"
    lines = []
    for section, body in values.items():
        lines.append(f"[{section}]")
        for key, value in body.items():
            lines.append(f"{key} = {_toml(value)}")
    path.write_text("\n".join(lines) + "\n")
    return path


def _toml(value):
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    return repr(value)


def set_key(section, key, value):
    def edit(v):
        v.setdefault(section, {})[key] = value
    return edit


def drop_key(section, key):
    def edit(v):
        del v[section][key]
    return edit


CASES = [
    ("unknown key", set_key("legs", "stifness", 1.0), "legs.stifness", "did you mean 'stiffness'"),
    ("unknown section", set_key("leggs", "x", 1.0), "leggs", "unknown section"),
    ("missing key", drop_key("legs", "stiffness"), "legs.stiffness", "missing"),
    ("missing geometry key", drop_key("geometry", "height"), "geometry.height", "missing"),
    ("wrong type", set_key("platform", "mass", "heavy"), "platform.mass", "must be a number"),
    ("boolean is not a number", set_key("legs", "damping", True), "legs.damping", "must be a number"),
    ("zero mass", set_key("platform", "mass", 0.0), "platform.mass", "must be positive"),
    ("negative leg mass", set_key("legs", "upper_mass", -0.1), "legs.upper_mass", "must be positive"),
    ("negative lower mass", set_key("legs", "lower_mass", -1.0), "legs.lower_mass", "must be positive"),
    ("zero stiffness", set_key("legs", "stiffness", 0.0), "legs.stiffness", "must be positive"),
    ("negative damping", set_key("legs", "damping", -1.0), "legs.damping", "zero or positive"),
    ("inertia not positive definite", set_key("platform", "inertia", [0.03, -0.01, 0.05]), "platform.inertia",
     "positive definite"),
    ("inertia triangle inequality", set_key("platform", "inertia", [0.01, 0.01, 0.059]), "platform.inertia",
     "triangle inequality"),
    ("inertia not symmetric", set_key("platform", "inertia", [[0.03, 0.001, 0], [0, 0.03, 0], [0, 0, 0.05]]),
     "platform.inertia", "symmetric"),
    ("inertia wrong shape", set_key("platform", "inertia", [0.03, 0.03]), "platform.inertia", "3x3"),
    ("com wrong shape", set_key("platform", "com", [0.0, 0.0]), "platform.com", "[x, y, z]"),
    ("upper centroid beyond leg", set_key("legs", "upper_com", 0.3), "legs.upper_com", "beyond the length"),
    ("lower centroid beyond leg", set_key("legs", "lower_com", 0.25), "legs.lower_com", "beyond the length"),
    ("coincident joints", set_key("geometry", "base_angle", 0.0), "geometry.base_joints", "coincide"),
    ("angle out of range", set_key("geometry", "platform_angle", 130.0), "geometry.platform_angle", "[0, 120)"),
    ("negative radius", set_key("geometry", "base_radius", -0.18), "geometry.base_radius", "must be positive"),
    ("negative max_force", set_key("legs", "max_force", -5.0), "legs.max_force", "must be positive"),
]


@pytest.mark.parametrize("name,edit,field,text", CASES, ids=[c[0] for c in CASES])
def test_validation_rule(tmp_path, name, edit, field, text):
    path = write_model(tmp_path, edit)
    with pytest.raises(ModelError) as info:
        load_model(path)
    assert info.value.field == field
    assert text in str(info.value)
    assert str(path) in str(info.value)


def test_singular_geometry_reports_condition_number(tmp_path):
    base = [[float(0.18 * np.cos(a)), float(0.18 * np.sin(a)), 0.0] for a in np.deg2rad([10, 110, 130, 230, 250, 350])]
    top = [[x, y, 0.22] for x, y, _ in base]          # six vertical legs: no lateral stiffness

    def edit(v):
        v["geometry"] = {"base_joints": base, "platform_joints": top}
    path = write_model(tmp_path, edit)
    with pytest.raises(ModelError, match="condition number"):
        load_model(path)


def test_explicit_joints_reproduce_circle_geometry(tmp_path, paper_model):
    base = paper_model.base_joints.tolist()
    top = (paper_model.platform_joints + paper_model.platform_origin).tolist()

    def edit(v):
        v["geometry"] = {"base_joints": base, "platform_joints": top}
    model = load_model(write_model(tmp_path, edit)).simulator
    np.testing.assert_allclose(model.nominal_leg_lengths, paper_model.nominal_leg_lengths, rtol=1e-14)


def test_explicit_and_circle_geometry_conflict(tmp_path, paper_model):
    def edit(v):
        v["geometry"]["base_joints"] = paper_model.base_joints.tolist()
        v["geometry"]["platform_joints"] = paper_model.platform_joints.tolist()
    with pytest.raises(ModelError, match="cannot be combined"):
        load_model(write_model(tmp_path, edit))


def test_bad_toml_and_missing_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[legs\nstiffness = 1\n")
    with pytest.raises(ModelError, match="not valid TOML"):
        load_model(bad)
    with pytest.raises(ModelError, match="not found"):
        load_model(tmp_path / "nope.toml")


def test_cli_reports_model_errors_without_traceback(tmp_path):
    path = write_model(tmp_path, set_key("legs", "stiffness", -3.0))
    result = CliRunner().invoke(app, ["modes", "--config", str(path)])
    assert result.exit_code == 2
    assert "legs.stiffness" in result.output and "Traceback" not in result.output


def test_config_show_prints_units():
    result = CliRunner().invoke(app, ["config", "show"])
    assert result.exit_code == 0
    assert "stiffness = 16000.0  # [N/m]" in result.output
    assert "platform_angle = 30.0  # [deg]" in result.output
