"""
A campaign opened in SDynPy
===========================

A short campaign on the example rig, exported as UFF 58 (``microvib export c --format uff --out x``), then
opened with SDynPy's own readers, not microvib's: the measured wrench of the last play as a
``TimeHistoryArray`` (its coordinates ``1X+ .. 1RZ+``), and the identified response as a
``TransferFunctionArray`` of 36 functions from the legs (nodes 101-106) to the wrench. The plot is what
SDynPy reads: the wrench's spectrum, and one leg's response. SDynPy is GPL-3 and not a dependency of
microvib: the docs and the tests install it to read our files back.
"""

import os
import tempfile
from pathlib import Path

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")      # SDynPy imports Qt; no screen here

import matplotlib.pyplot as plt
import numpy as np
import sdynpy as sdpy
from typer.testing import CliRunner

from microvib.cli import app

work = Path(tempfile.mkdtemp())
run = CliRunner().invoke
campaign = run(app, ["campaign", "--out", str(work / "c"), "--sample-rate", "5000", "--excitation-duration", "2",
                     "--iterations", "2", "--duration", "0.6"])
print(campaign.output.splitlines()[-3])
exported = run(app, ["export", str(work / "c"), "--format", "uff", "--out", str(work / "x")])
print(exported.output)

played = sorted((work / "x").glob("play_*.uff"))[-1]
record = sdpy.data.from_unv(sdpy.uff.readunv(str(played)))       # the six drives and the wrench, together
wrench = record[record.response_coordinate.node == 1]            # the wrench at node 1; the legs are 101-106
print("SDynPy read", type(wrench).__name__, [str(c) for c in wrench.coordinate.flatten()])
response = sdpy.data.from_unv(sdpy.uff.readunv(str(work / "x" / "frf.uff")))
frf = next(f for f in response if type(f).__name__ == "TransferFunctionArray")
print("SDynPy read", type(frf).__name__, "of", frf.size, "functions")

fig, (a, b) = plt.subplots(1, 2, figsize=(9, 3.2))
t = wrench.abscissa[0]
for k in range(3):
    spectrum = 2 * np.abs(np.fft.rfft(wrench.ordinate[k])) / t.size
    a.semilogy(np.fft.rfftfreq(t.size, t[1] - t[0]), spectrum, lw=0.8, label=str(wrench.coordinate.flatten()[k]))
a.set(xlim=(0, 700), xlabel="frequency [Hz]", ylabel="amplitude [N]", title=f"{played.name}, read by SDynPy")
a.legend(fontsize=7)
leg1 = [f for f in frf.flatten() if str(f.coordinate[1]) == "101"]
for f in leg1[:3]:
    b.loglog(f.abscissa, np.abs(f.ordinate), lw=0.8, label=f"{f.coordinate[0]} / {f.coordinate[1]}")
b.set(xlabel="frequency [Hz]", ylabel="|H| [N/N]", title="frf.uff: leg 1 to the forces")
b.legend(fontsize=7)
fig.tight_layout()
plt.show()
