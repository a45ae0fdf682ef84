"""Random control's statistical floor against the scatter of the drive it plays, and a 0.3 dB bias, play by play.

Measured by hand (a minute). Two tables:

* **The floor by Monte Carlo.** ``PLAYS`` plays of 20 s of a drive synthesised for a flat 6x6 target (40-600 Hz,
  4 Hz lines, 2 kHz), independent or mixed axes, each estimated as the loop estimates a play (Welch, Hann, half
  overlap): the RMS dB error of a line over ``noise_rms_db`` (the lines away from the band's two edges, which
  the frames' blend smooths), and of a band mean over its floor (:mod:`microvib.disturbance.spectral_bias`), for
  the drive drawn as it was before this change (unit phasors of random phase) and as it is (Gaussian lines).
* **A 0.3 dB bias.** A linear machine (six drives mixed by a matrix the model knows) whose measured wrench
  passes a smooth gain ripple of 0.3 dB RMS on every axis that the model does not know; a flat target at
  20-600 Hz in 2 Hz lines, 30 s plays at full level, for ``SEEDS`` seeds of the drive: each play's largest
  line RMS against 1.25 times a line's floor, the bias test's verdict, the bias it estimates per axis, and why
  the test stopped.

Usage::

    python docs/by-hand/random_floor.py
"""

from __future__ import annotations

import sys
import types
from importlib import resources
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tests"))

from test_random_statistics import _phasor_drive, _Rippled, _scatter, _target  # noqa: E402

from microvib.disturbance.spectral_target import SpectralTarget  # noqa: E402
from microvib.files.rig_file import load_rig  # noqa: E402
from microvib.loop.random_control import RandomControl, RandomSettings  # noqa: E402
from microvib.loop.results import Observer  # noqa: E402
from microvib.machine.limits import PlayLimits  # noqa: E402
from microvib.planning.random_drive import synthesize  # noqa: E402

PLAYS, SEEDS = 40, range(11, 19)


def floor_table():
    print("| axes | drive | a line's scatter / noise_rms_db | a band mean's / its floor | T / B | plays with a false bias |")
    print("|---|---|---|---|---|---|")
    for mixed in (False, True):
        lines, inside, S = _target(mixed)
        for name, make in (("unit phasors (before)", lambda s: _phasor_drive(S, 20.0, s)),
                           ("Gaussian lines (now)", lambda s: synthesize(S, sample_rate=2000.0, resolution=4.0,
                                                                        duration=20.0, seed=s, crest=10.0).drive)):
            line, band, T, alarms = _scatter([make(s) for s in range(PLAYS)], lines, inside, S)
            print(f"| {'mixed' if mixed else 'independent'} | {name} | {line:.3f} | {band:.3f} | {T:.3f} | "
                  f"{alarms} of {PLAYS} |")


def bias_table():
    rig = load_rig(resources.files("microvib.data").joinpath("example_rig.toml")).rig
    machine, fs = rig.machine, 2000.0
    A = np.eye(6) + 0.2 * np.random.default_rng(5).standard_normal((6, 6))
    player = _Rippled(A, 0.3, 160.0)
    f = np.arange(20.0, 601.0, 2.0)
    target = SpectralTarget(f, np.broadcast_to(np.eye(6) * 1e-4, (f.size, 6, 6)).astype(complex))
    print(f"\ntrue bias {np.sqrt(np.mean(player.gain_db(f) ** 2)):.3f} dB RMS on every axis\n")
    print("| seed | play | largest line RMS / floor | biased axes | bias per axis, mean (largest) [dB] | stopped |")
    print("|---|---|---|---|---|---|")
    for seed in SEEDS:
        limits = PlayLimits.declared_by(machine, "the rig")
        loop = types.SimpleNamespace(settings=types.SimpleNamespace(sample_rate=fs), player=player,
                                     progress=lambda m: None, observer=Observer(), model=machine, limits=limits,
                                     check_play=lambda t, d, what: limits.check(machine, t, d, what=what),
                                     clipped_note=lambda: 0)
        control = RandomControl(loop, target, RandomSettings(play_duration=30.0, levels_db=(), seed=seed),
                                lambda q: np.broadcast_to(A, (np.size(q), 6, 6)), machine)
        plays = []
        stopped = control.run(plays)
        for p in plays:
            e = p.errors
            each = list(e["bias_rms_db_axes"].values())
            print(f"| {seed} | {p.index} | {e['rms_db'] / e['noise_rms_db']:.2f} | {', '.join(e['biased_axes']) or '-'}"
                  f" | {np.mean(each):.3f} ({max(each):.3f}) | {stopped.split(':')[0] if p is plays[-1] else ''} |")


if __name__ == "__main__":
    floor_table()
    bias_table()
