"""The performance envelope against the nonlinear exact plan, and the envelope command."""

import csv
from importlib.resources import files

import numpy as np
import pytest

from microvib.disturbance.targets import CHANNELS, ToneTable
from microvib.files.model_file import load_model
from microvib.mechanics import compiled
from microvib.planning.envelope import LIMITS, envelope, target_content, target_margin
from microvib.planning.exact import plan_exact
from tests_helpers import one_line_error, run

DATA = files("microvib") / "data"
RIG = str(DATA / "example_rig.toml")        # leg forces: max_force 20 N, max_stroke 1 mm
COILS = str(DATA / "example_coils.toml")    # voltage amplifiers: max_current 2 A, max_voltage 24 V, 1 mm


def one_tone(env, axis, f):
    amplitude = np.zeros((1, 6))
    amplitude[0, axis] = env.amplitude[0, axis]
    return ToneTable(np.array([f]), amplitude, np.zeros((1, 6)))


@pytest.mark.parametrize("config, f, limit", [(RIG, 150.0, "force"), (RIG, 900.0, "force"),
                                              (COILS, 60.0, "current"), (COILS, 1500.0, "voltage")])
def test_scaled_to_the_envelope_the_exact_plan_just_touches_the_limit(config, f, limit):
    """Each axis alone at the envelope's amplitude: the exact plan's peak is the limit within 1 %.

    The ramps are long (0.5 s) so the plan is in its steady state: near the suspension modes a short ramp's
    transient adds its own (1.2 % on Fz at 60 Hz with a 0.1 s ramp)."""
    model = load_model(config).simulator
    env = envelope(model, [f])
    for axis in range(6):
        assert env.binding[0, axis] == limit
        margin = target_margin(model, one_tone(env, axis, f), duration=1.5, ramp=0.5)
        assert margin.limit == limit
        assert abs(margin.factor - 1) < 0.01, (CHANNELS[axis], margin)
        assert abs(margin.frequency_hz - f) < 3.0


@pytest.mark.parametrize("config, f", [(RIG, 4.0), (COILS, 5.0)])
def test_where_stroke_binds_the_exact_plans_steady_stroke_is_the_limit(config, f):
    """Below the suspension modes stroke binds; the plan's steady stroke at the tone (Hann-windowed, between
    the ramps, so the slow motion a ramp excites is left out) is the limit within 1 %."""
    model = load_model(config).simulator
    env = envelope(model, [f])
    for axis in range(6):
        assert env.binding[0, axis] == "stroke"
        plan = plan_exact(model, one_tone(env, axis, f), sample_rate=5000.0, duration=4.0, ramp=1.0)
        stroke, _ = compiled.leg_motion(model, plan.trajectory.pose, plan.trajectory.twist)
        t = plan.trajectory.time
        steady = (t > 1.0) & (t < t[-1] - 1.0)
        w = np.hanning(steady.sum())[:, None]
        amplitude = 2 * np.abs((w * stroke[steady] * np.exp(-2j * np.pi * f * t[steady])[:, None]).sum(0)) / w.sum()
        assert abs(amplitude.max() / model.max_stroke - 1) < 0.01, (CHANNELS[axis], amplitude.max())


def test_each_limit_scales_its_own_region_only():
    model = load_model(RIG).simulator
    f = np.geomspace(1, 2000, 60)
    base = envelope(model, f)
    wider = envelope(model.replace(max_stroke=2 * model.max_stroke), f)
    stroke = base.binding == "stroke"
    assert stroke.any() and (base.binding == "force").any()
    np.testing.assert_allclose(wider.caps["stroke"], 2 * base.caps["stroke"], rtol=1e-12)
    np.testing.assert_allclose(wider.caps["force"], base.caps["force"], rtol=1e-12)
    assert np.all(wider.amplitude >= base.amplitude * (1 - 1e-12))
    # stroke binds at the low end: the envelope grows as f^2 there (the moving mass times the acceleration)
    low = f < 3
    slope = np.diff(np.log(base.amplitude[low]), axis=0) / np.diff(np.log(f[low]))[:, None]
    np.testing.assert_allclose(slope, 2.0, atol=0.05)


def test_a_targets_margin_is_where_plan_refuses_it(tmp_path):
    """Grown by just under its margin the target plans; by just over, plan refuses it naming the limit."""
    target = str(DATA / "table4_tones.csv")
    model = load_model(COILS).simulator
    from microvib.files import read_target
    tones = read_target(target, model.mount_point)
    margin = target_margin(model, tones, duration=0.5, ramp=0.1)
    assert margin.limit in LIMITS and 1 < margin.factor < 100
    under = tmp_path / "under.csv"
    over = tmp_path / "over.csv"
    for path, factor in ((under, 0.995), (over, 1.005)):
        with open(path, "w") as fh:
            fh.write("frequency_hz," + ",".join(CHANNELS) + "\n")
            for f, a in zip(tones.frequencies, tones.amplitudes * margin.factor * factor):
                fh.write(f"{f:g}," + ",".join(f"{v:.12g}" for v in a) + "\n")
    common = ["plan", "--config", COILS, "--duration", "0.5", "--ramp", "0.1"]
    ok = run([*common, "--target", under, "--out", tmp_path / "d1.csv"])
    assert ok.exit_code == 0, ok.output
    one_line_error(run([*common, "--target", over, "--out", tmp_path / "d2.csv"]), f"leg {margin.leg}",
                   f"max_{margin.limit}")


def test_a_wheel_run_ups_content_covers_its_speeds():
    from microvib.files import load_wheel
    wheel = load_wheel(DATA / "ithaco_e_wheel_run_up.toml", np.zeros(3))
    content = target_content(wheel)
    freqs = np.array([row[0] for row in content])
    assert {row[3] for row in content} == {"harmonic"}
    # each harmonic is drawn from the run-up's first speed to its last
    assert freqs.max() / freqs.min() >= wheel.speed.end / wheel.speed.start * (1 - 1e-9)
    assert len(content) > 20


def test_the_envelope_command_writes_its_table_and_plot(tmp_path):
    out, plot = tmp_path / "env.csv", tmp_path / "env.png"
    r = run(["envelope", "--config", COILS, "--target", DATA / "table4_tones.csv", "--points", "40",
             "--duration", "0.5", "--out", out, "--plot", plot])
    assert r.exit_code == 0, r.output
    assert "could grow" in r.output and "voltage" in r.output
    with open(out) as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["frequency_hz", *CHANNELS, *(f"limit_{c}" for c in CHANNELS)]
    table = np.array([[float(v) for v in row[:7]] for row in rows[1:]])
    assert table.shape == (40, 7) and table[0, 0] == 1.0 and table[-1, 0] == pytest.approx(2000.0)
    model = load_model(COILS).simulator
    np.testing.assert_allclose(table[:, 1:], envelope(model, table[:, 0]).amplitude, rtol=1e-7)
    assert {v for row in rows[1:] for v in row[7:]} == {"stroke", "current", "voltage"}
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_envelope_command_refuses_what_it_cannot_draw(tmp_path):
    one_line_error(run(["envelope", "--out", tmp_path / "e.csv"]), "sets no limit", "max_force")
    one_line_error(run(["envelope", "--config", RIG, "--band", "10", "5", "--out", tmp_path / "e.csv"]), "--band")
    one_line_error(run(["envelope", "--config", RIG, "--points", "1", "--out", tmp_path / "e.csv"]), "--points")
    one_line_error(run(["envelope", "--config", RIG, "--out", RIG]), "--out")
    assert not (tmp_path / "e.csv").exists()
