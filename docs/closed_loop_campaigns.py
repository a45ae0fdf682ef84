"""The closing note's convergence tables (python docs/closed_loop_campaigns.py [OUT]): campaigns on drawn rigs.

Three machines drawn from the example tolerances with seeds the development did not use (101-103): joints
0.5 mm off, force gains +-3 %, masses +-5 %, stiffness +-10 %, damping up to 5 N s/m, a force plate with a
3 kHz sensor resonance, 1 % sensitivity errors and noise 40 dB below the Table 4 forces. On each: Table 4,
the example tone table (40-880 Hz) and a 20 s wheel run-up, every campaign from its own excitation.
"""

import json
import sys
import tempfile
from importlib import resources
from pathlib import Path

from microvib.campaign import CampaignSettings, RigPlayer, run_campaign
from microvib.config import declared_chain, draw_rig_text, load_model, load_rig
from microvib.files import read_target

if __name__ == "__main__":
    out = Path(sys.argv[1] if len(sys.argv) > 1 else tempfile.mkdtemp(prefix="microvib-campaigns-"))
    data = resources.files("microvib.data")
    design = load_model()
    targets = {"table4": data / "table4_tones.csv", "example_tones": data / "example_tones.csv",
               "run_up": data / "ithaco_e_wheel_run_up.toml"}
    rows = []
    for seed in (101, 102, 103):
        folder = out / f"rig_{seed}"
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "rig.toml").write_text(draw_rig_text(design, data / "example_tolerances.toml", seed))
        rig = load_rig(folder / "rig.toml")
        for name, path in targets.items():
            target = read_target(path, design.simulator.mount_point)
            summary = run_campaign(folder / name, design, RigPlayer(rig.rig), target,
                                   chain_table=declared_chain(rig.model.values["measurement"]),
                                   settings=CampaignSettings(), progress=lambda m: None)
            key = "max_difference_pct" if name != "run_up" else "rms_error_pct"
            errors = [p[key] for p in summary["plays"]]
            extra = ([p["max_phase_error_deg"] for p in summary["plays"]] if name != "run_up"
                     else [p["trac_min"] for p in summary["plays"]])
            rows.append((seed, name, errors, extra, summary["stopped"], summary["wall_s"],
                         summary["calibration"]["misfit_pct"]))
            print(f"| {seed} | {name} | " + " -> ".join(f"{e:.3g}" for e in errors) + " | "
                  + " -> ".join(f"{e:.4g}" for e in extra) + f" | {summary['stopped']} | {summary['wall_s']:.0f} s |",
                  flush=True)
    (out / "tables.json").write_text(json.dumps(rows, indent=1))
    print(f"wrote {out}")
