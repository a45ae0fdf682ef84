"""The streaming player's abort record: faults rehearsed on ``microvib rig serve``, each play watched as it
streams.

Measured by hand (a minute). A real subprocess behind the streaming protocol, the example rig in it:

* a random play (the plateau target of the tests, 6 s at 10 kHz, blocks of 0.125 s) whose amplifiers triple
  their gain at 3.0 s (``--gain-step 3@3.0``);
* the same play with the program going silent at 2.0 s (``--stall-after 2``, stall time 1.5 s);
* a tone campaign (the example tones) whose play 2 triples its gain at 0.3 s (blocks of 0.1 s);

For each: what aborted it, when the first measured block holding the fault arrived, where the drive ended,
and the drive's last samples against its level before the ramp. Usage::

    python docs/by-hand/stream_aborts.py
"""

from __future__ import annotations

import json
import shlex
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tests"))

from test_streaming_player import RIG, _random_control, _serve  # noqa: E402

from microvib.files.rig_file import load_rig  # noqa: E402
from microvib.files.stream_player import StreamCommandPlayer  # noqa: E402
from microvib.loop.random_control import RandomSettings  # noqa: E402


def random_case(options, stall, fault_at):
    rig = load_rig(RIG).rig
    s = RandomSettings(play_duration=6.0, levels_db=(), full_level_plays=1, ramp=0.25, shutdown=0.1)
    control = _random_control(StreamCommandPlayer(_serve(*options), stall=stall), rig, s)
    plays = []
    control.run(plays)
    (p,) = plays
    tail = np.max(np.abs(p.drive[-5:])) / np.max(np.abs(p.drive[-int(s.shutdown * 1e4) - 500:-int(s.shutdown * 1e4)]))
    print(f"| random, {' '.join(options)} | {p.aborted[:150]} | fault at {fault_at:g} s | drive ended at "
          f"{p.time[-1]:.3f} s | last samples {tail:.1e} of the level before the ramp | {p.measured.shape[0]} samples "
          "kept |")


def tone_case():
    out = Path(tempfile.mkdtemp()) / "c"
    tones = str(Path(RIG).with_name("example_tones.csv"))
    serve = shlex.join(_serve("--gain-step", "3@0.3", "--fault-in", "play 2"))
    subprocess.run([sys.executable, "-c", "from microvib.cli import main; main()", "campaign", "--target", tones,
                    "--measurement", RIG, "--iterations", "3", "--player-stream", serve, "--out", str(out)],
                   capture_output=True, text=True, timeout=600)
    summary = json.loads((out / "summary.json").read_text())
    play = next(p for p in summary["plays"] if p.get("aborted"))
    print(f"| tones, play 2 --gain-step 3@0.3 | {play['aborted'][:150]} | fault at 0.3 s | drive ended at "
          f"{play['duration_s']:.3f} s | | the campaign: {summary['stopped'][:80]} |")


if __name__ == "__main__":
    print("| case | what stopped it | the fault | the drive | its end | kept |")
    print("|---|---|---|---|---|---|")
    random_case(["--gain-step", "3@3.0"], 20.0, 3.0)
    random_case(["--stall-after", "2.0"], 1.5, 2.0)
    tone_case()
