"""The loop on machines it was not built from (python docs/validation/campaigns.py [OUT]): writes
OUT/campaigns.md, OUT/campaigns.png and OUT/campaigns.json.

Six machines drawn from the example tolerances with seeds the development did not use (201-206), each
behind a drive path or a mount the loop is not told of:

* the virtual rig with the example chain (a force plate, a 3 kHz sensor, a hold), as designed;
* the virtual rig behind a smooth DAC 1.2 ms late (no hold, 24 samples);
* the virtual rig with a hold and a mount resonance at 180 Hz inside the band;
* the MuJoCo engine (no hold, its own integrator), white noise;
* the engine 1 ms late;
* the engine on a mount resonating at 250 Hz.

On each: Table 4, the example tone table (40-880 Hz) and the run-up through the suspension modes
(1.7-40 Hz in 8 s), each campaign from its own excitation (with ``MICROVIB_DOCS_ZOO=full``; by default, as the
docs build runs it, four of the machines and two of the targets); beside each, the error of the design's own plan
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
from microvib.machine.rig_player import RigPlayer

MOMENTS = [3e-5, 3e-5, 3e-5, 5e-6, 5e-6, 5e-6]        # a plate's force noise, and its moments' over ~0.15 m


#: seed -> the machine's name, what plays it, and what it is not told of
MACHINES = {
    201: ("rig, plate, hold", "rig", {}),
    202: ("rig, no hold, 1.2 ms late", "rig", {"path": DrivePath("none", 1.2e-3)}),
    203: ("rig, hold, mount 180 Hz", "rig", {"mount_frequency": 180.0, "mount_damping_ratio": 0.04}),
    204: ("engine, no hold", "engine", {}),
    205: ("engine, 1 ms late", "engine", {"delay": 1e-3}),
    206: ("engine, mount 250 Hz", "engine", {"mount": (250.0, 0.05)})}


def machine(seed, design, data, folder):
    """The machine drawn with ``seed``: its name, its truth, its player and the chain its file declares."""
    from microvib.machine.engine import EnginePlayer
    name, kind, change = MACHINES[seed]
    path = folder / f"rig_{seed}.toml"
    path.write_text(draw_rig_text(design, data / "example_tolerances.toml", seed))
    rig = load_rig(path)
    if kind == "rig":
        truth = dataclasses.replace(rig.rig, **change)
        return name, truth, RigPlayer(truth), declared_chain(rig.model.values["measurement"])
    return name, rig.rig, EnginePlayer(rig.rig.machine, noise_density=MOMENTS, seed=seed, **change), {}


def _table(rows) -> list[str]:
    lines = ["| machine | target | design's own plan | each play | stop | chi-square | on bound / beyond 3 sigma | "
             "fitted path | "
             "stiffness fit / truth [N/m] | platform mass fit / truth [kg] | damping fit / truth [N s/m] | "
             "campaign [s] |", "|---" * 12 + "|"]
    for r in rows:
        lines.append(f"| {r['machine']} | {r['target']} | {r['design_cell']} | {r['plays_cell']} | "
                     f"{r['stopped'].split(';')[0]} | {r['chi_square']:.3g} | {len(r['on_bound'])} / {len(r['suspect'])} | "
                     f"{r['path']['hold']}, "
                     f"{1e3 * r['path']['delay_s']:.3g} ms | {r['stiffness'][0]:.6g} / {r['stiffness'][1]:.6g} | "
                     f"{r['platform_mass'][0]:.5g} / {r['platform_mass'][1]:.5g} | "
                     f"{r['damping'][0]:.3g} / {r['damping'][1]:.3g} | {r['wall_s']:.0f} |")
    return lines


TARGETS = {"Table 4": "table4_tones.csv", "example tones": "example_tones.csv",
           "run-up through the modes": "run_up_through_modes.toml"}


def _setting(seed: int, label: str, work: Path, part: str):
    """The design, the machine drawn with ``seed`` (its name, truth, player and declared chain) and the target
    ``label``, in a folder of ``work`` of their own."""
    data = resources.files("microvib.data")
    design = load_model()
    folder = work / f"{seed}_{label.replace(' ', '_')}_{part}"
    folder.mkdir(parents=True)
    return (design, folder, *machine(seed, design, data, folder),
            read_target(data / TARGETS[label], design.simulator.mount_point))


def _cell(errors: dict, label: str) -> str:
    """A play's cell of the table: its largest amplitude and phase errors on a tone table, its worst channel's
    RMS error and smallest TRAC on the run-up."""
    if label == "run-up through the modes":
        return f"{errors['rms_error_pct']:.3g} % / {errors['trac_min']:.5f}"
    return f"{errors['max_difference_pct']:.3g} % / {errors['max_phase_error_deg']:.3g}°"


def campaign_row(seed: int, label: str, work: Path) -> dict:
    """One machine's campaign on one target: its row of the table, less the design's own plan
    (:func:`design_plan_errors`)."""
    design, folder, name, truth, player, chain, target = _setting(seed, label, work, "campaign")
    started = time.perf_counter()
    # the table's numbers are the summary's: no report's figures, and the series kept as .npy, not as CSV text
    # (the same summary but its files' names: tests/test_reliability_loop.py)
    summary = run_campaign(folder / "campaign", design, player, target, chain_table=chain,
                           settings=CampaignSettings(), progress=lambda m: None, report=False, data_format="npy")
    assert not (folder / "campaign" / "report.html").exists()
    wall = time.perf_counter() - started
    plays = summary["plays"]
    cells = " → ".join(_cell(p, label) for p in plays)
    cal = summary["calibration"]
    fitted = {p["name"]: p["fitted"] for p in cal["parameters"]}
    m = truth.machine
    return {"seed": seed, "machine": name, "target": label, "plays": plays,
            "plays_cell": cells, "stopped": summary["stopped"],
            "chi_square": cal["reduced_chi_square"], "path": cal["path"], "credible": cal["credible"],
            "on_bound": cal["on_bound"], "suspect": cal["suspect"],
            "wall_s": wall, "stiffness": [fitted["legs.stiffness"], m.stiffness],
            "platform_mass": [fitted["platform.mass"], m.platform_mass],
            "damping": [fitted["legs.damping"], m.damping]}


def design_plan_errors(seed: int, label: str, work: Path) -> dict:
    """The design's own exact plan played once on the same machine, for the target's duration (that of the
    campaign's plays): its errors and its cell of the table. It needs nothing of the campaign, so it runs as a
    job of its own."""
    design, folder, name, truth, player, chain, target = _setting(seed, label, work, "design")
    loop = ClosedLoop(model_rig(design, chain), player, target, CampaignSettings())
    d_time, d_drive = loop.plan(loop.design_rig, loop.target_duration())
    base = loop.play(d_time, d_drive, index=0, kind="design plan").errors
    return {"design_plan": base, "design_cell": _cell(base, label)}


if __name__ == "__main__":
    import multiprocessing
    import os
    from concurrent.futures import ProcessPoolExecutor

    out = Path(sys.argv[1] if len(sys.argv) > 1 else tempfile.mkdtemp(prefix="microvib-zoo-"))
    out.mkdir(parents=True, exist_ok=True)
    full = os.environ.get("MICROVIB_DOCS_ZOO") == "full"
    labels = [label for label in TARGETS if full or label != "example tones"]
    seeds = [seed for seed in MACHINES if full or seed in (202, 203, 205, 206)]
    work = Path(tempfile.mkdtemp(prefix="microvib-zoo-"))
    # the campaigns are independent: one process each, as many at once as there are cores ("spawn": the
    # compiled kernels' threads do not survive a fork)
    with ProcessPoolExecutor(max_workers=os.cpu_count() or 1,
                             mp_context=multiprocessing.get_context("spawn")) as pool:
        # The longest jobs first, so that no long one starts last and runs alone: the campaigns on the engine
        # (it integrates at about real time, the rig's fast paths many times faster), then the rig's; then
        # the design's plans, a play each, which fill the cores while the last campaigns finish.
        pairs = [(seed, label) for seed in seeds for label in labels]       # the table's order
        longest_first = sorted(pairs, key=lambda pair: MACHINES[pair[0]][1] != "engine")
        campaign_jobs = {pair: pool.submit(campaign_row, *pair, work) for pair in longest_first}
        design_jobs = {pair: pool.submit(design_plan_errors, *pair, work) for pair in longest_first}
        rows = []
        for pair in pairs:
            rows.append({**campaign_jobs[pair].result(), **design_jobs[pair].result()})
            print(_table(rows)[-1], flush=True)
    lines = _table(rows)
    lines += ["", "Each cell of plays is a play's largest amplitude error and phase error (tones), or its worst "
              "channel's RMS error and smallest TRAC (the run-up); the design's own plan is the design's exact plan "
              "played on the same machine, for comparison (the loop may play it too when it predicts it does "
              "better). Machines drawn from the example tolerances with seeds 201-206, none used in "
              "development. A campaign's seconds are its wall time where the docs build runs it (its series kept "
              "as .npy), beside the other untimed validation scripts and the gallery, its campaigns side by side on "
              "the machine's cores."]
    (out / "campaigns.md").write_text("\n".join(lines) + "\n")
    (out / "campaigns.json").write_text(json.dumps(rows, indent=1, default=float))
    from matplotlib.figure import Figure
    fig = Figure(figsize=(8, 3.5))
    axes = fig.subplots(1, 2)
    for r in rows:
        tones = r["target"] != "run-up through the modes"
        ax = axes[0 if tones else 1]
        values = [p["max_difference_pct"] if tones else p["rms_error_pct"] for p in r["plays"]]
        ax.semilogy(range(1, len(values) + 1), values, "o-", label=f"{r['machine']}, {r['target']}")
    axes[0].axhline(0.1, color="C3", ls="--", lw=0.8)
    axes[1].axhline(1.0, color="C3", ls="--", lw=0.8)
    axes[0].set_title("tone tables: largest amplitude error [%]", fontsize=9)
    axes[1].set_title("run-up: worst channel's RMS error [%]", fontsize=9)
    for ax in axes:
        ax.set_xlabel("play"), ax.grid(alpha=0.3, which="both"), ax.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(out / "campaigns.png", dpi=90)
    print("\n".join(lines))
