"""A study's figures: a figure's distribution over the machines, and a figure against swept keys."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure


def distribution_figure(values, name: str) -> Figure:
    """Histogram and empirical CDF of ``values`` (the finite ones), P50/P95/P99 marked."""
    v = np.sort(np.asarray(values, dtype=float)[np.isfinite(values)])
    fig = Figure(figsize=(10, 3.4))
    hist, cdf = fig.subplots(1, 2)
    hist.hist(v, bins=min(40, max(5, v.size // 5)), color="C0", alpha=0.8)
    hist.set_xlabel(name), hist.set_ylabel("machines")
    cdf.step(v, np.arange(1, v.size + 1) / v.size, where="post", color="C0")
    cdf.set_xlabel(name), cdf.set_ylabel("fraction of machines at or below")
    for p, style in ((50, "-"), (95, "--"), (99, ":")):
        x = np.percentile(v, p)
        for ax in (hist, cdf):
            ax.axvline(x, color="k", ls=style, lw=1, label=f"P{p} {x:.4g}")
    cdf.legend(fontsize=8, loc="lower right")
    for ax in (hist, cdf):
        ax.grid(alpha=0.3)
    fig.suptitle(f"{name} over {v.size} machines")
    fig.tight_layout()
    return fig


def sweep_figure(keys: dict, values, name: str) -> Figure:
    """``values`` against the first swept key, one line per value of the second (if any)."""
    names = list(keys)
    x = keys[names[0]]
    fig = Figure(figsize=(7, 4))
    ax = fig.subplots()
    if len(names) == 1:
        order = np.argsort(x)
        ax.plot(x[order], np.asarray(values)[order], "o-")
    else:
        other = keys[names[1]]
        for level in np.unique(other):
            sel = other == level
            order = np.argsort(x[sel])
            ax.plot(x[sel][order], np.asarray(values)[sel][order], "o-", label=f"{names[1]} = {level:g}")
        ax.legend(fontsize=8)
    ax.set_xlabel(names[0]), ax.set_ylabel(name)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig
