"""The loop on machines it was not built from (python docs/loop_zoo.py [OUT]): the closing note's tables.

Six machines drawn from the example tolerances with seeds the development did not use (201-206), each
behind a drive path or a mount the loop is not told of:

* the virtual rig with the example chain (a force plate, a 3 kHz sensor, a hold), as designed;
* the virtual rig behind a smooth DAC 1.2 ms late (no hold, 24 samples);
* the virtual rig with a hold and a mount resonance at 180 Hz inside the band;
* the MuJoCo engine (no hold, its own integrator), white noise;
* the engine 1 ms late;
* the engine on a mount resonating at 250 Hz.

On each: Table 4, the example tone table (40-880 Hz) and the run-up through the suspension modes
(1.7-40 Hz in 8 s), each campaign from its own excitation; beside each, the error of the design's own plan
played on the machine (what the loop must never end worse than), and the calibration's reduced chi-square,
fitted drive path and stiffness, platform mass and damping against the truth.
"""

import dataclasses
import json
import sys
import tempfile
import time
from importlib import resources
from pathlib import Path

from microvib.campaign import CampaignSettings, run_campaign
from microvib.files.model_file import load_model
from microvib.files.rig_file import declared_chain, draw_rig_text, load_rig, model_rig
from microvib.machine.drive_path import DrivePath
from microvib.files import read_target
from microvib.loop.closed_loop import ClosedLoop
from microvib.machine.rig import RigPlayer

MOMENTS = [3e-5, 3e-5, 3e-5, 5e-6, 5e-6, 5e-6]        # a plate's force noise, and its moments' over ~0.15 m


def machines(design, data, folder):
    from microvib.machine.engine import EnginePlayer
    out = []
    for seed, name, kind, change in (
            (201, "rig, plate, hold", "rig", {}),
            (202, "rig, no hold, 1.2 ms late", "rig", {"path": DrivePath("none", 1.2e-3)}),
            (203, "rig, hold, mount 180 Hz", "rig", {"mount_frequency": 180.0, "mount_damping_ratio": 0.04}),
            (204, "engine, no hold", "engine", {}),
            (205, "engine, 1 ms late", "engine", {"delay": 1e-3}),
            (206, "engine, mount 250 Hz", "engine", {"mount": (250.0, 0.05)})):
        path = folder / f"rig_{seed}.toml"
        path.write_text(draw_rig_text(design, data / "example_tolerances.toml", seed))
        rig = load_rig(path)
        if kind == "rig":
            truth = dataclasses.replace(rig.rig, **change)
            player, chain = RigPlayer(truth), declared_chain(rig.model.values["measurement"])
        else:
            truth = rig.rig
            player, chain = EnginePlayer(rig.rig.machine, noise_density=MOMENTS, seed=seed, **change), {}
        out.append((seed, name, truth, player, chain))
    return out


if __name__ == "__main__":
    out = Path(sys.argv[1] if len(sys.argv) > 1 else tempfile.mkdtemp(prefix="microvib-zoo-"))
    out.mkdir(parents=True, exist_ok=True)
    data = resources.files("microvib.data")
    design = load_model()
    targets = {"Table 4": data / "table4_tones.csv", "example tones": data / "example_tones.csv",
               "run-up through the modes": data / "run_up_through_modes.toml"}
    rows = []
    print("| machine | target | design's plan | plays (amplitude % / phase deg, or RMS % / TRAC) | stop | "
          "chi-square | path | stiffness fit/truth | mass fit/truth | damping fit/truth | wall |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for seed, name, truth, player, chain in machines(design, data, out):
        for label, path in targets.items():
            target = read_target(path, design.simulator.mount_point)
            tones = label != "run-up through the modes"
            folder = out / f"{seed}_{label.replace(' ', '_')}"
            started = time.perf_counter()
            summary = run_campaign(folder, design, player, target, chain_table=chain, settings=CampaignSettings(),
                                   progress=lambda m: None)
            wall = time.perf_counter() - started
            loop = ClosedLoop(model_rig(design, chain), player, target, CampaignSettings())
            d_time, d_drive = loop.plan(loop.design_rig, summary["plays"][0]["duration_s"])
            design_play = loop.play(d_time, d_drive, index=0, kind="design plan")
            plays = summary["plays"]
            if tones:
                cells = " -> ".join(f"{p['max_difference_pct']:.3g}/{p['max_phase_error_deg']:.3g}" for p in plays)
                base = f"{design_play.errors['max_difference_pct']:.3g}/{design_play.errors['max_phase_error_deg']:.3g}"
            else:
                cells = " -> ".join(f"{p['rms_error_pct']:.3g}/{p['trac_min']:.6f}" for p in plays)
                base = f"{design_play.errors['rms_error_pct']:.3g}/{design_play.errors['trac_min']:.6f}"
            cal = summary["calibration"]
            fitted = {p["name"]: p["fitted"] for p in cal["parameters"]}
            m = truth.machine
            row = {"seed": seed, "machine": name, "target": label, "design_plan": design_play.errors,
                   "plays": plays, "stopped": summary["stopped"], "chi_square": cal["reduced_chi_square"],
                   "path": cal["path"], "credible": cal["credible"], "wall_s": wall,
                   "stiffness": [fitted["legs.stiffness"], m.stiffness],
                   "platform_mass": [fitted["platform.mass"], m.platform_mass],
                   "damping": [fitted["legs.damping"], m.damping]}
            rows.append(row)
            print(f"| {name} | {label} | {base} | {cells} | {summary['stopped'].split(';')[0]} | "
                  f"{cal['reduced_chi_square']:.3g} | {cal['path']['hold']}, {1e3 * cal['path']['delay_s']:.3g} ms | "
                  f"{row['stiffness'][0]:.6g}/{row['stiffness'][1]:.6g} | "
                  f"{row['platform_mass'][0]:.5g}/{row['platform_mass'][1]:.5g} | "
                  f"{row['damping'][0]:.3g}/{row['damping'][1]:.3g} | {wall:.0f} s |", flush=True)
    (out / "zoo.json").write_text(json.dumps(rows, indent=1, default=float))
    print(f"wrote {out}")
