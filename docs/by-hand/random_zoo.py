"""Random control on machines drawn at random: measured by hand, not at every build.

Each machine is drawn from the example tolerances with its own seed and then given, at random, what the loop
is not told: a hold or a smooth DAC up to 1.2 ms late, and for every other seed a mount resonance between 120
and 400 Hz; the rig's own noise stays. The target is the shipped one of a launch specification's shape
(``random_gevs_shape.csv``), at ``RESOLUTION`` Hz, plays of ``PLAY`` s. Usage::

    python docs/by-hand/random_zoo.py OUT [RESOLUTION PLAY SEED ...]

writes ``OUT/random.md`` (one row per play) and prints each campaign's progress.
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
from microvib.files.spectral_target_file import read_spectral_target
from microvib.loop.random_control import RandomSettings


def machine(seed: int):
    """The hidden machine, the design the loop is told of, and a line saying what is hidden."""
    rng = np.random.default_rng(2000 + seed)
    data = resources.files("microvib.data")
    design = load_model()
    path = Path(tempfile.mkdtemp()) / "rig.toml"
    path.write_text(draw_rig_text(design, data / "example_tolerances.toml", seed=seed))
    built = load_rig(path)
    told = model_rig(design, declared_chain(built.model.values["measurement"]))
    delay, hold = float(rng.uniform(0, 1.2e-3)), str(rng.choice(["zoh", "none"]))
    hidden = dataclasses.replace(built.rig, path=DrivePath(hold, delay))
    what = f"{hold} {delay * 1e3:.2f} ms late"
    if seed % 2:
        mount = float(rng.uniform(120, 400))
        hidden = dataclasses.replace(hidden, mount_frequency=mount, mount_damping_ratio=0.04)
        what += f", a mount at {mount:.0f} Hz"
    return told, hidden, what


def campaign(seed: int, resolution: float, play: float) -> list[str]:
    told, hidden, what = machine(seed)
    target = read_spectral_target(resources.files("microvib.data").joinpath("random_gevs_shape.csv"), resolution)
    started = clock.perf_counter()
    loop = ClosedLoop(told, RigPlayer(hidden), target, LoopSettings(),
                      random=RandomSettings(play_duration=play, seed=seed), progress=print)
    result = loop.run()
    total = clock.perf_counter() - started
    rows = []
    for p in result.plays:
        e = p.errors
        own = sum(v for k, v in p.seconds.items() if k != "play_and_watch")
        rows.append(f"| {seed} | {what} | {p.index} {p.kind} | {e.get('rms_db', float('nan')):.3f} | "
                    f"{e.get('max_abs_db', float('nan')):.2f} | {100 * e.get('within_1_5_db', float('nan')):.1f} | "
                    f"{e.get('max_coherence_error', float('nan')):.3f} ({e.get('coherence_noise_band', float('nan')):.3f}) "
                    f"| {e.get('noise_rms_db', float('nan')):.3f} ({e.get('dof', float('nan')):.0f}) | {own:.1f} | "
                    f"{p.aborted or ''} |")
    rows.append(f"| {seed} | | {result.stopped} | | | | | | {total:.0f} s in all | |")
    return rows


def main(out: Path, resolution: float, play: float, seeds) -> None:
    out.mkdir(parents=True, exist_ok=True)
    rows = [f"GEVS shape at {resolution:g} Hz, plays of {play:g} s", "",
            "| seed | hidden from the loop | play | RMS dB (worst axis) | largest dB | lines within 1.5 dB [%] | "
            "coherence error (band) | averaging alone dB (dof) | loop's own s | aborted |",
            "|---|---|---|---|---|---|---|---|---|---|"]
    for seed in seeds:
        rows += campaign(seed, resolution, play)
        (out / "random.md").write_text("\n".join(rows) + "\n")


if __name__ == "__main__":
    args = sys.argv[2:]
    main(Path(sys.argv[1]), float(args[0]) if args else 1.0, float(args[1]) if len(args) > 1 else 20.0,
         [int(a) for a in args[2:]] or [51, 52, 53])
