"""
Plan the paper's Table 4 and play it in the simulation
======================================================

The exact planner makes the drive whose base wrench is the target under the full nonlinear model; played in
microvib's own simulation it gives the target back to a few parts in a million (the paper's own method:
half a percent, its co-simulation 7.5 %).
"""

import matplotlib.pyplot as plt

from microvib import DriveSignal, compare_tones, default_target, load_model, plan_exact, simulate

model = load_model().simulator
target = default_target()                       # the paper's Table 4: tones at 50, 100, 200 and 250 Hz
plan = plan_exact(model, target, sample_rate=20_000.0, duration=0.3, ramp=0.1)
run = simulate(model, DriveSignal(plan.time, plan.leg_forces), plan.time)
comparison = compare_tones(target, run.time, run.wrench, ramp=0.1)
print(comparison.table())

fig, (ax_f, ax_w) = plt.subplots(2, 1, sharex=True, figsize=(7, 5))
for leg in range(6):
    ax_f.plot(plan.time, plan.leg_forces[:, leg], lw=0.8, label=f"leg {leg + 1}")
ax_f.set_ylabel("leg force [N]")
ax_f.legend(ncol=3, fontsize=7)
ax_w.plot(run.time, run.wrench[:, 2], lw=0.8, label="Fz, simulated")
ax_w.plot(run.time, plan.target[:, 2], "--", lw=0.8, label="Fz, target under the ramps")
ax_w.set_ylabel("Fz [N]"), ax_w.set_xlabel("time [s]")
ax_w.legend(fontsize=7)
fig.tight_layout()
