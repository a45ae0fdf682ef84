"""Adversarial targets on every path: is any drive played beyond a limit anything declares?

Measured by hand (about twenty minutes). Targets made too big for the example rig (``max_force = 20`` N per
coil, ``max_stroke = 1`` mm, declared in its file): the example tones times 3, 10, 30 and 1000, a series (a
4 s wheel run-up of the Ithaco E-wheel's harmonics) times 10 and 100, and the GEVS-shaped random target with
its ASD times 10 and 1000; each on the paths a user has: ``--rig`` (the example rig), ``--config`` (the design
is the rig file, the rig the example's), ``--player`` (a whole-record command playing the example rig, the
design ``--config`` the rig file), ``--player-stream`` (``microvib rig serve``, the same design), ``--engine``
(MuJoCo) and the library's ``ClosedLoop`` with a ``RigPlayer``.

For each case: the exit status, the first line that names a limit, and the check that matters, made on
the files the campaign kept: every drive it played (the excitation's and each play's) against the declared
force limit (its largest sample, exactly) and stroke limit (the drive's stroke as the small-motion model
predicts it), and the samples the rig says it clipped. Usage::

    python docs/by-hand/limit_audit.py OUT
"""

from __future__ import annotations

import json
import shlex
import subprocess
import sys
import time
from importlib import resources
from pathlib import Path

import numpy as np

DATA = resources.files("microvib.data")
RIG = str(DATA.joinpath("example_rig.toml"))
CAMPAIGN = [sys.executable, "-c", "from microvib.cli import main; main()", "campaign"]
QUICK = ["--iterations", "3", "--play-duration", "8", "--levels=-6", "--full-level-plays", "2"]
PLAYER = """import sys
from microvib.files.rig_file import load_rig
from microvib.files import read_drive, write_columns
t, d = read_drive(sys.argv[1])
y = load_rig(sys.argv[3]).rig.play(t, d)
write_columns(sys.argv[2], ("Fx", "Fy", "Fz", "Mx", "My", "Mz"), t, y)
"""


def targets(out: Path) -> dict:
    made = {}
    tones = np.genfromtxt(str(DATA.joinpath("example_tones.csv")), delimiter=",", names=True)
    for k in (3, 10, 30, 1000):
        path = out / f"tones_x{k}.csv"
        rows = ["frequency_hz,Fx,Fy,Fz,Mx,My,Mz"] + [",".join(f"{v * (k if i else 1):.10g}" for i, v in
                                                              enumerate(row)) for row in tones]
        path.write_text("\n".join(rows) + "\n")
        made[f"tones x{k}"] = path
    wheel = (DATA.joinpath("ithaco_e_wheel_run_up.toml")).read_text().replace("duration = 20.0", "duration = 4.0")
    for k in (10, 100):
        path = out / f"run_up_x{k}.toml"
        path.write_text(wheel.replace("coefficient = 0.716", f"coefficient = {0.716 * k:g}")
                        .replace("coefficient = 29.536", f"coefficient = {29.536 * k:g}"))
        made[f"run-up x{k}"] = path
    lines = DATA.joinpath("random_gevs_shape.csv").read_text().splitlines()
    header = next(i for i, line in enumerate(lines) if line.startswith("frequency_hz"))
    names = lines[header].split(",")
    for k in (10, 1000):
        path = out / f"random_x{k}.csv"
        body = []
        for line in lines[header + 1:]:
            values = line.split(",")
            body.append(",".join(v if n == "frequency_hz" or not n.endswith("_asd") else f"{float(v) * k:.10g}"
                                 for n, v in zip(names, values)))
        path.write_text("\n".join(lines[:header + 1] + body) + "\n")
        made[f"random x{k}"] = path
    return made


def paths(out: Path) -> dict:
    script = out / "player.py"
    script.write_text(PLAYER)
    serve = shlex.join([sys.executable, "-c", "from microvib.cli import main; main()", "rig", "serve", "--rig", RIG])
    return {"--rig": ["--rig", RIG], "--config": ["--config", RIG],
            "--player": ["--config", RIG, "--player", f"{sys.executable} {script} {{drive}} {{measured}} {RIG}"],
            "--player-stream": ["--config", RIG, "--player-stream", serve],
            "--engine": ["--rig", RIG, "--engine"]}


def drives_within(folder: Path) -> tuple[int, float, float, int]:
    """Drives played, the largest peak force over all of them [N], the largest predicted stroke [m], and the
    samples the rig clipped."""
    from microvib.files import read_drive
    from microvib.files.rig_file import load_rig
    from microvib.machine.limits import predicted_leg_quantities
    machine = load_rig(RIG).rig.machine
    count, force, stroke = 0, 0.0, 0.0
    for path in sorted(folder.glob("drive_*.csv")) + sorted(folder.glob("excitation.csv")):
        t, d = read_drive(path)
        q = predicted_leg_quantities(machine, t, d, needed=("force", "stroke"))
        count += 1
        force = max(force, float(np.max(np.abs(q["force"]))))
        stroke = max(stroke, float(np.max(np.abs(q["stroke"]))))
    clipped = 0
    if (folder / "summary.json").is_file():
        summary = json.loads((folder / "summary.json").read_text())
        clipped = sum(int(p.get("clipped_samples") or p.get("rig_clipped_samples") or 0) for p in summary["plays"])
    return count, force, stroke, clipped


def library_case(target_path: Path, folder: Path) -> tuple[int, str]:
    from microvib import ClosedLoop, LoopSettings, RigPlayer, load_rig
    from microvib.errors import LimitError
    from microvib.files import read_target, write_columns
    from microvib.loop.random_control import RandomSettings
    rig = load_rig(RIG)
    design = rig.design()
    target = read_target(target_path, design.machine.mount_point, resolution=4.0)
    told = []
    folder.mkdir(parents=True, exist_ok=True)

    class Keep:                             # every drive the loop hands its player, as it hands it over
        def playing(self, index, kind, time_, drive):
            name = "excitation.csv" if index == 0 else f"drive_{index}.csv"
            write_columns(folder / name, ("f1", "f2", "f3", "f4", "f5", "f6"), time_, drive)

        def __getattr__(self, name):
            return lambda *a, **k: None
    loop = ClosedLoop(design, RigPlayer(rig.rig), target, LoopSettings(iterations=3), progress=told.append,
                      observer=Keep(), random=RandomSettings(play_duration=8.0, levels_db=(-6.0,), full_level_plays=2))
    try:
        result = loop.run()
        return (4 if result.refused else 0), result.stopped
    except LimitError as exc:
        return 4, f"refused: {exc}"


def main() -> None:
    out = Path(sys.argv[1])
    out.mkdir(parents=True, exist_ok=True)
    cases = targets(out)
    rows = []
    for target_name, target_path in cases.items():
        for path_name, options in list(paths(out).items()) + [("library", None)]:
            if path_name == "--engine" and target_name.startswith("random"):
                continue                   # the engine plays whole records: random control streams
            folder = out / f"{target_name.replace(' ', '_')}_{path_name.strip('-')}"
            started = time.perf_counter()
            if options is None:
                code, said = library_case(target_path, folder)
            else:
                r = subprocess.run(CAMPAIGN + ["--target", str(target_path), "--out", str(folder), *QUICK, *options],
                                   capture_output=True, text=True, timeout=1800)
                code = r.returncode
                said = next((line for line in r.stderr.splitlines() if "limit" in line and "every play is checked"
                             not in line), r.stderr.strip().splitlines()[-1] if r.stderr.strip() else "")
            played, force, stroke, clipped = drives_within(folder)
            rows.append({"target": target_name, "path": path_name, "exit": code, "said": said[:240],
                         "drives_played": played, "peak_force_N": force, "peak_stroke_mm": 1e3 * stroke,
                         "rig_clipped": clipped, "beyond": force > 20.0 * (1 + 1e-9) or stroke > 1e-3 * (1 + 1e-9),
                         "seconds": time.perf_counter() - started})
            print(json.dumps(rows[-1]), flush=True)
    print("\n| target | path | exit | drives played | largest force [N] | largest stroke [mm] | rig clipped | "
          "beyond a limit | what it said |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['target']} | {r['path']} | {r['exit']} | {r['drives_played']} | {r['peak_force_N']:.3g} | "
              f"{r['peak_stroke_mm']:.3g} | {r['rig_clipped']} | {'YES' if r['beyond'] else 'no'} | {r['said']} |")
    print(f"\n{len(rows)} cases: {sum(r['beyond'] for r in rows)} with a drive played beyond a declared limit")
    (out / "audit.json").write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
