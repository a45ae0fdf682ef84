"""Figures of a random test: each axis' ASD against its target and bands, and the coherences between axes."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from ..disturbance.spectral_target import coherence_of
from ..disturbance.targets import CHANNELS, UNITS


def asd_figure(comparison, *, warning_db: float = 3.0, abort_db: float = 6.0, title: str = "") -> Figure:
    """Six log-log panels: the target ASD, its warning and abort bands, the measured ASD, and the band the
    averaging alone allows (:class:`~microvib.disturbance.cross_spectra.SpectralComparison`)."""
    fig = Figure(figsize=(12, 8))
    axes = fig.subplots(3, 2, sharex=True).T.ravel()
    f = comparison.frequencies
    t = np.real(np.diagonal(comparison.target, axis1=1, axis2=2))
    m = np.real(np.diagonal(comparison.measured, axis1=1, axis2=2))
    low, high = comparison.summary()["band_db"]
    for c, ax in enumerate(axes):
        if not np.any(t[:, c] > 0):
            ax.text(0.5, 0.5, "no target on this axis", transform=ax.transAxes, ha="center")
            ax.set_ylabel(f"{CHANNELS[c]} ASD [{UNITS[c]}$^2$/Hz]")
            continue
        on = t[:, c] > 0
        for db, style, label in ((abort_db, ":", f"abort +-{abort_db:g} dB"), (warning_db, "--",
                                                                               f"warning +-{warning_db:g} dB")):
            for sign in (1, -1):
                ax.loglog(f[on], t[on, c] * 10 ** (sign * db / 10), "k" + style, lw=0.8,
                          label=label if sign == 1 else None)
        ax.fill_between(f[on], t[on, c] * 10 ** (low / 10), t[on, c] * 10 ** (high / 10), color="0.8",
                        label="the averaging alone")
        ax.loglog(f[on], t[on, c], "k", lw=1.2, label="target")
        ax.loglog(f, np.maximum(m[:, c], np.finfo(float).tiny), "C0", lw=0.8, label="measured")
        ax.set_ylabel(f"{CHANNELS[c]} ASD [{UNITS[c]}$^2$/Hz]")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7, loc="lower left")
    axes[2].set_xlabel("frequency [Hz]"), axes[5].set_xlabel("frequency [Hz]")
    fig.suptitle(title or f"ASD per axis ({comparison.dof:.0f} degrees of freedom)")
    fig.tight_layout()
    return fig


def coherence_figure(comparison, *, pairs_shown: int = 6) -> Figure:
    """The coherence of the axis pairs with the largest target coherence (or error), target against measured."""
    g_t, g_m = coherence_of(comparison.target), coherence_of(comparison.measured)
    active = comparison.active
    pairs = [(i, j) for i in range(6) for j in range(i + 1, 6) if active[i] and active[j]]
    pairs.sort(key=lambda p: -max(np.max(g_t[:, p[0], p[1]]), np.max(np.abs(g_m - g_t)[:, p[0], p[1]])))
    pairs = pairs[:pairs_shown]
    fig = Figure(figsize=(12, 2.2 * max(1, (len(pairs) + 1) // 2) + 0.6))
    if not pairs:
        ax = fig.subplots()
        ax.text(0.5, 0.5, "fewer than two axes have a target", transform=ax.transAxes, ha="center")
        return fig
    axes = np.atleast_1d(fig.subplots((len(pairs) + 1) // 2, 2, sharex=True, squeeze=False).ravel())
    f = comparison.frequencies
    for ax, (i, j) in zip(axes, pairs):
        ax.semilogx(f, g_t[:, i, j], "k", lw=1.2, label="target")
        ax.semilogx(f, g_m[:, i, j], "C0", lw=0.8, label="measured")
        ax.set_ylim(-0.02, 1.02)
        ax.set_ylabel(f"$\\gamma^2$ {CHANNELS[i]}-{CHANNELS[j]}")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7, loc="upper right")
    for ax in axes[len(pairs):]:
        ax.set_visible(False)
    axes[-1].set_xlabel("frequency [Hz]")
    fig.suptitle("coherence between axes (ordinary, magnitude-squared)")
    fig.tight_layout()
    return fig
