"""Campaigns interrupted at random moments: nothing printed is lost, and the resumed run reuses it.

Measured by hand (about 20 s a trial). Each trial runs a short tone campaign on the example rig in a
subprocess (``microvib campaign --sample-rate 5000 --excitation-duration 1.5 --iterations 3 --duration 0.3``),
sends it SIGINT or SIGTERM (alternately) at a time drawn uniformly from ``--window`` seconds after its start
(seeded by the trial's number), or, with ``--from-play``, that many seconds after ``play 1`` is printed (so
that the signal lands among the plays), then checks:

* **lost**: a play whose result line was printed (``play K (...)`` and its ``amplitude ...`` line), or the
  excitation where ``calibrate`` was printed, whose drive and measurement are not both in the folder;
* **reused**: the same command run again to its end says, for each of those, that its measurement is the
  folder's from before (not played again), and ends with the same ``summary.json`` plays and stop as a run
  that was never interrupted.

Usage::

    python docs/by-hand/interrupt_trials.py OUT [--trials 20] [--window 1 14] [--from-play]
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

QUICK = ["--sample-rate", "5000", "--excitation-duration", "1.5", "--iterations", "3", "--duration", "0.3"]


def _command(out: Path) -> list[str]:
    return [sys.executable, "-c", "from microvib.cli import main; main()", "campaign", "--out", str(out), *QUICK]


def _printed(lines: list[str]) -> tuple[bool, set[int]]:
    """Whether the excitation's measurement was told (calibrate begun), and the plays whose result was told."""
    excitation = any(line.startswith("calibrate the design") for line in lines)
    plays, current = set(), None
    for line in lines:
        m = re.match(r"play (\d+) \(", line)
        if m:
            current = int(m.group(1))
        elif current is not None and line.strip().startswith(("amplitude ", "RMS error ")):
            plays.add(current)
    return excitation, plays


def trial(k: int, out: Path, window: tuple[float, float], reference: dict, from_play: bool = False) -> dict:
    rng = np.random.default_rng(k)
    sig = signal.SIGINT if k % 2 == 0 else signal.SIGTERM
    at = float(rng.uniform(*window))
    folder = out / f"trial_{k}"
    shutil.rmtree(folder, ignore_errors=True)
    proc = subprocess.Popen(_command(folder), stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(proc.stderr), daemon=True)
    reader.start()
    if from_play:                   # the time counts from when the first play is announced
        started = time.perf_counter()
        while proc.poll() is None and not any(line.startswith("play 1 (") for line in list(lines)):
            if time.perf_counter() - started > 120:
                break
            time.sleep(0.01)
    time.sleep(at)
    if proc.poll() is None:
        proc.send_signal(sig)
    proc.wait(timeout=120)
    reader.join(timeout=10)
    excitation, plays = _printed(lines)
    lost = []
    if excitation and not (folder / "excitation_measured.csv").is_file():
        lost.append("excitation")
    lost += [f"play {p}" for p in sorted(plays)
             if not ((folder / f"drive_{p}.csv").is_file() and (folder / f"measured_{p}.csv").is_file())]
    marker = folder / "campaign.json"
    # finished: it ended by itself, or the signal came after it had written everything (its state done) and
    # stopped the interpreter on its way out (exit -2 or -15)
    finished = proc.returncode in (0, 3) or (marker.is_file() and json.loads(marker.read_text()).get("state") == "done")
    resumed = subprocess.run(_command(folder), capture_output=True, text=True, timeout=300)
    reused = re.findall(r"the folder's from before \((\S+?)\)", resumed.stderr)
    wanted = (["excitation_measured.csv"] if excitation else []) + [f"measured_{p}.csv" for p in sorted(plays)]
    same = None
    if (folder / "summary.json").is_file():
        summary = json.loads((folder / "summary.json").read_text())
        same = (summary["stopped"] == reference["stopped"]
                and [p["max_vector_error_pct"] for p in summary["plays"]]
                == [p["max_vector_error_pct"] for p in reference["plays"]])
    return {"trial": k, "signal": sig.name, "at_s": round(at, 2), "exit": proc.returncode,
            "finished_first": finished, "excitation_told": excitation, "plays_told": sorted(plays), "lost": lost,
            "reused": reused, "reused_all_told": finished or set(wanted) <= set(reused),
            "resumed_exit": resumed.returncode, "same_as_uninterrupted": same}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path)
    parser.add_argument("--trials", type=int, default=20)
    parser.add_argument("--window", type=float, nargs=2, default=(1.0, 14.0))
    parser.add_argument("--from-play", action="store_true",
                        help="count the window from when 'play 1' is printed, not from the start")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    ref = args.out / "uninterrupted"
    shutil.rmtree(ref, ignore_errors=True)
    started = time.perf_counter()
    subprocess.run(_command(ref), capture_output=True, text=True, timeout=300)
    print(f"uninterrupted run: {time.perf_counter() - started:.1f} s")
    reference = json.loads((ref / "summary.json").read_text())
    rows = [trial(k, args.out, tuple(args.window), reference, args.from_play) for k in range(args.trials)]
    print("| trial | signal | at [s] | exit | excitation told | plays told | lost | reused on resume | "
          "same as uninterrupted |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['trial']} | {r['signal']} | {r['at_s']} | {r['exit']} | {r['excitation_told']} | "
              f"{r['plays_told'] or '-'} | {', '.join(r['lost']) or 'none'} | "
              f"{'finished before the signal' if r['finished_first'] else ', '.join(r['reused']) or '-'} | "
              f"{r['same_as_uninterrupted']} |")
    lost = sum(len(r["lost"]) for r in rows)
    print(f"\n{len(rows)} trials: {lost} lost, {sum(not r['reused_all_told'] for r in rows)} resumed runs that played "
          f"again what was told, {sum(r['same_as_uninterrupted'] is False for r in rows)} that ended otherwise")
    (args.out / "trials.json").write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
