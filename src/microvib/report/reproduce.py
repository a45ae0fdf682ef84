"""``microvib reproduce``: the paper end to end on the default model, as an HTML report.

Edge module: it runs the physics, the engine and the plots, and writes files.
"""

from __future__ import annotations

import base64
import html
import time as _time
from importlib import resources
from pathlib import Path

import numpy as np

from ..files.model_file import load_model
from ..errors import EngineMissing
from ..files import LEG_COLUMNS, default_target, write_bytes, write_columns, write_json, write_text
from ..mechanics.modes import PAPER_MODE_SHAPES, PAPER_NASTRAN_HZ, PAPER_THEORETICAL_HZ, normal_modes
from ..planning import plan_exact, plan_paper
from ..mechanics.simulation import DriveSignal, simulate
from ..disturbance.spectrum import amplitude_spectrum, compare_tones
from ..disturbance.targets import CHANNELS, UNITS

DURATION, RAMP, SAMPLE_RATE = 0.4, 0.1, 20_000.0


def _paper_table5():
    path = resources.files("microvib.data").joinpath("table5_paper.csv")
    rows = [r for r in path.read_text().splitlines() if r and not r.startswith("#")][1:]
    return np.array([[float(x) for x in r.split(",")] for r in rows])


def _table(header, rows, fmt="{:.4g}") -> str:
    def cell(v):
        if isinstance(v, str):
            return html.escape(v)
        if v is None or (isinstance(v, float) and not np.isfinite(v)):
            return "–"
        text = fmt.format(v)
        if text.lstrip("-").strip("0.") == "":       # a rounded zero: no sign, no run of digits
            return "0"
        return text
    out = ["<table><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in header) + "</tr>"]
    out += ["<tr>" + "".join(f"<td>{cell(v)}</td>" for v in row) + "</tr>" for row in rows]
    return "\n".join(out) + "</table>"


def reproduce(out_dir, progress=print) -> dict:
    """Run the paper end to end; write report.html, figures, CSV tables and summary.json into ``out_dir``."""
    from . import plots

    out = Path(out_dir)
    started = _time.perf_counter()
    loaded = load_model()
    model = loaded.simulator
    target = default_target()
    steps = ["modes", "exact plan", "own simulation", "engine", "paper's method", "figures", "report"]

    def step(i):
        progress(f"[{i + 1}/{len(steps)}] {steps[i]} ({_time.perf_counter() - started:.0f} s)")

    step(0)
    ours = normal_modes(model)
    try:
        from ..machine.engine import engine_modes, run_drive
        engine_m = engine_modes(model)
        have_engine = True
    except EngineMissing:    # the engine is optional: report its absence, never hide another error
        engine_m, have_engine = None, False

    step(1)
    plan = plan_exact(model, target, sample_rate=SAMPLE_RATE, duration=DURATION, ramp=RAMP)
    step(2)
    sim = simulate(model, DriveSignal(plan.time, plan.leg_forces), plan.time, integrator="reference")
    cmp_sim = compare_tones(target, sim.time, sim.wrench, ramp=RAMP)
    step(3)
    if have_engine:
        eng = run_drive(model, plan.time, plan.leg_forces, samples_per_step=1)
        cmp_eng = compare_tones(target, eng.time, eng.wrench, ramp=RAMP)
    step(4)
    paper = plan_paper(model, target, sample_rate=SAMPLE_RATE, duration=DURATION, ramp=0.0)
    sim_paper = simulate(model, DriveSignal(paper.time, paper.leg_forces), paper.time, integrator="reference",
                         rtol=1e-10)
    cmp_paper = compare_tones(target, sim_paper.time, sim_paper.wrench, ramp=RAMP)

    step(5)
    figures = {}
    figures["geometry"] = plots.geometry_figure(model)
    figures["mode_shapes"] = plots.mode_shapes_figure(model, ours)
    series = {"target": plan.target + plan.correction, "microvib simulation": sim.wrench}
    if have_engine:
        series["MuJoCo engine"] = eng.wrench
    figures["time_domain"] = plots.time_domain_figure(sim.time, series, window=(0.2, 0.24), reference="target")
    steady = (sim.time >= RAMP) & (sim.time <= DURATION - RAMP)
    spectra = {"microvib simulation": amplitude_spectrum(sim.time[steady], sim.wrench[steady])}
    if have_engine:
        spectra["MuJoCo engine"] = amplitude_spectrum(eng.time[steady], eng.wrench[steady])
    figures["frequency_domain"] = plots.frequency_domain_figure(spectra, target)
    from ..mechanics.kinematics import platform_kinematics
    strokes = platform_kinematics(model, plan.trajectory.pose).leg_lengths - model.nominal_leg_lengths
    figures["legs"] = plots.legs_figure(plan.time, plan.leg_forces, strokes)
    images = {}
    for name, fig in figures.items():
        images[name] = plots.png_bytes(fig)
        write_bytes(out / f"{name}.png", images[name])

    step(6)
    # Tables and data files
    write_columns(out / "drive.csv", LEG_COLUMNS, plan.time, plan.leg_forces)
    write_columns(out / "wrench_microvib.csv", CHANNELS, sim.time, sim.wrench)
    if have_engine:
        write_columns(out / "wrench_mujoco.csv", CHANNELS, eng.time, eng.wrench)
    t3 = {"microvib_hz": ours.frequencies_hz.tolist(),
          "mujoco_hz": engine_m.frequencies_hz.tolist() if have_engine else None,
          "paper_theoretical_hz": list(PAPER_THEORETICAL_HZ), "paper_nastran_hz": list(PAPER_NASTRAN_HZ),
          "mode_names": list(ours.mode_names)}
    paper_t5 = _paper_table5()
    t5_rows = []
    for k, f in enumerate(target.frequencies):
        for c, ch in enumerate(CHANNELS):
            if target.amplitudes[k, c] == 0:
                continue
            t5_rows.append([f, ch, paper_t5[k, 1 + c], cmp_paper.difference_pct[k, c], cmp_sim.difference_pct[k, c],
                            cmp_eng.difference_pct[k, c] if have_engine else np.nan,
                            cmp_sim.phase_error_deg[k, c], cmp_eng.phase_error_deg[k, c] if have_engine else np.nan])
    write_text(out / "table5.csv", "frequency_hz,channel,paper_printed_pct,paper_method_rerun_pct,exact_microvib_pct,"
               "exact_mujoco_pct,exact_microvib_phase_deg,exact_mujoco_phase_deg\n"
               + "".join(",".join([f"{r[0]:g}", r[1]] + [f"{v:.6g}" for v in r[2:]]) + "\n" for r in t5_rows))
    write_text(out / "table3.csv", "mode,name,microvib_hz,mujoco_hz,paper_theoretical_hz,paper_nastran_hz\n"
               + "".join(f"{j + 1},{ours.mode_names[j]},{ours.frequencies_hz[j]:.6f},"
                         f"{engine_m.frequencies_hz[j] if have_engine else float('nan'):.6f},"
                         f"{PAPER_THEORETICAL_HZ[j]},{PAPER_NASTRAN_HZ[j]}\n" for j in range(6)))
    summary = {
        "model": loaded.source, "model_sha256": loaded.sha256,
        "drive": {"duration_s": DURATION, "ramp_s": RAMP, "sample_rate_hz": SAMPLE_RATE},
        "table3": t3,
        "table5": {"paper_printed_max_pct": float(np.abs(paper_t5[:, 1:]).max()),
                   "paper_method_rerun": cmp_paper.summary() | {"tones": None},
                   "exact_microvib": cmp_sim.summary() | {"tones": None},
                   "exact_mujoco": (cmp_eng.summary() | {"tones": None}) if have_engine else None},
        "engine_realtime_factor": eng.realtime_factor if have_engine else None,
        "legs": plan.leg_summary(model),
        "plan_diagnostics": plan.diagnostics,
        "wall_s": None,
    }
    summary["wall_s"] = _time.perf_counter() - started
    write_json(out / "summary.json", summary)
    write_text(out / "report.html", _html(model, loaded, ours, engine_m, target, t5_rows, cmp_sim,
                                          cmp_eng if have_engine else None, cmp_paper, images, summary))
    progress(f"wrote {out / 'report.html'} in {summary['wall_s']:.0f} s")
    return summary


def _img(images, name, alt):
    data = base64.b64encode(images[name]).decode()
    return f'<figure><img alt="{html.escape(alt)}" src="data:image/png;base64,{data}"><figcaption>{html.escape(alt)}</figcaption></figure>'


def _html(model, loaded, ours, engine_m, target, t5_rows, cmp_sim, cmp_eng, cmp_paper, images, summary) -> str:
    def pct(a, b):
        return 100 * (a - b) / b
    t3 = [["microvib"] + list(ours.frequencies_hz)]
    if engine_m is not None:
        t3.append(["MuJoCo engine"] + list(engine_m.frequencies_hz))
        t3.append(["engine vs microvib [%]"] + [pct(a, b) for a, b in zip(engine_m.frequencies_hz, ours.frequencies_hz)])
    t3 += [["paper, theoretical"] + list(PAPER_THEORETICAL_HZ),
           ["microvib vs paper theory [%]"] + [pct(a, b) for a, b in zip(ours.frequencies_hz, PAPER_THEORETICAL_HZ)],
           ["paper, NASTRAN"] + list(PAPER_NASTRAN_HZ),
           ["microvib vs NASTRAN [%]"] + [pct(a, b) for a, b in zip(ours.frequencies_hz, PAPER_NASTRAN_HZ)]]
    coords = ["x", "y", "z", "γ", "β", "α"]
    shapes = [[coords[i]] + list(ours.mode_shapes[i]) + list(PAPER_MODE_SHAPES[i]) for i in range(6)]
    model_rows = [["model file", loaded.source],
                  ["R_p, R_b, H [m]", f"{np.linalg.norm(model.platform_joints[0, :2]):.6g}, "
                                      f"{np.linalg.norm(model.base_joints[0, :2]):.6g}, {model.platform_origin[2]:.6g}"],
                  ["platform mass [kg]", f"{model.platform_mass}"], ["platform centroid in {P} [m]", str(model.platform_com.tolist())],
                  ["platform inertia about centroid [kg m²]", str(np.diag(model.platform_inertia).tolist())],
                  ["upper leg: mass [kg], centroid from P_i [m], I_r [kg m²]", f"{model.upper_mass}, {model.upper_com}, {model.upper_inertia}"],
                  ["lower leg: mass [kg], centroid from B_i [m], I_t [kg m²]", f"{model.lower_mass}, {model.lower_com}, {model.lower_inertia}"],
                  ["stiffness k [N/m], damping c [N s/m]", f"{model.stiffness}, {model.damping}"],
                  ["nominal leg length [m]", f"{model.nominal_leg_lengths[0]:.6f}"]]
    t4 = [[f] + list(target.amplitudes[k]) for k, f in enumerate(target.frequencies)]
    legs = [[l["leg"], l["peak_force_n"], 1e6 * l["peak_stroke_m"], 1e3 * l["peak_velocity_m_s"]] for l in summary["legs"]]
    s_sim, s_paper = cmp_sim.summary(), cmp_paper.summary()
    s_eng = cmp_eng.summary() if cmp_eng is not None else None
    leak = [["paper's method re-run (our simulation)", s_paper["max_leakage_pct"]],
            ["exact plan, our simulation", s_sim["max_leakage_pct"]]]
    if s_eng:
        leak.append(["exact plan, MuJoCo engine", s_eng["max_leakage_pct"]])
    css = ("body{font-family:sans-serif;max-width:1200px;margin:2em auto;color:#222}"
           "table{border-collapse:collapse;margin:1em 0;font-size:13px}td,th{border:1px solid #bbb;padding:3px 8px;"
           "text-align:right}th{background:#eee}img{max-width:100%}figcaption{font-size:12px;color:#555}")
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>microvib: paper reproduction</title><style>{css}</style></head>
<body>
<h1>microvib: reproduction of the micro-vibration simulator paper</h1>
<p>Model: {html.escape(loaded.source)} (sha256 {loaded.sha256[:12]}…). Drive: {DURATION} s at {SAMPLE_RATE:g} Hz with
{RAMP} s raised-cosine ramps; tones compared over {cmp_sim.window[0]:g}–{cmp_sim.window[1]:g} s by least squares at the
target frequencies. Wall time {summary['wall_s']:.0f} s.</p>
<h2>Model (Tables 1–2) and geometry (Figure 4)</h2>
{_table(["quantity", "value"], model_rows)}
{_img(images, "geometry", "Geometry: isometric and top views with joint numbers")}
<h2>Normal modes (Table 3, eq. 74, Figure 7)</h2>
{_table(["", *[f"f{j + 1} ({n})" for j, n in enumerate(ours.mode_names)]], t3)}
<p>Mode shapes, columns = modes, largest entry 1 (microvib | paper eq. 74):</p>
{_table(["", *[f"φ{j + 1}" for j in range(6)], *[f"paper φ{j + 1}" for j in range(6)]], shapes, "{:.3f}")}
{_img(images, "mode_shapes", "The six mode shapes: deformed platform and legs over the nominal")}
<h2>Target (Table 4)</h2>
<p>Amplitudes; phases: Fy lags Fx and My lags Mx by 90° (rotating imbalance), the others 0.</p>
{_table(["f [Hz]", *[f"{c} [{u}]" for c, u in zip(CHANNELS, UNITS)]], t4)}
{_img(images, "time_domain", "Figure 10: the six channels in the time domain (target, microvib simulation, MuJoCo engine)")}
{_img(images, "frequency_domain", "Figure 11: the six channels in the frequency domain")}
<h2>Table 5: difference between target and achieved amplitude [%]</h2>
<p>Paper: ADAMS co-simulation as printed. Paper's method re-run: eqs. 61–72 as printed (linear Θ, double time
integration from rest, abrupt start) in our nonlinear simulation; its error comes from the drift of the double
integral. Exact: microvib's exact plan in our simulation and in the MuJoCo engine. Phase errors in degrees.</p>
{_table(["f [Hz]", "channel", "paper printed", "paper's method re-run", "exact, microvib", "exact, MuJoCo", "phase, microvib [°]", "phase, MuJoCo [°]"], t5_rows, "{:.3g}")}
<p>Cross-axis leakage (amplitude where the target is zero, % of the largest target at that frequency):</p>
{_table(["run", "max leakage [%]"], leak, "{:.3g}")}
<h2>Drive: leg forces and strokes</h2>
{_table(["leg", "peak force [N]", "peak stroke [µm]", "peak velocity [mm/s]"], legs)}
{_img(images, "legs", "The six leg force and stroke signals")}
</body></html>
"""
