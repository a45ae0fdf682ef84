"""Table 5 (python docs/validation/table5.py OUT): the Table 4 target planned by the exact method and by the
paper's own method (eqs. 61-72), played in microvib's reference integrator and in the MuJoCo engine; writes
OUT/table5.md and OUT/table5.png (the amplitude errors per tone and channel)."""

import sys
from pathlib import Path

import numpy as np

from microvib import DriveSignal, compare_tones, default_target, load_model, plan_exact, simulate
from microvib.errors import EngineMissing
from microvib.planning import plan_paper
from microvib.report.reproduce import DURATION, RAMP, SAMPLE_RATE, _paper_table5

if __name__ == "__main__":
    out = Path(sys.argv[1] if len(sys.argv) > 1 else ".")
    model = load_model().simulator
    target = default_target()
    rows = []
    printed = _paper_table5()
    rows.append(("paper, ADAMS co-simulation (printed)", f"{np.nanmax(np.abs(printed[:, 1:])):.3g} %", "–", "–"))
    comparisons = {}
    for ramp, how in ((0.0, "tones started abruptly, as printed and as `microvib reproduce` runs it"),
                      (RAMP, f"tones ramped in over {RAMP:g} s")):
        paper = plan_paper(model, target, sample_rate=SAMPLE_RATE, duration=DURATION, ramp=ramp)
        run = simulate(model, DriveSignal(paper.time, paper.leg_forces), paper.time, integrator="reference",
                       rtol=1e-10)
        comparisons[f"paper's method (eqs. 61-72) re-run in our simulation, {how}"] = compare_tones(
            target, run.time, run.wrench, ramp=RAMP)
    plan = plan_exact(model, target, sample_rate=SAMPLE_RATE, duration=DURATION, ramp=RAMP)
    run = simulate(model, DriveSignal(plan.time, plan.leg_forces), plan.time, integrator="reference", rtol=1e-12)
    comparisons["microvib exact plan, our simulation"] = compare_tones(target, run.time, run.wrench, ramp=RAMP)
    try:
        from microvib.machine.engine import run_drive
        engine = run_drive(model, plan.time, plan.leg_forces, samples_per_step=2)
        t = plan.time[::2][: engine.wrench.shape[0]]
        comparisons["microvib exact plan, MuJoCo engine"] = compare_tones(target, t, engine.wrench, ramp=RAMP)
    except EngineMissing:
        pass
    for name, c in comparisons.items():
        s = c.summary()
        rows.append((name, f"{s['max_difference_pct']:.2g} %", f"{s['max_phase_error_deg']:.2g}°",
                     f"{s['max_leakage_pct']:.2g} %"))
    lines = ["| | largest amplitude error | largest phase error | largest leakage |", "|---|---|---|---|"]
    lines += [f"| {a} | {b} | {c} | {d} |" for a, b, c, d in rows]
    lines += ["", f"The drive is {DURATION:g} s at {SAMPLE_RATE:g} Hz with {RAMP:g} s raised-cosine ramps; the errors "
              "are over the steady part, tone by tone."]
    (out / "table5.md").write_text("\n".join(lines) + "\n")
    from matplotlib.figure import Figure
    fig = Figure(figsize=(7, 3.2))
    ax = fig.subplots()
    for k, (name, c) in enumerate(comparisons.items()):
        ax.semilogy(np.abs(np.nan_to_num(c.difference_pct)).ravel() + 1e-12, "o", ms=3, label=name)
    ax.set_xlabel("tone and channel (4 tones x 6 channels)"), ax.set_ylabel("|amplitude error| [%]")
    ax.legend(fontsize=7), ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "table5.png", dpi=90)
    print("\n".join(lines))
