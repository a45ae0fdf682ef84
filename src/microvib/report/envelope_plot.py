"""The envelope as a shaker's datasheet draws it: log-log, one panel per axis, the binding limit shaded."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from ..disturbance.targets import CHANNELS, UNITS

#: Each limit's shade under the curve, as datasheets colour the stroke, force, current and voltage regions.
LIMIT_COLOURS = {"stroke": "C0", "force": "C1", "current": "C2", "voltage": "C3"}


def envelope_figure(env, content=None, margin=None, title: str = "performance envelope") -> Figure:
    """Six log-log panels of :class:`~microvib.planning.envelope.Envelope`; ``content`` the target's lines.

    Parameters
    ----------
    env : Envelope
    content : list of (frequency [Hz], axis, amplitude, what), optional
        :func:`~microvib.planning.envelope.target_content`.
    margin : Margin, optional
        Told in the title.
    """
    fig = Figure(figsize=(12, 8))
    axes = fig.subplots(3, 2, sharex=True).T.ravel()
    f = env.frequency_hz
    for c, ax in enumerate(axes):
        amp = env.amplitude[:, c]
        finite = np.isfinite(amp)
        if not finite.any():
            ax.text(0.5, 0.5, "no limit binds", transform=ax.transAxes, ha="center")
        else:
            floor = np.nanmin(amp[finite]) / 100
            ax.loglog(f[finite], amp[finite], "k", lw=1.5)
            for name, colour in LIMIT_COLOURS.items():
                where = env.binding[:, c] == name
                if where.any():
                    ax.fill_between(f, floor, np.where(finite, amp, floor), where=where, color=colour, alpha=0.25,
                                    step=None, label=f"{name} binds", interpolate=True)
            ax.set_ylim(bottom=floor)
        if content:
            rows = [(fk, a, what) for fk, axis, a, what in content if axis == CHANNELS[c]]
            lines = [(fk, a) for fk, a, w in rows if w == "random"]
            if lines:
                fk, a = np.array(lines).T
                ax.loglog(fk, a, "k", lw=0.8, label="random target: the sine of each line's power")
            for what, marker in (("tone", "x"), ("harmonic", ".")):
                pts = [(fk, a) for fk, a, w in rows if w == what]
                if pts:
                    fk, a = np.array(pts).T
                    ax.loglog(fk, a, "k" + marker, ms=7 if marker == "x" else 3,
                              label="target tones" if what == "tone" else "target harmonics over the run-up")
        ax.set_ylabel(f"{CHANNELS[c]} amplitude [{UNITS[c]}]")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7, loc="lower right")
    axes[2].set_xlabel("frequency [Hz]"), axes[5].set_xlabel("frequency [Hz]")
    if margin is not None and np.isfinite(margin.factor):
        title += (f"; target margin {margin.factor:.3g} ({margin.limit}, leg {margin.leg}, "
                  f"{margin.frequency_hz:.4g} Hz)")
    fig.suptitle(title + " - each axis alone, steady sine")
    fig.tight_layout()
    return fig
