"""Drive iteration (microvib.loop.iteration, microvib iterate): geometric convergence on a rig that is not the model."""

import json

import numpy as np
from typer.testing import CliRunner

from microvib.cli import app


def _rig_file(tmp_path, extra=""):
    from microvib.files.model_file import default_model_text
    text = default_model_text().replace("stiffness = 1.6e4", "stiffness = 1.76e4").replace(
        "mass = 4.934", "mass = 5.18")
    path = tmp_path / "rig.toml"
    path.write_text(text + "\n[drive]\nforce_gain = [1.02, 0.98, 1.03, 0.99, 1.01, 0.97]\n" + extra)
    return path


def _plan_and_play(runner, tmp_path, duration):
    """Table 4 planned on the design at 5 kHz (d0.npy), and the rig file to play it on."""
    assert runner.invoke(app, ["plan", "--sample-rate", "5000", "--duration", str(duration), "--ramp", "0.1",
                               "--out", str(tmp_path / "d0.npy")]).exit_code == 0
    return _rig_file(tmp_path), tmp_path / "d0.npy"


def _play(runner, rig, drive, measured):
    r = runner.invoke(app, ["rig", "run", "--rig", str(rig), "--drive", str(drive), "--out", str(measured)])
    assert r.exit_code == 0, r.output


def test_iterate_converges_geometrically_on_a_rig_that_is_not_the_model(tmp_path):
    runner = CliRunner()
    rig, drive = _plan_and_play(runner, tmp_path, 0.6)
    errors = []
    for k in range(4):
        measured = tmp_path / f"m{k}.npy"
        _play(runner, rig, drive, measured)
        nxt = tmp_path / f"d{k + 1}.npy"
        r = runner.invoke(app, ["iterate", "--drive", str(drive), "--measured", str(measured), "--out", str(nxt)])
        assert r.exit_code == 0, r.output
        errors.append(json.loads((tmp_path / f"d{k + 1}.json").read_text())["iteration"]["max_error_pct_before"])
        drive = nxt
    rates = np.array(errors[1:]) / np.array(errors[:-1])
    print("errors before each step [%]:", errors, "rates:", rates)
    assert errors[0] > 1.0                                     # open loop: the machine is not the model
    assert np.all(rates < 0.3), (errors, rates)               # geometric, by the model's mismatch each step
    assert errors[-1] < 0.02 * errors[0]


def test_iterate_refuses_a_diverging_step(tmp_path):
    runner = CliRunner()
    rig, drive = _plan_and_play(runner, tmp_path, 0.4)
    _play(runner, rig, drive, tmp_path / "m0.npy")
    # a step of gain 1.5 with this model overshoots: the next error is larger, and iterate says so
    assert runner.invoke(app, ["iterate", "--drive", str(drive), "--measured", str(tmp_path / "m0.npy"), "--gain",
                               "1.5", "--out", str(tmp_path / "d1.npy")]).exit_code == 0
    meta = json.loads((tmp_path / "d1.json").read_text())
    meta["iteration"]["max_error_pct_before"] = 1e-6            # as if the last step had left almost nothing
    (tmp_path / "d1.json").write_text(json.dumps(meta))
    _play(runner, rig, tmp_path / "d1.npy", tmp_path / "m1.npy")
    (tmp_path / "m0.npy").rename(tmp_path / "gone.npy")         # the play before it is not to be had
    r = runner.invoke(app, ["iterate", "--drive", str(tmp_path / "d1.npy"), "--measured", str(tmp_path / "m1.npy"),
                            "--out", str(tmp_path / "d2.npy")])
    assert r.exit_code == 2 and "diverges" in r.output and not (tmp_path / "d2.npy").exists()


def test_iterate_steps_from_the_best_play_with_what_every_play_taught(tmp_path):
    """With the earlier plays' files named by the sidecars, a play that came out worse is not refused: half a
    step is taken from the best play's drive, with the response learnt from all of them, and it is better."""
    runner = CliRunner()
    rig, drive = _plan_and_play(runner, tmp_path, 0.4)
    _play(runner, rig, drive, tmp_path / "m0.npy")
    paths = [drive]
    for k, gain in enumerate(("1.0", "1.5")):           # a good step, then one that overshoots past the best
        nxt = tmp_path / f"d{k + 1}.npy"
        r = runner.invoke(app, ["iterate", "--drive", str(paths[-1]), "--measured", str(tmp_path / f"m{k}.npy"),
                                "--gain", gain, "--out", str(nxt)])
        assert r.exit_code == 0, r.output
        _play(runner, rig, nxt, tmp_path / f"m{k + 1}.npy")
        paths.append(nxt)
    errors = []
    for k in range(3):
        r = runner.invoke(app, ["compare", "--wrench", str(tmp_path / f"m{k}.npy"), "--json"])
        errors.append(json.loads(r.stdout)["max_vector_error_pct"])
    r = runner.invoke(app, ["iterate", "--drive", str(paths[-1]), "--measured", str(tmp_path / "m2.npy"),
                            "--out", str(tmp_path / "d3.npy")])
    assert r.exit_code == 0, r.output
    record = json.loads((tmp_path / "d3.json").read_text())["iteration"]
    assert record["learnt_from_plays"] == 3 and "learnt the response from 3 plays" in r.output
    best = int(np.argmin(errors)) + 1
    assert record["stepped_from_play"] == best
    if best < 3:
        assert "half a step from that play's drive" in r.output
    _play(runner, rig, tmp_path / "d3.npy", tmp_path / "m3.npy")
    r = runner.invoke(app, ["compare", "--wrench", str(tmp_path / "m3.npy"), "--json"])
    assert json.loads(r.stdout)["max_vector_error_pct"] < min(errors), (errors, r.stdout)


def test_plan_through_the_declared_chain_gives_the_target_as_the_chain_shows_it(tmp_path):
    """On the example rig (plate resonance, anti-alias filter, latency), a plan on the rig's own model file
    with --through-chain gives the measured wrench the target; without it the chain's lag and gain stay."""
    from importlib import resources
    rig = resources.files("microvib.data").joinpath("example_rig.toml")
    runner = CliRunner()
    errors = {}
    for flag in ([], ["--through-chain"]):
        drive, measured = tmp_path / f"d{len(flag)}.csv", tmp_path / f"m{len(flag)}.csv"
        r = runner.invoke(app, ["plan", "--config", str(rig), "--zoh", "--duration", "0.6", "--out", str(drive)]
                          + flag)
        assert r.exit_code == 0, r.output
        assert json.loads(drive.with_suffix(".json").read_text())["through_chain"] is bool(flag)
        _play(runner, rig, drive, measured)
        r = runner.invoke(app, ["compare", "--wrench", str(measured), "--json"])
        assert r.exit_code == 0, r.output
        errors[bool(flag)] = json.loads(r.stdout)
    assert errors[False]["max_phase_error_deg"] > 5.0              # the latency and filters, uncorrected
    assert errors[True]["max_phase_error_deg"] < 0.3 and errors[True]["max_difference_pct"] < 0.5
    r = runner.invoke(app, ["plan", "--through-chain", "--out", str(tmp_path / "x.csv")])
    assert r.exit_code != 0 and "[measurement]" in r.output
