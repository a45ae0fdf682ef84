"""A calibration verdict that rounding cannot flip (issue 39): the gallery's machine (seed 42 of the example
tolerances, behind a smooth DAC 1.2 ms late), calibrated from starts perturbed by 1e-9 to 1e-3 prior spreads
(what another BLAS or thread count does to a path, and more): the same verdict, the same hold and delay, the
same chi-square to 1e-4 and every parameter within its uncertainty of the unperturbed fit. Before the fix the
unperturbed fit stopped on a bound (NOT credible) and every perturbed one found another minimum 58 sigma away
(credible)."""

from __future__ import annotations

import dataclasses
import tempfile
from importlib import resources
from pathlib import Path

import numpy as np
import pytest


@pytest.mark.slow
def test_the_gallery_machines_calibration_is_the_same_from_perturbed_starts(monkeypatch):
    import microvib.loop.calibration as calibration
    from microvib import ClosedLoop, DrivePath, LoopSettings, RigPlayer, default_target, load_model, load_rig
    from microvib.files import declared_chain, draw_rig_text, model_rig
    data = resources.files("microvib.data")
    design = load_model()
    path = Path(tempfile.mkdtemp()) / "rig.toml"
    path.write_text(draw_rig_text(design, data / "example_tolerances.toml", seed=42))
    built = load_rig(path)
    machine = dataclasses.replace(built.rig, path=DrivePath("none", 1.2e-3))
    loop = ClosedLoop(model_rig(design, declared_chain(built.model.values["measurement"])), RigPlayer(machine),
                      default_target(), LoopSettings(sample_rate=10_000.0, iterations=4))
    excitation = loop.excite()
    frf = loop.identify(excitation)
    base = loop.calibrate(frf, excitation)
    original = calibration.projected_least_squares
    for k, spread in enumerate((1e-9, 1e-6, 1e-3)):
        rng = np.random.default_rng(k)
        monkeypatch.setattr(calibration, "projected_least_squares", lambda residual, jacobian, z0, **kw: original(
            residual, jacobian, z0 + spread * rng.standard_normal(z0.size), **kw))
        other = loop.calibrate(frf, excitation)
        assert other.credible == base.credible and other.reasons == base.reasons, (spread, other.reasons)
        assert other.path.hold == base.path.hold
        assert other.reduced_chi_square == pytest.approx(base.reduced_chi_square, rel=1e-4)
        assert [p.name for p in other.parameters] == [p.name for p in base.parameters]
        deviation = np.abs(other.fitted - base.fitted) / base.uncertainty
        assert np.max(deviation) <= 1.0, (spread, base.parameters[int(np.argmax(deviation))].name, np.max(deviation))
    assert base.credible, base.verdict()
