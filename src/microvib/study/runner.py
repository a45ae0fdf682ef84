"""Running a study: the machines on a Dask cluster, one row per machine streamed into ``results.csv``.

A study folder holds ``study.json`` (what study it is: a rerun of the same study goes on from what is there,
another study is refused), ``drive.csv`` and its sidecar (open-loop: the design's plan every machine plays),
``results.csv`` and, at the end, ``report.html``. Rows are appended as machines finish, in the order they
finish; a row half written when the study was killed is dropped on the rerun, and that machine evaluated
again. At the end the table is written again in the machines' order, so the same study gives the same bytes
for any number of workers and any order of finishing.

The cluster is a ``dask.distributed.LocalCluster`` over this machine's cores (one single-threaded worker
process per core), or any scheduler's address (``tcp://host:8786``). A worker that dies takes its running
machines with it; the scheduler gives them to another worker (``distributed.scheduler.allowed-failures``
times), so no machine is lost. ``workers=0`` evaluates the machines here, one after the other, without Dask.
By default a cluster starts only where the first machine, evaluated here, says it pays for its start; its
workers load the evaluation and the compiled kernels once, and take the machines in groups. Each part's
time is kept (``parts_s``).
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import io
import json
import math
import os
import time as _time
from pathlib import Path

from ..errors import MicrovibError, RequestError
from ..files import atomic_output, read_tolerances, write_json
from .evaluate import EVALUATIONS, Context, evaluate, figure_names
from .machines import Sweep, drawn_machines, parse_sweep, swept_machines

MARKER = "study.json"
RESULTS = "results.csv"
#: Each worker is one process on one thread: the compiled kernels and BLAS must not spread over the cores the
#: other workers use.
WORKER_ENV = {"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
              "MKL_NUM_THREADS": "1", "OMP_WAIT_POLICY": "PASSIVE"}
#: A study's LocalCluster: one single-threaded worker process per core, no dashboard, and the scheduler's own
#: HTTP server (health, metrics), which distributed starts all the same, on a free port rather than on 8787:
#: two clusters at once (two studies, or two tests) would otherwise warn that the port is taken.
LOCAL_CLUSTER = {"threads_per_worker": 1, "processes": True, "dashboard_address": None,
                 "scheduler_kwargs": {"dashboard_address": ":0"}, "env": WORKER_ENV}


def run(out, *, config=None, tolerances=None, samples: int | None = None, sweep=(), target=None,
        evaluate_as: str = "open-loop", scheduler: str | None = None, workers: int | None = None,
        budgets=(), sample_rate: float = 20_000.0, duration: float = 1.0, ramp: float = 0.1,
        settings=None, band=(1.0, 2000.0), points: int = 200, progress=None):
    """Run a study into the folder ``out``; return its table (a pandas DataFrame, one row per machine).

    Parameters
    ----------
    config : path, optional
        The design's model file (the paper's simulator when None).
    tolerances, samples : path, int
        Machines drawn as ``rig draw --tolerances TOL --seed i`` for ``i`` in 0 .. samples-1; or
    sweep : sequence of :class:`Sweep` or ``"KEY=LO:HI:N"``
        the design with each combination of the swept keys' values, measured by its own ``[measurement]``.
    target : path, optional
        Tone table, time series or wheel (Table 4 when None).
    evaluate_as : {"open-loop", "campaign", "modes", "envelope"}
        :mod:`microvib.study.evaluate`.
    scheduler : str, optional
        A Dask scheduler's address; a LocalCluster of ``workers`` processes when None.
    workers : int, optional
        The LocalCluster's workers (this machine's cores when None); 0: here, without Dask.
    budgets : sequence of str
        ``FIGURE<=VALUE`` or ``FIGURE>=VALUE``, for the report's fraction within budget.
    sample_rate, duration, ramp : float
        The open-loop drive's plan (as ``plan``'s options), and the envelope's target margin.
    settings : LoopSettings, optional
        The campaign's.
    band, points
        The envelope's frequencies.
    progress : callable, optional
        ``progress(done, total)`` after each machine; a tqdm bar on a terminal when None.
    """
    from ..files import read_target, target_sha256
    from ..files.model_file import load_model
    from .summary import parse_budget

    if evaluate_as not in EVALUATIONS:
        raise RequestError("evaluate", f"must be one of {', '.join(EVALUATIONS)}, got {evaluate_as!r}")
    sweeps = [s if isinstance(s, Sweep) else parse_sweep(s) for s in sweep]
    if bool(sweeps) == (tolerances is not None):
        raise RequestError("tolerances", "give --tolerances with --samples, or --sweep, not both or neither")
    if tolerances is not None and samples is None:
        raise RequestError("samples", "--tolerances needs --samples N: the machines drawn with seeds 0 .. N-1")
    if tolerances is None and samples is not None:
        raise RequestError("samples", "--samples counts machines drawn from --tolerances; a sweep has its own")
    if workers is not None and not (isinstance(workers, int) and workers >= 0):
        raise RequestError("workers", f"must be a whole number >= 0, got {workers!r}")
    if scheduler is not None and workers is not None:
        raise RequestError("workers", "a scheduler's cluster has its own workers: give --scheduler or --workers")
    budgets = [parse_budget(b) for b in budgets]
    began = _time.perf_counter()
    parts = {"prepare_s": 0.0, "cluster_start_s": 0.0, "machines_s": 0.0, "report_s": 0.0}
    design = load_model(config)
    tgt = read_target(target, design.simulator.mount_point)
    from ..disturbance.spectral_target import SpectralTarget
    from ..disturbance.targets import ToneTable
    if isinstance(tgt, SpectralTarget):
        raise RequestError("target", "a study evaluates tone tables, time series and wheels; a random target "
                                     "is run by campaign")
    target_kind = "tones" if isinstance(tgt, ToneTable) else "series"
    if evaluate_as == "envelope" and target is None:
        tgt = None                                  # the envelope alone unless a target is asked for
    from ..loop.results import LoopSettings
    settings = settings or LoopSettings()
    if evaluate_as == "campaign":
        settings.check()
    machines = (drawn_machines(design, tolerances, samples) if tolerances is not None
                else swept_machines(design, sweeps))
    key_columns = list(machines[0].key)
    drawn_columns = list(machines[0].drawn)
    figures = figure_names(evaluate_as, target_kind)
    for name, _, _ in budgets:
        if name not in figures:
            raise RequestError("budget", f"{name!r} is not a figure of this study; its figures are "
                                         f"{', '.join(figures)}")
    columns = ["machine", *key_columns, *drawn_columns, *figures, "error"]

    folder = StudyFolder(Path(out))
    identity = {"design_sha256": design.sha256,
                "tolerances_sha256": None if tolerances is None else _file_sha(tolerances),
                "sweep": [dataclasses.asdict(s) for s in sweeps], "target_sha256": target_sha256(target),
                "evaluate": evaluate_as, "columns": columns,
                "plan": {"sample_rate": sample_rate, "duration": duration, "ramp": ramp},
                "settings": json.loads(json.dumps(dataclasses.asdict(settings), default=list))
                if evaluate_as == "campaign" else None,
                "envelope": {"band": list(band), "points": points} if evaluate_as == "envelope" else None}
    folder.start(identity, design.source)
    context = _context(folder, design, config, tgt, target, evaluate_as, tolerances, settings, band, points,
                       sample_rate, duration, ramp)
    done = folder.rows(columns)
    folder_done_before = set(done)
    pending = [m for m in machines if m.index not in done]
    total = len(machines)
    started = _time.perf_counter()
    parts["prepare_s"] = started - began
    with _Progress(progress, total, len(machines) - len(pending)) as tell, folder.appender(columns) as append:
        def finished(machine, figures_of):
            row = {"machine": machine.index, **machine.key, **machine.drawn, **figures_of}
            done[machine.index] = row
            append(row)
            tell()
        used = "here" if workers == 0 else (scheduler or (workers or os.cpu_count()))
        if pending and workers is None and scheduler is None and len(pending) > 1:
            # the default: a local cluster only where it pays for its start (a small study of quick machines
            # is faster here, one machine after another); the first machine, evaluated here, says which
            first = _time.perf_counter()
            finished(pending[0], evaluate(pending[0], context))
            pending = pending[1:]
            if (_time.perf_counter() - first) * len(pending) < CLUSTER_PAYS * CLUSTER_START_S:
                workers, used = 0, "here (a small study: quicker than starting a cluster)"
        if pending:
            if workers == 0:
                for machine in pending:
                    finished(machine, evaluate(machine, context))
            else:
                with _Cluster(scheduler, workers) as cluster:    # started here, in this thread, as it is used
                    parts["cluster_start_s"] = cluster.evaluate(pending, context, finished)
    wall = _time.perf_counter() - started
    parts["machines_s"] = wall - parts["cluster_start_s"]
    rows = [done[m.index] for m in machines]
    folder.write_rows(columns, rows)
    import pandas as pd

    from .summary import write_report
    table = pd.read_csv(folder.path / RESULTS)
    write_report(folder.path / "report.html", table, {**identity, "design": design.source}, key_columns,
                 drawn_columns, figures, budgets)
    evaluated = total - len(folder_done_before)
    parts["report_s"] = _time.perf_counter() - started - wall
    folder.ran({"machines": total, "evaluated": evaluated, "wall_s": wall, "workers": used, "parts_s": parts})
    table.attrs.update(evaluated=evaluated, wall_s=wall, workers=used, folder=str(folder.path), parts_s=parts)
    return table


def _file_sha(path) -> str:
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError as exc:
        raise MicrovibError(f"{path}: cannot read: {exc.strerror or exc}") from None


def _context(folder, design, config, tgt, target_path, evaluate_as, tolerances, settings, band, points,
             sample_rate, duration, ramp) -> Context:
    """What every machine shares; for open loop, the design's drive written (``plan``) and read back as
    ``rig run`` reads it."""
    if evaluate_as == "open-loop":
        from ..files import SeriesReader, drive_columns, write_planned_drive
        from ..files.model_file import declared_path
        drive = folder.path / "drive.csv"
        write_planned_drive(drive, design, tgt, target_path=target_path, sample_rate=sample_rate,
                            duration=duration, ramp=ramp, drive_path=declared_path(design))
        blocks = list(SeriesReader(drive, drive_columns(design.simulator)).blocks())
        return Context(evaluate_as, tgt, ramp, blocks, hashlib.sha256(drive.read_bytes()).hexdigest())
    if evaluate_as == "campaign":
        from ..files.rig_file import declared_chain
        chain = design.values.get("measurement")
        if chain is None and tolerances is not None:
            chain = declared_chain(read_tolerances(tolerances)[1].get("measurement", {}))
        return Context(evaluate_as, tgt, settings.ramp, design_text=design.text, design_source=design.source,
                       chain_table=chain or {}, settings=settings)
    if evaluate_as == "envelope":
        if not (0 < band[0] < band[1] and math.isfinite(band[1])):
            raise RequestError("band", f"must be 0 < LO < HI, got {band[0]:g} {band[1]:g}")
        if points < 2:
            raise RequestError("points", f"must be at least 2, got {points}")
        return Context(evaluate_as, tgt, band=tuple(band), points=points,
                       plan={"sample_rate": sample_rate, "duration": duration, "ramp": ramp})
    return Context(evaluate_as)


class _Cluster:
    """The study's Dask cluster: a LocalCluster of ``workers`` processes, or the scheduler at ``scheduler``,
    started (or reached) where the machines are sent, its workers then made ready once (:func:`warm_worker`:
    the evaluation imported, one thread, the compiled kernels loaded) rather than by each first machine.
    :meth:`evaluate` returns the seconds that took. It is started in this thread: a Dask client made in
    another is bound to that thread's event loop, and fails beside a client the caller holds (tested)."""

    def __init__(self, scheduler, workers):
        self.scheduler, self.workers = scheduler, workers
        self._stack = self._client = None
        if scheduler is not None or (workers is not None and workers > 0):
            _distributed()                     # refused now, before anything is prepared, if it is not there

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if self._stack is not None:
            self._stack.close()

    def _connect(self):
        import contextlib
        Client, LocalCluster, _ = _distributed()
        stack = self._stack = contextlib.ExitStack()
        if self.scheduler is None:
            import dask
            # set before each worker process starts, so that numba and BLAS read them when they are imported
            stack.enter_context(dask.config.set({"distributed.nanny.pre-spawn-environ": WORKER_ENV}))
            cluster = stack.enter_context(LocalCluster(n_workers=self.workers or os.cpu_count(), **LOCAL_CLUSTER))
            self._client = stack.enter_context(Client(cluster))
        else:
            try:
                self._client = stack.enter_context(Client(self.scheduler, timeout="30s"))
            except OSError as exc:
                raise RequestError("scheduler", f"cannot reach the Dask scheduler at {self.scheduler}: "
                                                f"{exc}") from None
        self._client.run(warm_worker)

    def evaluate(self, machines, context, finished) -> float:
        """Evaluate ``machines`` on the cluster, calling ``finished(machine, figures)`` as each comes back (any
        order); return the seconds spent waiting for the cluster and sending it the shared context."""
        waited = _time.perf_counter()
        if self._client is None:
            self._connect()
        _, _, as_completed = _distributed()
        client = self._client
        shared = _scatter(client, context)
        waited = _time.perf_counter() - waited
        token = hashlib.sha256(str(_time.time_ns()).encode()).hexdigest()[:8]
        workers = max(1, len(client.scheduler_info().get("workers", {})))
        futures = {client.submit(evaluate_on_worker, group, shared, key=f"machines-{group[0].index}-{token}",
                                 pure=False): group for group in _groups(machines, workers)}
        for future in as_completed(futures):
            for machine, figures in zip(futures[future], future.result()):
                finished(machine, figures)
        return waited


#: Tasks per worker a study's machines are cut into, at least: enough that the last ones to finish keep every
#: worker busy, few enough that each task's own cost (about 20 ms: sending, scheduling, the result back) stays
#: small beside its machines' (an open-loop machine takes about 40 ms).
TASKS_PER_WORKER = 16


def _groups(machines, workers: int) -> list:
    """``machines`` in consecutive groups, one task each: one machine per task up to :data:`TASKS_PER_WORKER`
    tasks per worker, more per task beyond."""
    size = max(1, len(machines) // (TASKS_PER_WORKER * workers))
    return [machines[k:k + size] for k in range(0, len(machines), size)]


def _distributed():
    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise MicrovibError("a study runs on Dask: pip install \"microvib[study]\" (dask[distributed], pandas), "
                            "or give workers=0 (--workers 0) to evaluate here, one machine after another") from None
    return Client, LocalCluster, as_completed


def warm_worker() -> None:
    """What every machine of a worker needs, done once as the worker starts: the evaluation imported, one
    thread, and the compiled kernels loaded (a tiny plan and a tiny play of the built-in model)."""
    _single_threaded()
    from ..files import default_target
    from ..files.model_file import load_model
    from ..machine.rig import VirtualRig
    from ..planning import plan_exact
    from . import evaluate as _  # noqa: F401
    model = load_model().simulator
    plan = plan_exact(model, default_target(), sample_rate=20_000.0, duration=0.01, ramp=0.002)
    VirtualRig(model).run(plan.time, plan.leg_forces)


#: What a local cluster takes to start (its workers' processes and imports) [s], measured on 2 cores.
CLUSTER_START_S = 7.0
#: The default starts the cluster where the machines left would take at least this many of its starts here.
CLUSTER_PAYS = 2.0
#: Tries at sending the study's shared context to the workers: a worker that dies while it is sent ends the
#: send with a closed connection, and the next try goes to the workers that are left.
SCATTER_TRIES = 4


def _scatter(client, context):
    """``context`` on every worker (broadcast), tried again where a worker dies while it is being sent."""
    from distributed.comm.core import CommClosedError
    for attempt in range(1, SCATTER_TRIES + 1):
        try:
            return client.scatter(context, broadcast=True)
        except (CommClosedError, OSError, TimeoutError) as exc:
            if attempt == SCATTER_TRIES:
                raise MicrovibError(f"could not send the study's context to the workers ({SCATTER_TRIES} tries; "
                                    f"the last: {type(exc).__name__}: {exc}): are they still there?") from None
            _time.sleep(0.5 * attempt)


def evaluate_on_worker(machines, context):
    """:func:`~microvib.study.evaluate.evaluate` of each of ``machines`` on a worker thread: the compiled kernels
    and BLAS on this thread alone (a worker runs one task per thread; a process imported before its environment
    was set, as a cluster's may be, would otherwise spread each machine over every core)."""
    _single_threaded()
    return [evaluate(machine, context) for machine in machines]


def _single_threaded() -> None:
    import numba
    from threadpoolctl import threadpool_limits
    if numba.get_num_threads() != 1:
        numba.set_num_threads(1)
    global _LIMITS
    if _LIMITS is None:
        _LIMITS = threadpool_limits(1)


_LIMITS = None


class _Progress:
    """``tell()`` after each machine: the caller's ``progress(done, total)``, else a tqdm bar on a terminal."""

    def __init__(self, progress, total, done):
        self.progress, self.total, self.done, self.bar = progress, total, done, None

    def __enter__(self):
        if self.progress is None:
            from tqdm import tqdm
            self.bar = tqdm(total=self.total, initial=self.done, desc="study", unit="machine", disable=None,
                            leave=False)
        return self

    def __call__(self):
        self.done += 1
        if self.bar is not None:
            self.bar.update(1)
        else:
            self.progress(self.done, self.total)

    def __exit__(self, *exc):
        if self.bar is not None:
            self.bar.close()


class StudyFolder:
    """A study's folder: refuses one that holds anything else, goes on from a study's own rows."""

    def __init__(self, path: Path):
        self.path = path
        if path.exists() and not path.is_dir():
            raise RequestError("out", f"{path} is a file; a study writes a folder")

    def start(self, identity: dict, design: str) -> None:
        marker = self.path / MARKER
        if marker.exists():
            try:
                held = json.loads(marker.read_text())
            except (OSError, ValueError) as exc:
                raise RequestError("out", f"{marker} cannot be read ({exc}); use another folder") from None
            if held.get("identity") != identity:
                changed = sorted(k for k in identity if held.get("identity", {}).get(k) != identity[k])
                raise RequestError("out", f"{self.path} holds another study (it differs in {', '.join(changed)}); "
                                          "use another folder")
            self.record = held
            return
        if self.path.exists() and any(self.path.iterdir()):
            raise RequestError("out", f"{self.path} is not empty and holds no study; use a new or empty folder")
        self.path.mkdir(parents=True, exist_ok=True)
        self.record = {"kind": "microvib study", "design": design, "identity": identity, "runs": []}
        write_json(marker, self.record)

    def rows(self, columns) -> dict:
        """The rows already in ``results.csv`` (a row cut short, or from other columns, dropped), by machine."""
        path = self.path / RESULTS
        if not path.exists():
            return {}
        text = path.read_text()
        lines = text.splitlines(keepends=True)
        if lines and not lines[-1].endswith("\n"):
            lines = lines[:-1]                    # the row being written when the study was killed
        reader = csv.reader(io.StringIO("".join(lines)))
        header = next(reader, None)
        if header != columns:
            return {}
        kept = {}
        for row in reader:
            if len(row) == len(columns) and row[0].isdigit():
                kept[int(row[0])] = dict(zip(columns, row))
        self.write_rows(columns, [kept[k] for k in sorted(kept)])
        return kept

    def appender(self, columns):
        import contextlib
        path = self.path / RESULTS

        @contextlib.contextmanager
        def opened():
            new = not path.exists()
            with open(path, "a", newline="") as fh:
                writer = csv.writer(fh, lineterminator="\n")
                if new:
                    writer.writerow(columns)

                def append(row):
                    writer.writerow([_cell(row.get(c)) for c in columns])
                    fh.flush()
                    os.fsync(fh.fileno())
                yield append
        return opened()

    def write_rows(self, columns, rows) -> None:
        with atomic_output(self.path / RESULTS) as fh:
            writer = csv.writer(fh, lineterminator="\n")
            writer.writerow(columns)
            for row in rows:
                writer.writerow([_cell(row.get(c)) for c in columns])

    def ran(self, run_record: dict) -> None:
        self.record["runs"].append(run_record)
        write_json(self.path / MARKER, self.record)


def _cell(value) -> str:
    """A table cell: floats in full (repr), booleans as true/false, nothing as empty."""
    import numpy as np
    if value is None:
        return ""
    if isinstance(value, (bool, np.bool_)):
        return "true" if value else "false"
    if isinstance(value, (float, np.floating)):
        return "" if math.isnan(value) else repr(float(value))
    if isinstance(value, np.integer):
        return str(int(value))
    return str(value)
