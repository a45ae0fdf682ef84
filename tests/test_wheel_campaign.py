"""End to end: a wheel's ladder of records fitted, then reproduced by a campaign on a drawn machine at a speed
the ladder did not hold, and checked against the wheel's own record there (all through the command line)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from microvib.cli import app
from microvib.files.wheel_file import load_wheel

HELD_OUT_RPM = 1950.0


@pytest.mark.slow
def test_a_fitted_wheel_reproduced_by_a_campaign_at_a_held_out_speed(tmp_path):
    run = CliRunner().invoke
    ladder = run(app, ["wheel", "record", "--out", str(tmp_path / "ladder"), "--count", "14", "--duration", "6",
                       "--speeds", "900", "3000", "--seed", "21", "--no-axial-moment"])
    assert ladder.exit_code == 0, ladder.output
    held = run(app, ["wheel", "record", "--out", str(tmp_path / "held"), "--count", "1", "--duration", "30",
                     "--speeds", str(HELD_OUT_RPM), str(HELD_OUT_RPM), "--seed", "22", "--no-axial-moment"])
    assert held.exit_code == 0, held.output
    wheel = tmp_path / "wheel.toml"
    fit = run(app, ["wheel", "fit", *sorted(str(p) for p in (tmp_path / "ladder").glob("*.csv")),
                    "--centre", "0,0,0.05", "--out", str(wheel)])
    assert fit.exit_code == 0, fit.output
    wheel.write_text(re.sub(r"speed_rpm = [0-9.]+\n", f"speed_rpm = {HELD_OUT_RPM}\n", wheel.read_text(), count=1))
    rig = tmp_path / "rig.toml"
    tolerances = Path(__file__).resolve().parents[1] / "src" / "microvib" / "data" / "example_tolerances.toml"
    drawn = run(app, ["rig", "draw", "--tolerances", str(tolerances), "--seed", "61", "--out", str(rig)])
    assert drawn.exit_code == 0, drawn.output
    out = tmp_path / "c"
    camp = run(app, ["campaign", "--target", str(wheel), "--rig", str(rig), "--out", str(out), "--iterations", "4",
                     "--tolerance", "0.3", "--phase-tolerance", "0.3"])
    assert camp.exit_code in (0, 3), camp.output
    summary = json.loads((out / "summary.json").read_text())
    # the simulator plays the fitted wheel: every tone within 1 %, or within three sigmas of the measurement's
    # noise on the worst-measured tone where that is larger (the fit now finds the wheel's weak axial harmonics,
    # 1-2 mN, whose 12 s measurement on the drawn rig is noisy to 2.4 % one sigma)
    best = next(p for p in summary["plays"] if p["drive"] == Path(summary["final_drive"]).name)
    assert summary["final_errors"]["max_difference_pct"] < max(1.0, 3 * best["noise_floor_pct"])
    strong = [t for t in summary["final_errors"]["tones"] if t["target"] > 5e-3 and t["difference_pct"] is not None]
    assert len(strong) >= 8 and max(abs(t["difference_pct"]) for t in strong) < 1.0
    record = next((tmp_path / "held").glob("*.csv"))
    check = run(app, ["wheel", "check", str(record), "--wheel", str(wheel), "--centre", "0,0,0.05", "--measured",
                      str(out / summary["final_measured"])])
    assert check.exit_code == 0, check.output
    # every tone clear of the wheel's modes agrees with the wheel's own record within that record's noise
    model = load_wheel(wheel, np.zeros(3))
    nu = HELD_OUT_RPM / 60
    modes = [m.frequency_at(nu) for m in model.modes]
    rows = [line.split() for line in check.output.splitlines() if re.match(r"\s*[0-9.]+\s+[FM][xyz]\s", line)]
    assert len(rows) >= 8
    for f, axis, record_amp, sigma_pct, simulator_amp, error_pct in rows:
        f, sigma, error = float(f), float(sigma_pct), float(error_pct)
        if min(abs(f / m - 1) for m in modes) > 0.1:
            assert abs(error) < max(1.0, 4 * sigma), f"{f} Hz {axis}: {error:+.2f} % (record sigma {sigma:.2f} %)"
