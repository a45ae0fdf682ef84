"""Studies: the same table for any number of workers, equal to the commands by hand, resumable, no machine
lost to a killed worker; sweeps; the report; clear errors."""

import json
import os
import signal
from importlib.resources import files

import numpy as np
import pytest

from microvib.study import run
from tests_helpers import one_line_error, run as cli

pytest.importorskip("distributed")
DATA = files("microvib") / "data"
TOL = str(DATA / "example_tolerances.toml")


def test_any_number_of_workers_gives_the_same_table_and_the_commands_by_hand_the_same_figures(tmp_path):
    here = run(tmp_path / "here", tolerances=TOL, samples=3, workers=0, progress=lambda d, t: None)
    dask = run(tmp_path / "dask", tolerances=TOL, samples=3, workers=2, progress=lambda d, t: None)
    assert (tmp_path / "here" / "results.csv").read_bytes() == (tmp_path / "dask" / "results.csv").read_bytes()
    assert list(here["seed"]) == [0, 1, 2] and here["error"].isna().all()
    # each part's time is told: no cluster here, one started there; the parts add up to the run
    assert here.attrs["parts_s"]["cluster_start_s"] == 0.0 and dask.attrs["parts_s"]["cluster_start_s"] > 0.0
    for table in (here, dask):
        parts = table.attrs["parts_s"]
        assert all(v >= 0 for v in parts.values())
        assert parts["cluster_start_s"] + parts["machines_s"] == pytest.approx(table.attrs["wall_s"])
    assert json.loads((tmp_path / "dask" / "study.json").read_text())["runs"][-1]["parts_s"] == dask.attrs["parts_s"]
    # machine 2 by hand: rig draw, plan, rig run, compare --json
    rig, drive, wrench = tmp_path / "rig.toml", tmp_path / "drive.csv", tmp_path / "wrench.csv"
    for args in (["rig", "draw", "--tolerances", TOL, "--seed", 2, "--out", rig], ["plan", "--out", drive],
                 ["rig", "run", "--rig", rig, "--drive", drive, "--out", wrench]):
        r = cli(args)
        assert r.exit_code == 0, r.output
    assert drive.read_bytes() == (tmp_path / "dask" / "drive.csv").read_bytes()
    r = cli(["compare", "--wrench", wrench, "--json"])
    by_hand = json.loads(r.output)
    for name in ("max_difference_pct", "max_phase_error_deg", "max_leakage_pct", "max_vector_error_pct"):
        assert dask[name][2] == by_hand[name], name
    # what was drawn is what rig draw drew
    from microvib.files import draw_rig, load_model
    drawn = draw_rig(load_model(), TOL, 2)
    assert drawn.text == rig.read_text()
    assert dask["stiffness_rel"][2] == drawn.drawn["stiffness_rel"]


def test_a_rerun_skips_what_is_done_and_redoes_a_row_cut_short(tmp_path):
    out = tmp_path / "s"
    run(out, tolerances=TOL, samples=3, workers=0, progress=lambda d, t: None)
    whole = (out / "results.csv").read_bytes()
    again = run(out, tolerances=TOL, samples=3, workers=0, progress=lambda d, t: None)
    assert again.attrs["evaluated"] == 0 and (out / "results.csv").read_bytes() == whole
    lines = whole.decode().splitlines(keepends=True)
    (out / "results.csv").write_text("".join(lines[:-1]) + lines[-1][:25])       # killed while writing row 2
    redone = run(out, tolerances=TOL, samples=3, workers=0, progress=lambda d, t: None)
    assert redone.attrs["evaluated"] == 1 and (out / "results.csv").read_bytes() == whole
    grown = run(out, tolerances=TOL, samples=4, workers=0, progress=lambda d, t: None)
    assert grown.attrs["evaluated"] == 1 and (out / "results.csv").read_bytes().startswith(whole)


def test_a_worker_killed_midway_loses_no_machine(tmp_path):
    from distributed import Client, LocalCluster

    from microvib.study.runner import LOCAL_CLUSTER
    with LocalCluster(n_workers=2, **LOCAL_CLUSTER) as cluster, \
            Client(cluster) as client:
        pids = list(client.run(os.getpid).values())
        killed = []

        def kill_one(done, total):
            if done == 1 and not killed:
                os.kill(pids[0], signal.SIGKILL)
                killed.append(pids[0])
        table = run(tmp_path / "k", tolerances=TOL, samples=6, scheduler=cluster.scheduler_address,
                    progress=kill_one)
    assert killed and list(table["machine"]) == list(range(6)) and table["error"].isna().all()
    reference = run(tmp_path / "r", tolerances=TOL, samples=6, workers=0, progress=lambda d, t: None)
    assert (tmp_path / "k" / "results.csv").read_bytes() == (tmp_path / "r" / "results.csv").read_bytes()
    del reference


def test_a_sweep_of_the_stiffness_moves_every_mode_as_its_square_root(tmp_path):
    table = run(tmp_path / "s", sweep=["legs.stiffness=1.2e4:2.4e4:3"], evaluate_as="modes", workers=0,
                progress=lambda d, t: None)
    assert list(table["legs.stiffness"]) == [1.2e4, 1.8e4, 2.4e4]
    f = table[[f"f{k}_hz" for k in range(1, 7)]].to_numpy()
    np.testing.assert_allclose(f[2] / f[0], np.sqrt(2.0), rtol=1e-12)
    report = (tmp_path / "s" / "report.html").read_text()
    assert "swept over legs.stiffness" in report and "P95" in report


def test_an_envelope_sweep_over_the_stroke_limit(tmp_path):
    table = run(tmp_path / "e", config=DATA / "example_coils.toml", sweep=["legs.max_stroke=0.5e-3:1e-3:2"],
                evaluate_as="envelope", band=(1.0, 5.0), points=5, workers=0, progress=lambda d, t: None)
    np.testing.assert_allclose(table["envelope_min_Fz"][1] / table["envelope_min_Fz"][0], 2.0, rtol=1e-12)


def test_the_report_ranks_the_tolerances_and_counts_the_budget(tmp_path):
    r = cli(["study", "--tolerances", TOL, "--samples", 8, "--workers", 0, "--budget", "max_difference_pct<=6",
             "--out", tmp_path / "s"])
    assert r.exit_code == 0, r.output
    assert "max_difference_pct: P50" in r.output
    report = (tmp_path / "s" / "report.html").read_text()
    assert "Which tolerance drives each figure" in report and "Not ranked: 8 machines are too few" in report
    assert "max_difference_pct &lt;= 6" in report and " of 8" in report


def test_the_rankings_interval_covers_the_true_rank_correlation_95_times_in_100():
    """Bivariate normal pairs of correlation 0.6 (rank correlation 6/pi asin(0.3)): the stated 95 % interval of
    Spearman's rho from 40 pairs covers it in 95 +- 2.5 % of 600 seeded draws."""
    from scipy.stats import spearmanr
    from microvib.study.summary import rho_interval
    rng = np.random.default_rng(5)
    true = 6 / np.pi * np.arcsin(0.3)
    covered = 0
    for _ in range(600):
        x = rng.normal(size=40)
        y = 0.6 * x + 0.8 * rng.normal(size=40)
        lo, hi = rho_interval(spearmanr(x, y)[0], 40)
        covered += lo <= true <= hi
    assert abs(covered / 600 - 0.95) < 0.025, covered


def test_a_study_refuses_what_it_cannot_run(tmp_path):
    out = ["--out", tmp_path / "s"]
    one_line_error(cli(["study", *out]), "--tolerances")
    one_line_error(cli(["study", "--tolerances", TOL, *out]), "--samples")
    one_line_error(cli(["study", "--tolerances", TOL, "--samples", 2, "--sweep", "legs.stiffness=1:2:2", *out]),
                   "not both")
    one_line_error(cli(["study", "--sweep", "legs.stiffnes=1:2:2", *out]), "legs.stiffnes")
    one_line_error(cli(["study", "--sweep", "legs.stiffness=1:2", *out]), "LO:HI:N")
    one_line_error(cli(["study", "--sweep", "legs.stiffness=1.6e4:-1:2", *out]), "legs.stiffness = -1")
    one_line_error(cli(["study", "--tolerances", TOL, "--samples", 2, "--evaluate", "modez", *out]), "--evaluate")
    one_line_error(cli(["study", "--tolerances", TOL, "--samples", 2, "--budget", "plays<3", *out]), "--budget")
    one_line_error(cli(["study", "--tolerances", TOL, "--samples", 2, "--budget", "plays<=3", *out]), "plays")
    assert not (tmp_path / "s").exists()
    r = cli(["study", "--tolerances", TOL, "--samples", 1, "--workers", 0, *out])
    assert r.exit_code == 0, r.output
    one_line_error(cli(["study", "--sweep", "legs.stiffness=1.2e4:2.4e4:2", "--evaluate", "modes", "--workers", 0,
                        *out]), "another study")
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "x.txt").write_text("mine")
    one_line_error(cli(["study", "--tolerances", TOL, "--samples", 1, "--out", tmp_path / "other"]), "not empty")


def test_the_context_is_sent_again_when_a_worker_dies_while_it_is_sent(monkeypatch):
    """A worker that dies during the broadcast closes the connection: the send is tried again (on a real
    cluster it then goes to the workers that are left), and a cluster that never takes it is a one-line error."""
    from distributed.comm.core import CommClosedError
    from microvib.errors import MicrovibError
    from microvib.study import runner
    monkeypatch.setattr(runner._time, "sleep", lambda s: None)

    class Client:
        def __init__(self, failures):
            self.failures, self.calls = failures, 0

        def scatter(self, data, broadcast):
            self.calls += 1
            if self.calls <= self.failures:
                raise CommClosedError("in <TCP (closed) ConnectionPool.scatter local=tcp://127.0.0.1:1>")
            return ("future", data)
    flaky = Client(2)
    assert runner._scatter(flaky, "context") == ("future", "context") and flaky.calls == 3
    with pytest.raises(MicrovibError, match="could not send the study's context"):
        runner._scatter(Client(99), "context")


def test_the_default_evaluates_a_small_quick_study_here_without_starting_a_cluster(tmp_path):
    """Three machines of modes take milliseconds each: by default they are evaluated here (the first one, timed,
    says a cluster would not pay for its start), with the same rows as a serial run."""
    quick = run(tmp_path / "a", tolerances=TOL, samples=3, evaluate_as="modes", progress=lambda d, t: None)
    assert quick.attrs["workers"].startswith("here (a small study")
    serial = run(tmp_path / "b", tolerances=TOL, samples=3, evaluate_as="modes", workers=0,
                 progress=lambda d, t: None)
    assert (tmp_path / "a" / "results.csv").read_bytes() == (tmp_path / "b" / "results.csv").read_bytes()


def test_machines_are_sent_in_groups_that_keep_every_worker_busy():
    """One machine per task up to 16 tasks per worker, then consecutive groups: every machine once, in order."""
    from microvib.study.runner import TASKS_PER_WORKER, _groups
    for count, workers in ((5, 2), (32, 2), (200, 2), (201, 3), (1000, 1)):
        groups = _groups(list(range(count)), workers)
        assert [m for g in groups for m in g] == list(range(count))
        assert len(groups) >= min(count, TASKS_PER_WORKER * workers)
        assert max(len(g) for g in groups) == max(1, count // (TASKS_PER_WORKER * workers))
