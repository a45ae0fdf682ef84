"""``microvib bench``: measured speed figures (printed, never asserted).

Ratios are measured in the same run so that machine noise cancels.
"""

from __future__ import annotations

import multiprocessing
import resource
import tempfile
import time
from pathlib import Path

import numpy as np

from .config import default_wheel_path, load_model, load_wheel
from .dynamics import inverse_dynamics_and_wrench
from .io_csv import LEG_COLUMNS, default_target, write_columns
from .kinematics import twist_from_pose_rates
from .planning import CHUNK, plan_exact


def _trajectory(n, seed=0):
    """A smooth micro-vibration trajectory of n samples at 20 kHz: pose, twist, twist rate."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / 20_000.0
    amp = rng.uniform(0.5, 1.0, 6) * np.array([1e-5, 1e-5, 1e-5, 1e-4, 1e-4, 1e-4])
    w = 2 * np.pi * rng.uniform(20, 300, 6)
    q, qd, qdd = amp * np.sin(w * t[:, None]), amp * w * np.cos(w * t[:, None]), -amp * w**2 * np.sin(w * t[:, None])
    tw, twr = twist_from_pose_rates(q, qd, qdd)
    return t, q, tw, twr


def _timed(fn, repeat=1):
    best = np.inf
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best


def inverse_dynamics_rate(model, n) -> float:
    """Samples per second of exact inverse dynamics plus base wrench, vectorised in chunks."""
    _, q, tw, twr = _trajectory(n)

    def run():
        for s in range(0, n, 100_000):
            inverse_dynamics_and_wrench(model, q[s:s + 100_000], tw[s:s + 100_000], twr[s:s + 100_000])
    return n / _timed(run, repeat=2 if n <= 100_000 else 1)


def per_sample_rate(model, n=2000) -> float:
    """Samples per second of the same functions called one sample at a time."""
    _, q, tw, twr = _trajectory(n)

    def run():
        for k in range(n):
            inverse_dynamics_and_wrench(model, q[k], tw[k], twr[k])
    return n / _timed(run)


def mujoco_inverse_rate(model, n=10_000) -> float:
    """Samples per second of MuJoCo's ``mj_inverse`` on the same trajectory, one call per sample."""
    import mujoco

    from .engine import build, engine_state
    t, q, _, _ = _trajectory(n)
    m, d = build(model)
    qpos = engine_state(model, q)
    qvel = np.zeros((n, m.nv))
    for k in range(1, n):
        mujoco.mj_differentiatePos(m, qvel[k], t[1] - t[0], qpos[k - 1], qpos[k])
    qacc = np.gradient(qvel, t, axis=0)

    def run():
        for k in range(n):
            d.qpos[:] = qpos[k]
            d.qvel[:] = qvel[k]
            d.qacc[:] = qacc[k]
            mujoco.mj_inverse(m, d)
    return n / _timed(run)


def plan_table4_seconds(model, duration=10.0, sample_rate=20_000.0):
    """Wall seconds from the Table 4 target to a written drive file; also returns the plan."""
    start = time.perf_counter()
    plan = plan_exact(model, default_target(), sample_rate=sample_rate, duration=duration, ramp=0.1)
    with tempfile.TemporaryDirectory() as tmp:
        write_columns(Path(tmp) / "drive.csv", LEG_COLUMNS, plan.time, plan.leg_forces)
    return time.perf_counter() - start, plan


def _long_run_worker(minutes, queue):
    model = load_model().simulator
    wheel = load_wheel(default_wheel_path(), model.mount_point)
    import dataclasses

    from .wheel import RPM, SpeedProfile
    duration = 60.0 * minutes
    wheel = dataclasses.replace(wheel, speed=SpeedProfile(0.0, 3000 * RPM, duration))
    start = time.perf_counter()
    plan = plan_exact(model, wheel, sample_rate=10_000.0, duration=duration, ramp=1.0)
    with tempfile.TemporaryDirectory() as tmp:
        write_columns(Path(tmp) / "drive.csv", LEG_COLUMNS, plan.time, plan.leg_forces)
    wall = time.perf_counter() - start
    queue.put({"minutes": minutes, "wall_s": wall, "s_per_simulated_s": wall / duration,
               "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024})


def long_run(minutes) -> dict:
    """Plan a wheel run-up 0 -> 3000 rpm at 10 kHz in a fresh process; wall time and peak memory."""
    ctx = multiprocessing.get_context("spawn")
    queue = ctx.Queue()
    proc = ctx.Process(target=_long_run_worker, args=(minutes, queue))
    proc.start()
    result = queue.get()
    proc.join()
    return result


def run_benchmarks(progress=print, long_minutes=(0.25, 1.0)) -> dict:
    """All benchmark figures of ``microvib bench``."""
    model = load_model().simulator
    out = {"chunk_samples": CHUNK}
    progress("inverse dynamics + base wrench ...")
    rates = {n: inverse_dynamics_rate(model, n) for n in (10_000, 100_000, 1_000_000)}
    out["inverse_dynamics_samples_per_s_by_n"] = {str(k): v for k, v in rates.items()}
    out["inverse_dynamics_samples_per_s"] = rates[1_000_000]
    per_sample = per_sample_rate(model)
    out["per_sample_samples_per_s"] = per_sample
    out["vs_reference_ratio"] = rates[1_000_000] / per_sample
    try:
        progress("MuJoCo mj_inverse ...")
        mj = mujoco_inverse_rate(model)
        out["mujoco_inverse_samples_per_s"] = mj
        out["vs_mujoco_ratio"] = rates[1_000_000] / mj
    except ImportError:
        out["mujoco_inverse_samples_per_s"] = out["vs_mujoco_ratio"] = None
    progress("planning Table 4, 10 s at 20 kHz ...")
    seconds, plan = plan_table4_seconds(model)
    out["plan_table4_10s_20khz_s"] = seconds
    try:
        from .engine import run_drive
        progress("engine verification (first second of that plan) ...")
        keep = plan.time <= 1.0
        run = run_drive(model, plan.time[keep], plan.leg_forces[keep], samples_per_step=2)
        out["verify_realtime_factor"] = run.realtime_factor
    except ImportError:
        out["verify_realtime_factor"] = None
    runs = []
    for minutes in long_minutes:
        progress(f"wheel run-up, {minutes:g} min at 10 kHz ...")
        runs.append(long_run(minutes))
    out["long_runs"] = runs
    out["long_run_peak_rss_mib"] = runs[-1]["peak_rss_mib"]
    out["long_run_s_per_simulated_s"] = runs[-1]["s_per_simulated_s"]
    out["long_run_minutes"] = runs[-1]["minutes"]
    return out


def format_benchmarks(r: dict) -> str:
    lines = ["exact inverse dynamics + base wrench (vectorised, chunks of 1e5 samples):"]
    for n, v in r["inverse_dynamics_samples_per_s_by_n"].items():
        lines.append(f"  {int(n):>9,d} samples: {v:12,.0f} samples/s")
    lines.append(f"  per-sample path: {r['per_sample_samples_per_s']:,.0f} samples/s "
                 f"-> vectorised/per-sample = {r['vs_reference_ratio']:.0f}x (goal: >= 1e6 samples/s)")
    if r.get("vs_mujoco_ratio"):
        lines.append(f"  MuJoCo mj_inverse per sample: {r['mujoco_inverse_samples_per_s']:,.0f} samples/s "
                     f"-> ratio {r['vs_mujoco_ratio']:.1f}x (goal: >= 20x)")
    lines.append(f"plan Table 4, 10 s at 20 kHz, to a written drive: {r['plan_table4_10s_20khz_s']:.1f} s (goal: < 1 s)")
    if r.get("verify_realtime_factor"):
        lines.append(f"engine verification real-time factor: {r['verify_realtime_factor']:.2f} (goal: >= 1)")
    for run in r["long_runs"]:
        lines.append(f"wheel run-up {run['minutes']:g} min at 10 kHz: {run['wall_s']:.1f} s, "
                     f"{run['s_per_simulated_s']:.3f} s per simulated s, peak RSS {run['peak_rss_mib']:.0f} MiB")
    return "\n".join(lines)
