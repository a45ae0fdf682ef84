"""A study's overhead and scaling, measured by hand, not at every build. Usage::

    python docs/by-hand/study_overhead.py

Open-loop studies of Table 4 on machines drawn from the example tolerances: 12 machines here (``--workers 0``),
by default and on 2 workers; 40 and 200 machines on 1 and on 2 workers. Prints each study's wall time and its
parts (``parts_s``: preparing, starting the cluster, the machines, the table and report) and the ratios the
issue asks for. Run it on an otherwise idle machine: the figures are wall times.
"""

import tempfile
import time
from importlib import resources

from microvib.study import run


def timed(tolerances, count, workers):
    with tempfile.TemporaryDirectory() as folder:
        start = time.perf_counter()
        table = run(f"{folder}/study", tolerances=tolerances, samples=count, workers=workers,
                    progress=lambda done, total: None)
        wall = time.perf_counter() - start
    parts = ", ".join(f"{k} {v:.2f}" for k, v in table.attrs["parts_s"].items())
    print(f"{count:4d} machines, workers {workers!s:>4}: {wall:6.2f} s ({parts}; evaluated {table.attrs['workers']})",
          flush=True)
    return wall


if __name__ == "__main__":          # the cluster's worker processes import this file again
    with resources.as_file(resources.files("microvib.data").joinpath("example_tolerances.toml")) as tol:
        wall = {(n, w): timed(tol, n, w) for n, ws in ((12, (0, None, 2)), (40, (1, 2)), (200, (1, 2)))
                for w in ws}
    print(f"12 machines: here / default {wall[12, 0] / wall[12, None]:.2f}, here / 2 workers "
          f"{wall[12, 0] / wall[12, 2]:.2f}")
    print(f"40 machines: 1 worker / 2 workers {wall[40, 1] / wall[40, 2]:.2f}")
    print(f"200 machines: 1 worker / 2 workers {wall[200, 1] / wall[200, 2]:.2f}")
