"""
Close the loop on a machine behind a DAC it was not told of
===========================================================

A machine drawn as built from the example tolerances, played at 10 kHz behind a smooth DAC that is 1.2 ms
late (12 samples: 108 degrees at 250 Hz), on a plate with a sensor resonance, noise and cross talk. The design
assumes a hold and no delay. The loop excites, finds the path, the mechanics and each sensor channel's
sensitivity, says whether it trusts the fit, and corrects with the response it learns from its own plays
until Table 4 is within 0.1 % and 0.1 degree (``tests/test_examples.py`` checks that it does, in at most
four plays, and that the result is never worse than the design's own plan).
"""

import dataclasses
import tempfile
from importlib import resources
from pathlib import Path

import matplotlib.pyplot as plt

from microvib import ClosedLoop, DrivePath, LoopSettings, RigPlayer, default_target, load_model, load_rig
from microvib.files import declared_chain, draw_rig_text, model_rig

data = resources.files("microvib.data")
design = load_model()
path = Path(tempfile.mkdtemp()) / "rig.toml"
path.write_text(draw_rig_text(design, data / "example_tolerances.toml", seed=42))
built = load_rig(path)
machine = dataclasses.replace(built.rig, path=DrivePath("none", 1.2e-3))      # what the design does not know

loop = ClosedLoop(model_rig(design, declared_chain(built.model.values["measurement"])), RigPlayer(machine),
                  default_target(), LoopSettings(sample_rate=10_000.0, iterations=4), progress=print)
result = loop.run()
print(result.calibration.verdict())

fig, ax = plt.subplots(figsize=(6, 3))
ax.semilogy([p.index for p in result.plays], [p.errors["max_difference_pct"] for p in result.plays], "o-",
            label="largest amplitude error")
ax.semilogy([p.index for p in result.plays], [p.errors["max_phase_error_deg"] for p in result.plays], "s-",
            label="largest phase error [deg]")
ax.axhline(0.1, color="C3", ls="--", label="tolerance 0.1 % and 0.1 deg")
ax.set_xlabel("play"), ax.set_ylabel("error [%, deg]")
ax.legend(fontsize=8)
fig.tight_layout()
