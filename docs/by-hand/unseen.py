"""The loop on machines behind an acquisition that nobody declared: measured by hand, not at every build.

Each machine is drawn from the example tolerances with its own seed and then given what a lab's DAQ does and
its file does not say: an anti-alias filter (Butterworth, 2 to 8 poles, cut-off 0.25 to 0.45 of the rate),
channel sensitivities up to 5 % off, a hold or a smooth DAC up to 1.2 ms late. With ``tight`` the loop is
told tolerances a fiftieth of the truth's, so that its calibration cannot be trusted and the loop must
converge from its own plays. Usage::

    python docs/by-hand/unseen.py OUT [SEED:RATE:KIND[:tight] ...]

writes ``OUT/unseen.md`` (one row per campaign) and prints each campaign's progress.
"""

from __future__ import annotations

import dataclasses
import sys
import tempfile
import time as clock
from importlib import resources
from pathlib import Path

import numpy as np

from microvib import ClosedLoop, DrivePath, LoopSettings, RigPlayer, load_model, load_rig
from microvib.files import declared_chain, draw_rig_text, model_rig
from microvib.files.targets import read_target

MACHINES = ["311:5000:ideal", "312:10000:plate", "313:20000:ideal", "314:10000:ideal:tight",
            "315:20000:plate:tight", "316:5000:plate"]
TARGETS = {"example tones": "example_tones.csv", "run-up through the modes": "run_up_through_modes.toml"}
TIGHT = {"stiffness": 0.002, "platform_mass": 0.002, "leg_mass": 0.002, "force_gain": 0.002}


def machine(seed: int, fs: float, kind: str):
    """The hidden machine and the design the loop is told of, and a line saying what is hidden."""
    rng = np.random.default_rng(1000 + seed)
    data = resources.files("microvib.data")
    design = load_model()
    path = Path(tempfile.mkdtemp()) / "rig.toml"
    path.write_text(draw_rig_text(design, data / "example_tolerances.toml", seed=seed))
    built = load_rig(path)
    declared = dict(declared_chain(built.model.values["measurement"]))
    order = int(rng.choice([2, 4, 6, 8]))
    cut = float(rng.uniform(0.25, 0.45) * fs)
    if kind == "ideal":
        sens = rng.uniform(-0.05, 0.05, 6)
        hidden = dataclasses.replace(built.rig, plate=None, sensitivity_error=sens, cross_talk=None,
                                     natural_frequency=None, damping_ratio=None, noise_density=3e-5,
                                     anti_alias_hz=cut, anti_alias_order=order)
        told = model_rig(design, {"kind": "ideal", "noise_density": 3e-5, "latency": declared["latency"],
                                  "seed": 1, "oversampling": 4})
    else:
        sens = np.asarray(built.rig.sensitivity_error) + rng.uniform(-0.05, 0.05, 8)
        hidden = dataclasses.replace(built.rig, sensitivity_error=sens, anti_alias_hz=cut, anti_alias_order=order)
        declared.pop("anti_alias_hz", None)
        told = model_rig(design, declared)
    delay, hold = float(rng.uniform(0, 1.2e-3)), str(rng.choice(["zoh", "none"]))
    hidden = dataclasses.replace(hidden, path=DrivePath(hold, delay))
    what = (f"{kind}, {order}-pole filter at {cut:.0f} Hz, sensitivities up to {100 * np.max(np.abs(sens)):.1f} % "
            f"off, {hold} {delay * 1e3:.2f} ms late, {fs / 1000:g} kHz")
    return design, told, hidden, what


def campaign(spec: str, target_name: str):
    seed, fs, kind, *rest = spec.split(":")
    design, told, hidden, what = machine(int(seed), float(fs), kind)
    data = resources.files("microvib.data")
    target = read_target(data / TARGETS[target_name], mount_point=design.simulator.mount_point)
    started = clock.perf_counter()
    loop = ClosedLoop(told, RigPlayer(hidden), target, LoopSettings(sample_rate=float(fs), iterations=6),
                      priors=TIGHT if rest == ["tight"] else None, progress=print)
    result = loop.run()
    plays = []
    for p in result.plays:
        e = p.errors
        plays.append(f"{e['max_difference_pct']:.3g} % / {e['max_phase_error_deg']:.3g}°" if loop.tones else
                     f"{e['rms_error_pct']:.3g} % / {e['trac_min']:.5f}")
    needed = [s["needed_lines"] for s in (result.learnt.summary() if result.learnt is not None else [])]
    best = result.best
    return (f"| {seed} | {what}{' (tight priors)' if rest else ''} | {target_name} | "
            f"{'yes' if result.trusted else 'no'} (chi-square {result.calibration.reduced_chi_square:.3g}) | "
            f"{' → '.join(plays)} | {best.noise_floor_pct:.2g} % | {needed} | {clock.perf_counter() - started:.0f} |")


def main(out: Path, specs) -> None:
    out.mkdir(parents=True, exist_ok=True)
    rows = ["| seed | hidden from the loop | target | trusted | each play (tones: amplitude / phase; run-up: RMS "
            "/ TRAC) | noise | lines that needed the plays, per step | s |", "|---|---|---|---|---|---|---|---|"]
    for spec in specs:
        for name in TARGETS:
            rows.append(campaign(spec, name))
            (out / "unseen.md").write_text("\n".join(rows) + "\n")
            print(rows[-1], flush=True)


if __name__ == "__main__":
    main(Path(sys.argv[1]), sys.argv[2:] or MACHINES)
