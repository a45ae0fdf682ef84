"""``microvib bench``: measured speed figures (printed, never asserted).

Ratios are measured in the same run so that machine noise cancels. Every
figure is a best of a few repeats where the run is short.
"""

from __future__ import annotations

import dataclasses
import multiprocessing
import queue as queue_module
import resource
import tempfile
import time
from pathlib import Path

import numpy as np

from .files.model_file import load_model

from .files.wheel_file import default_wheel_path, load_wheel
from .files import write_planned_drive
from .mechanics.dynamics import inverse_dynamics_and_wrench, mount_wrench, newton_euler
from .errors import EngineMissing
from .files import default_target
from .mechanics.kinematics import twist_from_pose_rates
from .planning import CHUNK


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
    """Samples per second of the exact inverse dynamics plus base wrench (compiled, all cores)."""
    _, q, tw, twr = _trajectory(n)
    inverse_dynamics_and_wrench(model, q[:10], tw[:10], twr[:10])       # compiled already: load it
    return n / _timed(lambda: inverse_dynamics_and_wrench(model, q, tw, twr), repeat=3 if n <= 100_000 else 2)


def numpy_rate(model, n=100_000) -> float:
    """Samples per second of the same equations vectorised in numpy (``newton_euler`` + ``mount_wrench``)."""
    _, q, tw, twr = _trajectory(n)

    def run():
        for s in range(0, n, 20_000):
            mount_wrench(model, newton_euler(model, q[s:s + 20_000], tw[s:s + 20_000], twr[s:s + 20_000]))
    return n / _timed(run, repeat=2)


def per_sample_rate(model, n=2000) -> float:
    """Samples per second of the numpy path called one sample at a time (the per-sample reference)."""
    _, q, tw, twr = _trajectory(n)

    def run():
        for k in range(n):
            mount_wrench(model, newton_euler(model, q[k], tw[k], twr[k]))
    return n / _timed(run)


def mujoco_inverse_rate(model, n=20_000) -> float:
    """Samples per second of MuJoCo's ``mj_inverse`` on the same trajectory, one call per sample."""
    from .machine.engine import _mujoco, build, engine_state
    mujoco = _mujoco()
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
    return n / _timed(run, repeat=3)


def plan_table4_seconds(loaded, suffix, duration=10.0, sample_rate=20_000.0, repeat=2):
    """Wall seconds from the Table 4 target to a drive and its sidecar, as ``microvib plan`` (best of ``repeat``)."""
    with tempfile.TemporaryDirectory() as tmp:
        return _timed(lambda: write_planned_drive(Path(tmp) / f"drive{suffix}", loaded, default_target(),
                                                  sample_rate=sample_rate, duration=duration,
                                                  ramp=min(0.1, duration / 4)), repeat=repeat)


def peak_rss_mib() -> float:
    """Peak resident memory of this process. [MiB]

    Linux's ``VmHWM`` belongs to the process image; ``ru_maxrss`` would also
    count the parent's memory at the fork that started this process.
    """
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return float(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


class _TimedPlayer:
    """A player that counts the wall time of its plays, so that a campaign's own computation is told apart."""

    def __init__(self, player):
        self.player, self.play_s, self.plays, self.played_s = player, 0.0, 0, 0.0

    def play(self, time_, drive):
        start = time.perf_counter()
        try:
            return self.player.play(time_, drive)
        finally:
            self.play_s += time.perf_counter() - start
            self.plays += 1
            self.played_s += float(time_[-1] - time_[0])


#: What :func:`campaign_seconds` measures.
CAMPAIGN_KEYS = ("campaign_table4_s", "campaign_table4_plays_s", "campaign_table4_compute_s", "campaign_table4_plays",
                 "campaign_table4_played_s", "campaign_table4_error_pct")


def campaign_seconds(rig_loaded, settings=None) -> dict:
    """A Table 4 campaign on the example rig (the built-in design told of the rig's chain), as ``campaign --rig``: the wall time
    of the whole loop, of its plays (the rig playing each drive) and of everything else (excitation, identification,
    calibration, planning, corrections, comparisons)."""
    from .loop.closed_loop import ClosedLoop
    from .loop.results import LoopSettings
    from .machine.rig_player import RigPlayer
    player = _TimedPlayer(RigPlayer(rig_loaded.rig))
    loop = ClosedLoop(rig_loaded.design(), player, default_target(), settings or LoopSettings(),
                      progress=lambda message: None)
    start = time.perf_counter()
    result = loop.run()
    wall = time.perf_counter() - start
    return dict(zip(CAMPAIGN_KEYS, (wall, player.play_s, wall - player.play_s, player.plays, player.played_s,
                                    None if result.best is None else float(result.best.error))))


#: The long runs are planned as a user should plan them: with a washout (README, "Long runs").
LONG_RUN_WASHOUT = 5.0


def _long_run_worker(minutes, suffix, queue):
    loaded = load_model()
    wheel = load_wheel(default_wheel_path(), loaded.simulator.mount_point)
    from .disturbance.wheel import RPM, SpeedProfile
    duration = 60.0 * minutes
    wheel = dataclasses.replace(wheel, speed=SpeedProfile(0.0, 3000 * RPM, duration))
    washout = LONG_RUN_WASHOUT if duration > 4 * LONG_RUN_WASHOUT else None
    start = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        meta = write_planned_drive(Path(tmp) / f"drive{suffix}", loaded, wheel, sample_rate=10_000.0,
                                   duration=duration, ramp=min(1.0, duration / 4), washout=washout)
    wall = time.perf_counter() - start
    diagnostics = meta["diagnostics"]
    queue.put({"minutes": minutes, "format": suffix, "samples": meta["samples"], "wall_s": wall,
               "s_per_simulated_s": wall / duration,
               "peak_rss_mib": peak_rss_mib(),
               "final_pose_relative": diagnostics["final_pose_relative"],
               "washout_s": washout, "peak_pose": diagnostics["peak_pose"],
               "correction_passes": diagnostics["correction_passes"]})


def long_run(minutes, suffix=".npy") -> dict:
    """Plan a wheel run-up 0 -> 3000 rpm at 10 kHz to a file in a fresh process; wall time and peak memory."""
    ctx = multiprocessing.get_context("spawn")
    queue = ctx.Queue()
    proc = ctx.Process(target=_long_run_worker, args=(minutes, suffix, queue))
    proc.start()
    while True:            # a worker that dies would leave queue.get() waiting for ever
        try:
            result = queue.get(timeout=1.0)
            break
        except queue_module.Empty:
            if not proc.is_alive():
                raise RuntimeError(f"the long-run benchmark process died (exit status {proc.exitcode})") from None
    proc.join()
    return result


def run_benchmarks(progress=print, long_minutes=(1.0, 10.0), scale: float = 1.0) -> dict:
    """All benchmark figures of ``microvib bench``.

    ``scale`` multiplies every size and duration (``--quick`` uses 0.01, a
    smoke test of the benchmark itself whose figures mean little).
    """
    loaded = load_model()
    model = loaded.simulator
    sized = lambda n: max(100, int(n * scale))   # noqa: E731
    out = {"scale": scale, "chunk_samples": CHUNK}
    progress("inverse dynamics + base wrench ...")
    sizes = [sized(n) for n in (10_000, 100_000, 1_000_000)]
    rates = {n: inverse_dynamics_rate(model, n) for n in sizes}
    out["inverse_dynamics_samples_per_s_by_n"] = {str(k): v for k, v in rates.items()}
    out["inverse_dynamics_samples_per_s"] = top = rates[sizes[-1]]
    out["numpy_vectorised_samples_per_s"] = numpy_rate(model, sized(100_000))
    out["vs_numpy_vectorised_ratio"] = top / out["numpy_vectorised_samples_per_s"]
    out["per_sample_samples_per_s"] = per_sample_rate(model, sized(2000))
    out["vs_reference_ratio"] = top / out["per_sample_samples_per_s"]
    try:
        progress("MuJoCo mj_inverse ...")
        mj = mujoco_inverse_rate(model, sized(20_000))
        out["mujoco_inverse_samples_per_s"] = mj
        out["vs_mujoco_ratio"] = top / mj
    except EngineMissing:
        out["mujoco_inverse_samples_per_s"] = out["vs_mujoco_ratio"] = None
    progress("planning Table 4, 10 s at 20 kHz, to CSV and to .npy ...")
    out["plan_table4_10s_20khz_s"] = plan_table4_seconds(loaded, ".csv", duration=10.0 * scale)
    out["plan_table4_10s_20khz_npy_s"] = plan_table4_seconds(loaded, ".npy", duration=10.0 * scale)
    from .planning import plan_exact
    try:
        from .machine.engine import run_drive
        progress("engine verification (1 s of Table 4) ...")
        plan = plan_exact(model, default_target(), sample_rate=20_000.0, duration=max(1.0 * scale, 0.05), ramp=0.01)
        run = run_drive(model, plan.time, plan.leg_forces, samples_per_step=2)
        out["verify_realtime_factor"] = run.realtime_factor
    except EngineMissing:
        out["verify_realtime_factor"] = None
    progress("own simulation, Table 4 at 20 kHz: fixed-step and reference integrators ...")
    from .mechanics.simulation import DriveSignal, simulate
    short = plan_exact(model, default_target(), sample_rate=20_000.0, duration=max(2.0 * scale, 0.05), ramp=0.01)
    drive = DriveSignal(short.time, short.leg_forces)
    simulate(model, drive, short.time[:100])                                   # compiled already: load it
    fixed = _timed(lambda: simulate(model, drive, short.time), repeat=3)
    ref_time = short.time[: max(100, short.time.size // 10)]                    # a tenth is enough to time it
    reference = _timed(lambda: simulate(model, drive, ref_time, integrator="reference"))
    out["simulate_realtime_factor"] = short.duration / fixed
    out["simulate_reference_realtime_factor"] = (ref_time[-1] - ref_time[0]) / reference
    out["simulate_s_per_simulated_s"] = fixed / short.duration
    run_fixed = simulate(model, drive, ref_time)
    run_ref = simulate(model, drive, ref_time, integrator="reference")
    out["simulate_wrench_error_vs_reference"] = float(np.abs(run_fixed.wrench - run_ref.wrench).max()
                                                      / np.abs(run_ref.wrench).max())
    progress("virtual rig: the example rig (plate, sensor dynamics, noise) on the same drive ...")
    from importlib import resources

    from .files.rig_file import load_rig
    with resources.as_file(resources.files("microvib.data").joinpath("example_rig.toml")) as rig_path:
        rig = load_rig(rig_path).rig
    import dataclasses
    nonlinear, linear, second = (dataclasses.replace(rig, fidelity=f) for f in ("nonlinear", "linear", "second-order"))
    for r in (nonlinear, linear, second):
        r.run(short.time[:200], short.leg_forces[:200])                        # compiled already: load it
    out["rig_realtime_factor"] = short.duration / _timed(lambda: nonlinear.run(short.time, short.leg_forces))
    out["rig_linear_realtime_factor"] = short.duration / _timed(lambda: linear.run(short.time, short.leg_forces),
                                                                repeat=3)
    out["rig_second_order_realtime_factor"] = short.duration / _timed(
        lambda: second.run(short.time, short.leg_forces), repeat=3)
    a = nonlinear.run(short.time, short.leg_forces).measured
    off = lambda b: float(np.sqrt(np.mean((a - b) ** 2)) / np.sqrt(np.mean(a**2)))       # noqa: E731
    fast = linear.run(short.time, short.leg_forces)
    out["rig_linear_difference"], out["rig_linear_estimate"] = off(fast.measured), fast.linearisation_error
    out["rig_second_order_difference"] = off(second.run(short.time, short.leg_forces).measured)
    out["rig_oversampling"] = rig.oversampling
    progress("virtual rig: a run-up through the suspension modes (8 s at 10 kHz) at each fidelity ...")
    out.update(_run_up_fidelities(model, rig, max(8.0 * scale, 0.5)))
    if scale == 1.0:            # a quick run leaves it out: a campaign cannot be scaled down to a smoke test
        progress("a Table 4 campaign on the example rig: its plays and its own computation ...")
        with resources.as_file(resources.files("microvib.data").joinpath("example_rig.toml")) as rig_path:
            out.update(campaign_seconds(load_rig(rig_path)))
    else:
        out.update(dict.fromkeys(CAMPAIGN_KEYS))
    runs = []
    for minutes in long_minutes:
        minutes = minutes * scale
        progress(f"wheel run-up, {minutes:g} min at 10 kHz, planned and written in chunks ...")
        runs.append(long_run(minutes))
    out["long_runs"] = runs
    last = runs[-1] if runs else {}
    out["long_run_peak_rss_mib"] = last.get("peak_rss_mib")
    out["long_run_s_per_simulated_s"] = last.get("s_per_simulated_s")
    out["long_run_minutes"] = last.get("minutes")
    return out


def _rms_difference(measured, reference) -> float:
    """The largest channel's RMS difference over the largest RMS of its kind (forces, moments)."""
    rms = np.sqrt(np.mean(reference**2, axis=0))
    of_kind = np.r_[[rms[:3].max()] * 3, [rms[3:].max()] * 3]
    return float(np.max(np.sqrt(np.mean((measured - reference) ** 2, axis=0)) / of_kind))


def _run_up_fidelities(model, rig, duration: float) -> dict:
    """The example rig playing the design's exact plan of the shipped run-up through the suspension modes at each
    fidelity: real-time factors and each fast path's difference from the nonlinear rig."""
    from importlib import resources

    from .files.targets import read_target
    from .planning import plan_exact
    target = read_target(resources.files("microvib.data").joinpath("run_up_through_modes.toml"), model.mount_point)
    plan = plan_exact(model, target, sample_rate=10_000.0, duration=duration, ramp=0.1)
    t, f = plan.trajectory.time, plan.trajectory.leg_forces
    factors, measured = {}, {}
    for kind in ("nonlinear", "linear", "second-order"):
        played = dataclasses.replace(rig, fidelity=kind)
        played.run(t[:200], f[:200])                    # its discretisation made: the play alone is timed
        factors[kind] = duration / _timed(lambda: played.run(t, f), repeat=1 if kind == "nonlinear" else 3)
        measured[kind] = played.run(t, f).measured
    return {"rig_run_up_s": duration, "rig_run_up_realtime_factor": factors,
            "rig_run_up_difference": {kind: _rms_difference(measured[kind], measured["nonlinear"])
                                      for kind in ("linear", "second-order")}}


def format_benchmarks(r: dict) -> str:
    lines = [] if r.get("scale", 1.0) == 1.0 else [
        f"QUICK RUN: every size and duration x {r['scale']:g}; these figures are not the benchmark"]
    lines.append("exact inverse dynamics + base wrench (compiled, all cores):")
    quick = r.get("scale", 1.0) != 1.0

    def verdict(ok):
        return "not judged in a quick run" if quick else ("met" if ok else "MISSED")
    for n, v in r["inverse_dynamics_samples_per_s_by_n"].items():
        lines.append(f"  {int(n):>9,d} samples: {v:12,.0f} samples/s")
    lines.append(f"  goal >= 1,000,000 samples/s: {verdict(r['inverse_dynamics_samples_per_s'] >= 1e6)}")
    lines.append(f"  numpy vectorised path: {r['numpy_vectorised_samples_per_s']:,.0f} samples/s "
                 f"-> {r['vs_numpy_vectorised_ratio']:.1f}x")
    lines.append(f"  per-sample reference (numpy path, one sample per call): {r['per_sample_samples_per_s']:,.0f} "
                 f"samples/s -> {r['vs_reference_ratio']:,.0f}x")
    if r.get("vs_mujoco_ratio"):
        lines.append(f"  MuJoCo mj_inverse, one call per sample: {r['mujoco_inverse_samples_per_s']:,.0f} samples/s "
                     f"-> {r['vs_mujoco_ratio']:.1f}x (goal >= 20x: "
                     f"{verdict(r['vs_mujoco_ratio'] >= 20)})")
    t_csv, t_npy = r["plan_table4_10s_20khz_s"], r["plan_table4_10s_20khz_npy_s"]
    lines.append(f"plan Table 4, 10 s at 20 kHz, target to written drive: CSV {t_csv:.2f} s, .npy {t_npy:.2f} s "
                 f"(goal < 1 s: CSV {verdict(t_csv < 1)}, .npy {verdict(t_npy < 1)})")
    if r.get("verify_realtime_factor"):
        rtf = r["verify_realtime_factor"]
        lines.append(f"engine verification real-time factor: {rtf:.2f} (goal >= 1: {verdict(rtf >= 1)})")
    rtf = r["simulate_realtime_factor"]
    lines.append(f"own simulation, fixed-step RK4: real-time factor {rtf:.1f} (goal >= 10: {verdict(rtf >= 10)}; "
                 f"moonshot 30), {rtf / r['simulate_reference_realtime_factor']:.0f}x the reference DOP853 "
                 f"(real-time factor {r['simulate_reference_realtime_factor']:.2f}); wrench within "
                 f"{r['simulate_wrench_error_vs_reference']:.1e} of the reference's peak")
    lines.append(f"virtual rig (example rig: plate, sensor resonance, noise; simulated at {r['rig_oversampling']}x "
                 f"the drive rate): real-time factor {r['rig_realtime_factor']:.1f}")
    rtf = r["rig_linear_realtime_factor"]
    lines.append(f"virtual rig, linear fast path (machine and chain exact at the drive rate): real-time factor "
                 f"{rtf:.1f} (goal >= 50: {verdict(rtf >= 50)}; moonshot 200), {rtf / r['rig_realtime_factor']:.0f}x "
                 f"the nonlinear rig; measured wrench within {r['rig_linear_difference']:.1e} RMS of it (its "
                 f"estimate {r['rig_linear_estimate']:.1e}: this drive's 10 ms ramps move the platform far more than "
                 f"a 0.1 s ramp's)")
    lines.append(f"virtual rig, second-order fast path: real-time factor {r['rig_second_order_realtime_factor']:.1f}, "
                 f"within {r['rig_second_order_difference']:.1e} RMS of the nonlinear rig")
    rtf, off = r["rig_run_up_realtime_factor"], r["rig_run_up_difference"]
    lines.append(f"virtual rig, a run-up through the suspension modes ({r['rig_run_up_s']:g} s at 10 kHz): real-time "
                 f"factor {rtf['nonlinear']:.1f} nonlinear, {rtf['linear']:.0f} linear, {rtf['second-order']:.0f} "
                 f"second-order; off the nonlinear rig by {off['linear']:.1e} RMS linear (goal <= 1e-3: "
                 f"{verdict(off['linear'] <= 1e-3)}), {off['second-order']:.1e} second-order "
                 f"({verdict(off['second-order'] <= 1e-3)})")
    compute = r["campaign_table4_compute_s"]
    if compute is None:
        lines.append("campaign, Table 4 on the example rig: not run in a quick run")
    else:
        lines.append(f"campaign, Table 4 on the example rig: {r['campaign_table4_s']:.1f} s, of which "
                     f"{r['campaign_table4_plays_s']:.1f} s in its {r['campaign_table4_plays']} plays "
                     f"({r['campaign_table4_played_s']:.1f} s played) and {compute:.1f} s its own computation "
                     f"(goal < 10 s: {verdict(compute < 10)}); best play {r['campaign_table4_error_pct']:.3g} %")
    for run in r["long_runs"]:
        lines.append(f"wheel run-up {run['minutes']:g} min at 10 kHz to {run['format']}, washout {run['washout_s']} s: "
                     f"{run['wall_s']:.1f} s, "
                     f"{run['s_per_simulated_s']:.4f} s per simulated s, peak RSS {run['peak_rss_mib']:.0f} MiB")
    rss = r["long_run_peak_rss_mib"]
    if rss is not None:
        lines.append(f"  goal < 1024 MiB: {verdict(rss < 1024)}")
    return "\n".join(lines)
