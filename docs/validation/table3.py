"""Table 3 (python docs/validation/table3.py OUT): the default model's normal modes, microvib and the MuJoCo
engine, beside the paper's theoretical and NASTRAN rows; writes OUT/table3.md."""

import sys
from pathlib import Path

import numpy as np

from microvib import load_model
from microvib.errors import EngineMissing
from microvib.mechanics.modes import PAPER_NASTRAN_HZ, PAPER_THEORETICAL_HZ, normal_modes

if __name__ == "__main__":
    out = Path(sys.argv[1] if len(sys.argv) > 1 else ".")
    model = load_model().simulator
    ours = normal_modes(model)
    rows = [("microvib [Hz]", ours.frequencies_hz)]
    try:
        from microvib.machine.engine import engine_modes
        engine = engine_modes(model)
        rows.append(("MuJoCo engine [Hz]", engine.frequencies_hz))
        engine_line = (f"The engine agrees with our model to "
                       f"{np.max(np.abs(engine.frequencies_hz / ours.frequencies_hz - 1)):.1e} relative.")
    except EngineMissing:
        engine_line = "The MuJoCo engine was not installed when these docs were built."
    rows += [("paper, theory [Hz]", np.array(PAPER_THEORETICAL_HZ)), ("paper, NASTRAN [Hz]", np.array(PAPER_NASTRAN_HZ))]
    lines = ["| | " + " | ".join(f"f{i + 1}" for i in range(6)) + " |", "|---" * 7 + "|",
             "| mode | " + " | ".join(ours.mode_names) + " |"]
    lines += [f"| {name} | " + " | ".join(f"{v:.4g}" for v in values) + " |" for name, values in rows]
    worst = np.max(np.abs(ours.frequencies_hz / np.array(PAPER_THEORETICAL_HZ) - 1))
    lines += ["", f"All six lie within {100 * worst:.2f} % of the paper's theoretical row. {engine_line}"]
    (out / "table3.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
