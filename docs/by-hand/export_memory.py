"""Peak memory of ``microvib export`` on a long play: does it grow with the play's length?

Measured by hand (about fifteen minutes, 4 GB of disk). A play of ``--minutes`` at ``--rate`` (by default
10 minutes at 20 kHz: 12 million samples of a drive ``f1..f6`` and of the measured wrench ``Fx..Mz``, 1.3 GB
as ``.npy``) is made block by block (memory-mapped ``.npy`` files with their sidecars naming the columns) in
a folder laid out as a campaign's (``drive_1.npy``, ``measured_1.npy``), then the folder is exported by the
command line in a fresh process to each format (``play_1.nc`` or ``play_1.uff``, twelve channels), and the
same for a play a tenth as long. For each: the export's
wall time, its peak resident memory and its peak anonymous memory (what it holds itself, the
memory-mapped record's pages apart) over the record's size; then the
file read back by microvib's block reader and its largest difference from the record. Usage::

    python docs/by-hand/export_memory.py OUT [--minutes 10] [--rate 20000]
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

COLUMNS = ("Fx", "Fy", "Fz", "Mx", "My", "Mz")
DRIVE = ("f1", "f2", "f3", "f4", "f5", "f6")
BLOCK = 1 << 20


def make_record(path: Path, rows: int, rate: float, columns=COLUMNS, seed: int = 1) -> None:
    array = np.lib.format.open_memmap(path, mode="w+", dtype=float, shape=(rows, 7))
    rng = np.random.default_rng(seed)
    for s in range(0, rows, BLOCK):
        e = min(rows, s + BLOCK)
        t = np.arange(s, e) / rate
        array[s:e, 0] = t
        array[s:e, 1:] = np.sin(2 * np.pi * np.outer(t, [40, 120, 330, 600, 47, 95])) + 1e-3 * rng.normal(size=(e - s, 6))
    array.flush()
    del array
    path.with_suffix(".json").write_text(json.dumps({"columns": ["time", *columns]}))


def make_play(folder: Path, rows: int, rate: float) -> float:
    """A campaign-like folder holding one long play; its size [MB]."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "summary.json").write_text("{}")
    make_record(folder / "drive_1.npy", rows, rate, DRIVE, seed=2)
    make_record(folder / "measured_1.npy", rows, rate)
    return sum((folder / n).stat().st_size for n in ("drive_1.npy", "measured_1.npy")) / 1e6


CHILD = ("import atexit, sys, threading, time\n"
         "from microvib.bench import peak_rss_mib\n"
         "peak = [0.0]\n"
         "def anon():\n"
         "    for line in open('/proc/self/status'):\n"
         "        if line.startswith('RssAnon:'):\n"
         "            return float(line.split()[1]) / 1024\n"
         "    return 0.0\n"
         "def watch():\n"
         "    while True:\n"
         "        peak[0] = max(peak[0], anon())\n"
         "        time.sleep(0.02)\n"
         "threading.Thread(target=watch, daemon=True).start()\n"
         "atexit.register(lambda: print(f'PEAK_RSS_MIB {peak_rss_mib()} {max(peak[0], anon())}', file=sys.stderr))\n"
         "from microvib.cli import main\n"
         "sys.argv = ['microvib', *sys.argv[1:]]\n"
         "main()\n")


def child_export(source: Path, fmt: str, out: Path) -> tuple[float, float, float]:
    """Wall time [s], peak resident memory [MiB] (its own ``VmHWM``, which counts the pages of the
    memory-mapped record it has read) and peak anonymous memory [MiB] (``RssAnon`` sampled every 20 ms: what
    the process itself holds) of one export in a fresh process."""
    start = time.perf_counter()
    r = subprocess.run([sys.executable, "-c", CHILD, "export", str(source), "--format", fmt, "--out", str(out)],
                       capture_output=True, text=True)
    wall = time.perf_counter() - start
    if r.returncode:
        raise SystemExit(r.stderr)
    line = next(line for line in r.stderr.splitlines() if line.startswith("PEAK_RSS_MIB"))
    return wall, float(line.split()[1]), float(line.split()[2])


def largest_difference(folder: Path, exported: Path) -> float:
    """The largest difference of every channel and of the time, read back by microvib's block reader."""
    from microvib.files.series import SeriesReader
    worst = 0.0
    for name, columns in (("measured_1.npy", COLUMNS), ("drive_1.npy", DRIVE)):
        original = np.load(folder / name, mmap_mode="r")
        row = 0
        for t, v in SeriesReader(exported, columns).blocks(BLOCK):
            worst = max(worst, float(np.max(np.abs(v - original[row:row + t.size, 1:]))),
                        float(np.max(np.abs(t - original[row:row + t.size, 0]))))
            row += t.size
    return worst


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path)
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--rate", type=float, default=20_000.0)
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    rows_long = int(round(args.minutes * 60 * args.rate))
    print("| play | samples | .npy size [MB] | format | export [s] | peak RSS [MiB] | peak anonymous [MiB] | "
          "anonymous / play size | largest difference read back |")
    print("|---|---|---|---|---|---|---|---|---|")
    for label, rows in ((f"{args.minutes / 10:g} min", rows_long // 10), (f"{args.minutes:g} min", rows_long)):
        folder = args.out / f"play_{rows}"
        shutil.rmtree(folder, ignore_errors=True)
        size = make_play(folder, rows, args.rate)
        for fmt, ext in (("netcdf", ".nc"), ("uff", ".uff")):
            exported = args.out / f"export_{rows}_{fmt}"
            shutil.rmtree(exported, ignore_errors=True)
            wall, peak, held = child_export(folder, fmt, exported)
            # (a UFF file is read back whole: the long one is checked through netCDF's reader only)
            diff = (largest_difference(folder, exported / f"play_1{ext}") if fmt == "netcdf" or rows <= 2_000_000
                    else float("nan"))
            print(f"| {label} at {args.rate:g} Hz | {rows} | {size:.0f} | {fmt} | {wall:.1f} | {peak:.0f} | "
                  f"{held:.0f} | {held * 1.048576 / size:.3f} | {diff:.3g} |", flush=True)
            shutil.rmtree(exported)
        shutil.rmtree(folder)

if __name__ == "__main__":
    main()
