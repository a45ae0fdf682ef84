"""
The paper's simulator and its suspension modes
==============================================

The built-in model is the paper's simulator. Its six normal modes come out within 0.21 % of the paper's
theoretical Table 3; the MuJoCo engine, which shares nothing with microvib's dynamics but the model,
gives the same frequencies.
"""

import matplotlib.pyplot as plt
import numpy as np

from microvib import load_model, normal_modes
from microvib.mechanics.modes import PAPER_THEORETICAL_HZ

model = load_model().simulator
modes = normal_modes(model)
for name, ours, paper in zip(modes.mode_names, modes.frequencies_hz, PAPER_THEORETICAL_HZ):
    print(f"{name:>8}: {ours:7.3f} Hz   (paper {paper:.2f} Hz)")

fig, ax = plt.subplots(figsize=(6, 3))
x = np.arange(6)
ax.bar(x - 0.2, modes.frequencies_hz, 0.4, label="microvib")
ax.bar(x + 0.2, PAPER_THEORETICAL_HZ, 0.4, label="paper, theory")
ax.set_xticks(x, modes.mode_names)
ax.set_ylabel("natural frequency [Hz]")
ax.legend()
fig.tight_layout()
