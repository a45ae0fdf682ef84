"""The README's open-loop table (python docs/open_loop_mismatch.py): Table 4 planned on the design, played on rigs.

Each rig differs from the design as its row says; the measurement is ideal unless the row says otherwise.
"""

import numpy as np

from microvib import load_model
from microvib.files import default_target
from microvib.planning import plan_exact
from microvib.machine.plate import ForcePlate
from microvib.machine.rig import VirtualRig
from microvib.disturbance.spectrum import compare_tones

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
    for name, rig in rigs:
        run = rig.run(plan.time, plan.leg_forces)
        s = compare_tones(target, run.time, run.measured, ramp=0.1).summary()
        print(f"| {name} | {s['max_difference_pct']:.3g} % | {s['max_phase_error_deg']:.3g} deg | "
              f"{s['max_leakage_pct']:.3g} % |")
