"""The loop guide's hand path, step for step as docs/guide/loop.md writes it (issue 39): its commands are read
from the guide itself, so the guide and this test cannot drift apart."""

from __future__ import annotations

import re
import shlex
from importlib import resources
from pathlib import Path

from typer.testing import CliRunner

from microvib.cli import app

GUIDE = Path(__file__).resolve().parents[1] / "docs" / "guide" / "loop.md"
RIG = str(resources.files("microvib.data").joinpath("example_rig.toml"))


def _guide_commands() -> list[list[str]]:
    text = GUIDE.read_text()
    section = text.split("## Step by step, with files", 1)[1].split("\n## ", 1)[0]
    commands = re.findall(r"`(microvib [^`]+)`", section)
    return [[RIG if a in ("RIG.toml", "CHAIN.toml") else a for a in shlex.split(c)[1:]] for c in commands]


def _run(args):
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, f"microvib {' '.join(args)}\n{result.output}"
    return result.output


def _with(args, **replace):
    return [replace.get(a, a) for a in args]


def test_the_guides_hand_path_runs_as_written(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    commands = _guide_commands()
    names = [c[0] if c[0] != "rig" else "rig " + c[1] for c in commands]
    assert names == ["excite", "rig run", "identify", "calibrate", "plan", "iterate", "compare"], names
    excite, play, identify, calibrate, plan, iterate, compare = commands
    _run(excite)
    _run(play)
    told = _run(identify)
    assert "wrote frf.npz" in told
    told = _run(calibrate)
    assert "credible" in told
    _run(plan)
    for k in (1, 2):                                            # play it, then iterate, play, and so on
        _run(_with(play, **{"exc.csv": f"d{k}.csv", "meas.csv": f"m{k}.csv"}))
        told = _run(_with(iterate, **{"d1.csv": f"d{k}.csv", "m1.csv": f"m{k}.csv", "d2.csv": f"d{k + 1}.csv"}))
        assert re.search(r"amplitude [\d.e+-]+ %, phase [\d.e+-]+ deg, vector [\d.e+-]+ %", told), told
    told = _run(_with(compare, **{"m_k.csv": "m2.csv"}))
    assert "Fx" in told
