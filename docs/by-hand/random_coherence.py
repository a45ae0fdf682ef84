"""The averaging a coherence tolerance needs, shown: a random target whose coherences are held within 0.05.

Two axes, Fx and My, at 0.5 coherence (Fx leading by 30 deg), 40-200 Hz at 4 Hz; the other axes without a
target. Every coherence within 0.05 at 95 % needs, from averaging alone, the degrees of freedom
:func:`~microvib.disturbance.cross_spectra.dof_for_coherence` gives; the plays are made that long. One machine
drawn at random (as ``random_zoo.py`` draws them). Usage::

    python docs/by-hand/random_coherence.py [SEED]
"""

from __future__ import annotations

import sys
import time as clock

import numpy as np

from microvib import ClosedLoop, LoopSettings, RigPlayer
from microvib.disturbance.cross_spectra import dof_for_band, dof_for_coherence
from microvib.disturbance.spectral_target import from_breakpoints
from microvib.loop.random_control import RandomSettings

sys.path.insert(0, str(__import__("pathlib").Path(__file__).parent))
from random_zoo import machine  # noqa: E402


def main(seed: int) -> None:
    asd = np.zeros((2, 6))
    asd[:, 0], asd[:, 4] = 1e-4, 1e-6
    target = from_breakpoints([40.0, 200.0], asd, resolution=4.0, coherence={(0, 4): [0.5, 0.5]},
                              phase_deg={(0, 4): [30.0, 30.0]})
    lines = target.frequencies.size
    needed = max(dof_for_coherence(0.05, np.full(lines, 0.5), lines), dof_for_band(1.5, 2 * lines))
    segments = needed / 1.89                              # Hann, half overlap
    play = float(np.ceil(segments / (2 * target.resolution) + 1 / target.resolution + 1.0))
    told, hidden, what = machine(seed)
    print(f"seed {seed}: {what}; {lines} lines; {needed:.0f} dof needed: plays of {play:g} s", flush=True)
    started = clock.perf_counter()
    result = ClosedLoop(told, RigPlayer(hidden), target, LoopSettings(),
                        random=RandomSettings(play_duration=play, seed=seed), progress=print).run()
    for p in result.plays:
        e = p.errors
        print(f"| {p.index} {p.kind} | {e['rms_db']:.3f} | {e['max_abs_db']:.2f} | {e['max_coherence_error']:.3f} | "
              f"{e['coherence_noise_band']:.3f} | {e['max_phase_error_deg']:.2f} | {e['noise_rms_db']:.3f} "
              f"({e['dof']:.0f}) |", flush=True)
    print(result.stopped, f"({clock.perf_counter() - started:.0f} s)")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 54)
