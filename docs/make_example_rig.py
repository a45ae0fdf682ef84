"""Regenerate src/microvib/data/example_rig.toml (python docs/make_example_rig.py): the paper's simulator as built.

A machine that differs from its design as a real one does: every joint 0.5 mm off in a random direction
(seed 7), platform and coil masses 5 % heavier, membranes 10 % stiffer, 5 N s/m of damping, on a force plate
with a 3 kHz sensor resonance, 1 % sensitivity errors, 0.5 % cross talk, white noise about 40 dB below the
Table 4 forces at 20 kHz, an anti-alias filter at 5 kHz and 0.1 ms latency.
"""

from pathlib import Path

import numpy as np

from microvib.files.model_file import load_model
from microvib.files import write_text

if __name__ == "__main__":
    model = load_model().simulator
    rng = np.random.default_rng(7)

    def moved(joints):
        d = rng.normal(size=joints.shape)
        return joints + 0.5e-3 * d / np.linalg.norm(d, axis=1, keepdims=True)
    base = moved(model.base_joints)
    platform = moved(model.platform_joints + model.platform_origin)   # in {B} at the nominal pose
    rows = lambda a: "[" + ", ".join("[" + ", ".join(f"{v:.6f}" for v in r) + "]" for r in a) + "]"  # noqa: E731
    sens = rng.uniform(-0.01, 0.01, 8)
    cross = np.eye(8) + 0.005 * rng.uniform(-1, 1, (8, 8))
    np.fill_diagonal(cross, 1.0)
    text = f'''# The paper's simulator as built: the virtual rig of the examples (made by docs/make_example_rig.py).
# Joints 0.5 mm off (seed 7), platform and coil masses +5 %, stiffness +10 %, damping 5 N s/m; a force
# plate with a 3 kHz sensor resonance, 1 % sensitivity errors, 0.5 % cross talk and noise ~40 dB below
# the Table 4 forces. A planner knows only the design (the built-in model).
[geometry]
base_joints = {rows(base)}
platform_joints = {rows(platform)}

[platform]
mass = {model.platform_mass * 1.05:.6f}
com = [0.0, 0.0, 0.0278]
inertia = [0.030, 0.030, 0.059]

[legs]
upper_mass = {model.upper_mass * 1.05:.6f}
upper_com = {model.upper_com}
upper_inertia = {model.upper_inertia}
lower_mass = {model.lower_mass}
lower_com = {model.lower_com}
lower_inertia = {model.lower_inertia}
stiffness = {model.stiffness * 1.10:.1f}
damping = 5.0
max_force = 20.0          # each coil's peak force [N]
max_stroke = 1.0e-3       # each leg's travel either way [m]

[measurement]
kind = "plate"
natural_frequency = 3000.0      # sensor resonance [Hz]
damping_ratio = 0.05
sensitivity = [{", ".join(f"{v:.5f}" for v in sens)}]
cross_talk = {rows(cross)}
noise_density = 3.0e-5          # [N/sqrt(Hz)] per channel: 4 mN rms at 20 kHz
anti_alias_hz = 5000.0
latency = 1.0e-4                # [s]: 2 samples at 20 kHz
oversampling = 4
seed = 1

[measurement.plate]
sensor_offset_x = 0.12
sensor_offset_y = 0.20
sensor_depth = 0.045
'''
    write_text(Path(__file__).parents[1] / "src" / "microvib" / "data" / "example_rig.toml", text)
