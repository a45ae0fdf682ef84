"""The open-loop mismatch (python docs/validation/open_loop.py OUT): Table 4 planned on the design, played on
rigs that differ from it as each row says (the measurement ideal unless the row says otherwise); writes
OUT/open_loop.md. This is the error that identification, calibration and iteration are to take away.
"""

import sys
from pathlib import Path

import numpy as np

from microvib import load_model
from microvib.files import default_target
from microvib.planning import plan_exact
from microvib.machine.plate import ForcePlate
from microvib.machine.rig import VirtualRig
from microvib.disturbance.spectrum import compare_tones
from microvib.machine.drive_path import DrivePath

if __name__ == "__main__":
    design = load_model().simulator
    target = default_target()
    plan = plan_exact(design, target, sample_rate=20_000.0, duration=0.6, ramp=0.1)
    rng = np.random.default_rng(7)

    def moved(joints):
        d = rng.normal(size=joints.shape)
        return joints + 0.5e-3 * d / np.linalg.norm(d, axis=1, keepdims=True)
    base = moved(design.base_joints)
    top = moved(design.platform_joints + design.platform_origin)
    joints = design.replace(base_joints=base, platform_joints=top - top.mean(axis=0), platform_origin=top.mean(axis=0))
    gains = 1 + np.random.default_rng(3).uniform(-0.03, 0.03, 6)
    heavier = dict(platform_mass=1.05 * design.platform_mass, upper_mass=1.05 * design.upper_mass,
                   stiffness=1.1 * design.stiffness, damping=5.0)
    rigs = [("the design itself", VirtualRig(design)),
            ("the design, anti-alias filter at 5 kHz", VirtualRig(design, anti_alias_hz=5000.0)),
            ("joints 0.5 mm off (seed 7)", VirtualRig(joints)),
            ("force gains within +-3 % (seed 3)", VirtualRig(design, force_gain=gains)),
            ("masses +5 %, stiffness +10 %, damping 5 N s/m", VirtualRig(design.replace(**heavier))),
            ("all of these, plate, 3 kHz resonance, noise, anti-alias 5 kHz, 0.1 ms latency",
             VirtualRig(joints.replace(**heavier), ForcePlate(0.12, 0.2, 0.045), force_gain=gains,
                        natural_frequency=3000.0, damping_ratio=0.05, noise_density=3e-5, anti_alias_hz=5000.0,
                        latency=1e-4, seed=1))]
    rigs += [("the design, behind a smooth DAC 1 ms late", VirtualRig(design, path=DrivePath("none", 1e-3))),
             ("the design, on a mount resonating at 250 Hz",
              VirtualRig(design, mount_frequency=250.0, mount_damping_ratio=0.05))]
    lines = ["| machine as built | largest amplitude error | largest phase error | largest leakage |",
             "|---|---|---|---|"]
    for name, rig in rigs:
        run = rig.run(plan.time, plan.leg_forces)
        s = compare_tones(target, run.time, run.measured, ramp=0.1).summary()
        lines.append(f"| {name} | {s['max_difference_pct']:.3g} % | {s['max_phase_error_deg']:.3g}° | "
                     f"{s['max_leakage_pct']:.3g} % |")
    lines += ["", "Table 4 planned on the design, 0.6 s at 20 kHz with 0.1 s ramps, played on each rig (oversampling 4)."]
    out = Path(sys.argv[1] if len(sys.argv) > 1 else ".")
    (out / "open_loop.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
