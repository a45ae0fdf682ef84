"""Studies at scale (python docs/validation/studies.py OUT): a study of machines drawn from the example
tolerances, open loop with Table 4, run here without Dask (a serial loop, one thread), on one worker and on
two; the tables compared byte for byte; a worker killed midway; a small campaign study; the example rig's
envelope and Table 4's margin. Writes OUT/studies.md and OUT/study_*.png.

MICROVIB_DOCS_STUDY=full: 200 machines open loop and 8 campaigns; otherwise 24 and 2 (the docs build's).
"""

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from importlib.resources import files
from pathlib import Path

import numpy as np

DATA = files("microvib") / "data"
TOL = str(DATA / "example_tolerances.toml")
FULL = os.environ.get("MICROVIB_DOCS_STUDY") == "full"
MACHINES, CAMPAIGNS = (200, 8) if FULL else (24, 2)

SERIAL = """
import sys, time
from microvib.study import run
t = run(sys.argv[1], tolerances=sys.argv[2], samples=int(sys.argv[3]), workers=0, progress=lambda d, n: None)
print(t.attrs["wall_s"])
"""


def serial_loop(folder, n) -> float:
    """The study as a plain loop in one single-threaded process: its evaluation time [s]."""
    from microvib.study.runner import WORKER_ENV
    env = {**os.environ, **WORKER_ENV}
    out = subprocess.run([sys.executable, "-c", SERIAL, str(folder), TOL, str(n)], env=env, check=True,
                         capture_output=True, text=True)
    return float(out.stdout.strip().splitlines()[-1])


def serial_pair(folder, n) -> float:
    """Two plain serial loops side by side, half the machines each: the wall [s] of the two cores sharing
    the chip (memory, cache, clock) with no Dask at all, the ceiling for any two workers."""
    from microvib.study.runner import WORKER_ENV
    env = {**os.environ, **WORKER_ENV}
    procs = [subprocess.Popen([sys.executable, "-c", SERIAL, str(folder / f"half{k}"), TOL, str(n // 2)], env=env,
                              stdout=subprocess.PIPE, text=True) for k in range(2)]
    walls = []
    for p in procs:
        stdout = p.communicate()[0]
        if p.returncode:
            raise RuntimeError(f"the serial loop exited with {p.returncode}")
        walls.append(float(stdout.strip().splitlines()[-1]))
    return max(walls)


def killed_run(folder, n):
    """The study on two workers with one of them killed (SIGKILL) once the first machine is back."""
    from distributed import Client, LocalCluster

    from microvib.study import run
    from microvib.study.runner import LOCAL_CLUSTER
    with LocalCluster(n_workers=2, **LOCAL_CLUSTER) as cluster, \
            Client(cluster) as client:
        pids = list(client.run(os.getpid).values())
        killed = []

        def kill(done, total):
            if done == 1 and not killed:
                os.kill(pids[0], signal.SIGKILL)
                killed.append(done)
        table = run(folder, tolerances=TOL, samples=n, scheduler=cluster.scheduler_address, progress=kill)
    return table, bool(killed)


def main(out: Path):
    from microvib.study import run
    from microvib.study.summary import distribution, numeric, tolerance_ranking
    out.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix="microvib-study-"))
    lines = []
    try:
        serial = serial_loop(work / "serial", MACHINES)
        pair = serial_pair(work / "pair", MACHINES)
        one = run(work / "one", tolerances=TOL, samples=MACHINES, workers=1, progress=lambda d, n: None)
        two = run(work / "two", tolerances=TOL, samples=MACHINES, workers=2, progress=lambda d, n: None,
                  budgets=["max_difference_pct<=8"])
        same = all((work / name / "results.csv").read_bytes() == (work / "serial" / "results.csv").read_bytes()
                   for name in ("one", "two"))
        killed_table, killed = killed_run(work / "killed", MACHINES)
        killed_same = (work / "killed" / "results.csv").read_bytes() == (work / "two" / "results.csv").read_bytes()
        t1, t2 = one.attrs["wall_s"], two.attrs["wall_s"]
        per_serial, per_one, per_two = serial / MACHINES, t1 / MACHINES, 2 * t2 / MACHINES
        lines += [f"## {MACHINES} machines from the example tolerances, open loop with Table 4", "",
                  "| run | wall [s] | worker-seconds per machine | against the serial loop |", "|---|---|---|---|",
                  f"| serial loop, one thread, no Dask | {serial:.1f} | {per_serial:.3f} | 1 |",
                  f"| two serial loops side by side, {MACHINES // 2} machines each, no Dask | {pair:.1f} | "
                  f"{2 * pair / MACHINES:.3f} | {2 * pair / MACHINES / per_serial:.3f} |",
                  f"| Dask, 1 worker | {t1:.1f} | {per_one:.3f} | {per_one / per_serial:.3f} |",
                  f"| Dask, 2 workers | {t2:.1f} | {per_two:.3f} | {per_two / per_serial:.3f} |", "",
                  f"Speedup of 2 workers over 1: **{t1 / t2:.2f}x** (the walls include starting the cluster); "
                  f"two serial loops side by side against one: {serial / pair:.2f}x, the two cores sharing the "
                  f"chip, and 2 workers against them: {pair / t2:.3f}. "
                  f"The three tables are {'byte for byte the same' if same else 'NOT the same'}. With one of "
                  f"the two workers killed (SIGKILL) once the first machine was back: "
                  f"{len(killed_table)} of {MACHINES} machines in the table, "
                  f"{'the same bytes as the undisturbed run' if killed_same else 'NOT the same as the undisturbed run'}"
                  f"{'' if killed else ' (the kill did not happen)'}.", "",
                  f"At {per_two:.3f} worker-seconds a machine, a core evaluates **{3600 / per_two:.0f} machines "
                  "an hour** open loop.", ""]
        rows = ["| figure | P50 | P95 | P99 | drives it most (Spearman's rho of the deviation's size) |",
                "|---|---|---|---|---|"]
        drawn = [c for c in two.columns if c.endswith(("_rel", "_rms", "_m", "_per_m"))]
        for name in ("max_difference_pct", "max_phase_error_deg", "max_leakage_pct", "max_vector_error_pct"):
            d = distribution(numeric(two, name))
            rank = tolerance_ranking(two, drawn, name)
            top = ", ".join(f"{n} ({rho:+.2f})" for n, rho, _ in rank[:2])
            rows.append(f"| {name} | {d['p50']:.4g} | {d['p95']:.4g} | {d['p99']:.4g} | {top} |")
        within = int(np.sum(numeric(two, "max_difference_pct") <= 8))
        lines += rows + ["", f"Within a budget of 8 % amplitude error: {within} of {MACHINES}.", ""]
        shutil.copy(work / "two" / "report.html", out / "study_report.html")
        from microvib.report.plots import png_bytes
        from microvib.report.study_plots import distribution_figure
        (out / "study_open_loop.png").write_bytes(png_bytes(distribution_figure(numeric(two, "max_difference_pct"),
                                                                                 "max_difference_pct")))
        # a smaller campaign study
        started = time.perf_counter()
        camp = run(work / "campaign", tolerances=TOL, samples=CAMPAIGNS, evaluate_as="campaign", workers=2,
                   progress=lambda d, n: None)
        wall = time.perf_counter() - started
        plays = numeric(camp, "plays")
        per_campaign = 2 * camp.attrs["wall_s"] / CAMPAIGNS
        counts = {int(k): int(np.sum(plays == k)) for k in np.unique(plays[np.isfinite(plays)])}
        lines += [f"## {CAMPAIGNS} campaigns on machines from the same tolerances (Table 4, 0.1 % / 0.1 deg)", "",
                  "plays to stop: " + ", ".join(f"{k} plays: {v} machines" for k, v in counts.items())
                  + f"; converged: {int(np.nansum(numeric(camp, 'converged')))} of {CAMPAIGNS}; final amplitude "
                  f"error P50 {np.nanmedian(numeric(camp, 'max_difference_pct')):.3g} %, largest "
                  f"{np.nanmax(numeric(camp, 'max_difference_pct')):.3g} %.", "",
                  f"{per_campaign:.0f} worker-seconds a campaign ({wall:.0f} s wall on 2 workers): "
                  f"{3600 / per_campaign:.0f} campaigns per core-hour, so a 10 000-machine campaign study costs "
                  f"about {10000 * per_campaign / 3600:.0f} core-hours (on 100 cores, about "
                  f"{10000 * per_campaign / 3600 / 100:.1f} hours).", ""]
        (out / "studies.json").write_text(json.dumps({
            "machines": MACHINES, "serial_s": serial, "serial_pair_s": pair, "one_worker_s": t1, "two_workers_s": t2,
            "identical": same, "killed_identical": killed_same, "campaign_plays": counts,
            "campaign_worker_s": per_campaign}, indent=2))
    finally:
        shutil.rmtree(work, ignore_errors=True)
    (out / "studies.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "."))
