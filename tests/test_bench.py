"""``microvib bench`` runs and reports every figure the README and the issue name (no timing asserted)."""

import json

from typer.testing import CliRunner

from microvib.cli import app

KEYS = ("inverse_dynamics_samples_per_s", "vs_reference_ratio", "vs_mujoco_ratio", "plan_table4_10s_20khz_s",
        "rig_realtime_factor", "rig_linear_realtime_factor", "rig_linear_difference", "rig_run_up_s",
        "rig_second_order_realtime_factor", "rig_second_order_difference", "rig_linear_estimate",
        "simulate_realtime_factor", "simulate_wrench_error_vs_reference",
        "verify_realtime_factor", "long_run_peak_rss_mib", "long_run_s_per_simulated_s", "campaign_table4_compute_s")


def test_quick_bench_reports_every_key():
    r = CliRunner().invoke(app, ["bench", "--quick", "--json"])
    assert r.exit_code == 0, r.output
    result = json.loads(r.stdout[r.stdout.index("{"):])
    assert result["scale"] == 0.01
    for key in KEYS:
        assert key in result
    for key in KEYS:
        if result[key] is not None:
            assert result[key] > 0
    for kind in ("nonlinear", "linear", "second-order"):
        assert result["rig_run_up_realtime_factor"][kind] > 0
    assert 0 < result["rig_run_up_difference"]["second-order"] < result["rig_run_up_difference"]["linear"]
    assert len(result["long_runs"]) == 2 and result["long_runs"][-1]["samples"] == 60001   # 10 min x 0.01 at 10 kHz
    from microvib.bench import format_benchmarks
    text = format_benchmarks(result)
    assert text.startswith("QUICK RUN") and "samples/s" in text and "peak RSS" in text
    assert "campaign, Table 4 on the example rig: not run in a quick run" in text
