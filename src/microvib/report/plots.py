"""Figures (matplotlib). Each function returns a Figure and never calls ``plt.show()``.

Plotting is at the edge: the physics modules never import this one.
"""

from __future__ import annotations

import io

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from ..mechanics.kinematics import platform_kinematics
from ..mechanics.model import Simulator
from ..disturbance.targets import CHANNELS, UNITS


def png_bytes(fig: Figure, dpi: int = 90) -> bytes:
    """``fig`` as a PNG image."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


def _legs_3d(ax, model: Simulator, pose=None, color="C0", alpha=1.0, label=None):
    kin = platform_kinematics(model, np.zeros(6) if pose is None else pose)
    top, base = kin.joints[0], model.base_joints
    ring = np.vstack([top, top[:1]])
    ax.plot(ring[:, 0], ring[:, 1], ring[:, 2], color=color, alpha=alpha, lw=2, label=label)
    bring = np.vstack([base, base[:1]])
    ax.plot(bring[:, 0], bring[:, 1], bring[:, 2], color="0.4", alpha=alpha, lw=1.5)
    for i in range(6):
        ax.plot(*np.column_stack([base[i], top[i]]), color=color, alpha=alpha, lw=1.2)
    return kin


def geometry_figure(model: Simulator) -> Figure:
    """Isometric and top views of the simulator with leg numbers (the paper's Figure 4)."""
    fig = Figure(figsize=(11, 5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    kin = _legs_3d(ax, model)
    ax.set_title("isometric view")
    ax.set_xlabel("x [m]"), ax.set_ylabel("y [m]"), ax.set_zlabel("z [m]")
    ax.set_box_aspect((1, 1, 0.7))
    top = fig.add_subplot(1, 2, 2)
    base, plat = model.base_joints, kin.joints[0]
    for i in range(6):
        top.plot([base[i, 0], plat[i, 0]], [base[i, 1], plat[i, 1]], color="C0")
        top.annotate(f"B{i + 1}", base[i, :2], textcoords="offset points", xytext=(4, 4), color="0.3")
        top.annotate(f"P{i + 1}", plat[i, :2], textcoords="offset points", xytext=(4, -10), color="C0")
    top.plot(*np.vstack([base, base[:1]])[:, :2].T, color="0.4", lw=1.5, label="base joints")
    top.plot(*np.vstack([plat, plat[:1]])[:, :2].T, color="C0", lw=2, label="platform joints")
    top.set_aspect("equal")
    top.set_title("top view")
    top.set_xlabel("x [m]"), top.set_ylabel("y [m]")
    top.legend(loc="lower left", fontsize=8)
    fig.tight_layout()
    return fig


def mode_shapes_figure(model: Simulator, modes, translation: float = 0.04, rotation: float = 0.3) -> Figure:
    """The six mode shapes as deformed platform and legs over the nominal (the paper's Figure 7)."""
    fig = Figure(figsize=(12, 7))
    for j in range(6):
        ax = fig.add_subplot(2, 3, j + 1, projection="3d")
        _legs_3d(ax, model, color="0.7", alpha=0.6)
        shape = modes.mode_shapes[:, j]
        exaggerate = np.array([translation] * 3 + [rotation] * 3)
        _legs_3d(ax, model, pose=exaggerate * shape / np.max(np.abs(shape)), color="C3", label="deformed")
        ax.set_title(f"mode {j + 1}: {modes.mode_names[j]}, {modes.frequencies_hz[j]:.2f} Hz", fontsize=9)
        ax.set_axis_off()
        ax.set_box_aspect((1, 1, 0.7))
    fig.suptitle(f"mode shapes, exaggerated: a unit entry drawn as {translation:g} m or {rotation:g} rad")
    fig.tight_layout()
    return fig


def time_domain_figure(time, series: dict, window=None, reference: str | None = None) -> Figure:
    """Six channels in the time domain, one line per entry of ``series`` (the paper's Figure 10); with
    ``reference`` (a key of ``series``), each other entry's difference from it in a panel beneath, where
    curves that lie on each other would hide it.

    Parameters
    ----------
    series : dict[str, ndarray (n, 6)]
        Label -> wrench.
    window : (float, float), optional
        Time span shown. [s]
    reference : str, optional
    """
    fig = Figure(figsize=(12, 10 if reference else 8))
    rows = 3
    grid = fig.add_gridspec(2 * rows if reference else rows, 2, height_ratios=[3, 1.3] * rows if reference else None)
    keep = slice(None) if window is None else (time >= window[0]) & (time <= window[1])
    styles = ["-", "--", ":"]
    axes, diffs = [], []
    for c in range(6):
        col, row = c // 3, c % 3
        ax = fig.add_subplot(grid[2 * row if reference else row, col])
        axes.append(ax)
        for k, (label, w) in enumerate(series.items()):
            ax.plot(time[keep], w[keep, c], styles[k % 3], lw=1.2, label=label)
        ax.set_ylabel(f"{CHANNELS[c]} [{UNITS[c]}]")
        ax.grid(alpha=0.3)
        if reference:
            dx = fig.add_subplot(grid[2 * row + 1, col], sharex=ax)
            diffs.append(dx)
            base = series[reference][keep, c]
            for k, (label, w) in enumerate(series.items()):
                if label != reference:
                    dx.plot(time[keep], w[keep, c] - base, color=f"C{k}", lw=0.8, label=f"{label} - {reference}")
            dx.set_ylabel(f"diff. [{UNITS[c]}]", fontsize=8)
            dx.grid(alpha=0.3)
            dx.ticklabel_format(axis="y", style="sci", scilimits=(-2, 2))
    bottom = diffs if reference else axes
    bottom[2].set_xlabel("time [s]"), bottom[5].set_xlabel("time [s]")
    axes[0].legend(fontsize=8, loc="upper right")
    if diffs:
        diffs[0].legend(fontsize=7, loc="upper right")
    fig.suptitle("base wrench on the mount, time domain" + (f" (beneath each: the difference from the {reference})"
                                                             if reference else ""))
    fig.tight_layout()
    return fig


def frequency_domain_figure(spectra: dict, target=None, fmax: float = 300.0) -> Figure:
    """Six amplitude spectra (the paper's Figure 11); the target tones as markers.

    Parameters
    ----------
    spectra : dict[str, (freqs (m,), amplitude (m, 6))]
    target : ToneTable, optional
    """
    fig = Figure(figsize=(12, 8))
    axes = fig.subplots(3, 2, sharex=True).T.ravel()
    for c, ax in enumerate(axes):
        for k, (label, (f, a)) in enumerate(spectra.items()):
            keep = f <= fmax
            ax.semilogy(f[keep], np.maximum(a[keep, c], 1e-12), lw=1.0, label=label, alpha=0.9 - 0.2 * k)
        if target is not None:
            nz = target.amplitudes[:, c] > 0
            ax.plot(target.frequencies[nz], target.amplitudes[nz, c], "kx", ms=8, label="target tones")
        ax.set_ylabel(f"|{CHANNELS[c]}| [{UNITS[c]}]")
        ax.set_ylim(1e-9, 10)
        ax.grid(alpha=0.3)
    return _finish_six(fig, axes, "frequency [Hz]", "lower right",
                       "base wrench on the mount, amplitude spectrum (Hann window, steady part)")


def _finish_six(fig, axes, xlabel: str, legend_loc: str, title: str) -> Figure:
    """Label the bottom axes of a 3 x 2 channel grid, put the legend on the first, title and lay out."""
    axes[2].set_xlabel(xlabel), axes[5].set_xlabel(xlabel)
    axes[0].legend(fontsize=8, loc=legend_loc)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def legs_figure(time, forces, strokes) -> Figure:
    """Leg force and stroke signals with their peaks."""
    fig = Figure(figsize=(12, 6))
    ax_f, ax_s = fig.subplots(2, 1, sharex=True)
    styles = ["-", "--", "-.", ":", (0, (5, 1, 1, 1)), (0, (1, 1))]
    colors = ["C0", "C1", "C2", "C3", "C4", "C5"]
    for i in range(6):                         # a colour and a dash pattern each: told apart in grey too
        ax_f.plot(time, forces[:, i], lw=1.0, ls=styles[i], color=colors[i],
                  label=f"leg {i + 1} (peak {np.abs(forces[:, i]).max():.3g} N)")
        ax_s.plot(time, 1e6 * strokes[:, i], lw=1.0, ls=styles[i], color=colors[i],
                  label=f"leg {i + 1} (peak {1e6 * np.abs(strokes[:, i]).max():.3g} µm)")
    ax_f.set_ylabel("leg force [N]"), ax_s.set_ylabel("stroke [µm]"), ax_s.set_xlabel("time [s]")
    for ax in (ax_f, ax_s):
        ax.legend(fontsize=7, ncol=3, loc="upper right")
        ax.grid(alpha=0.3)
    fig.suptitle("planned drive: leg forces and strokes")
    fig.tight_layout()
    return fig


def plate_layout_figure(plate) -> Figure:
    """Top view of a four-sensor force plate: sensors, channel directions and signs, {K}, {B} and O."""
    fig = Figure(figsize=(7.5, 6))
    ax = fig.subplots()
    a, b = plate.sensor_offset_x, plate.sensor_offset_y
    corners = {1: (a, b), 2: (-a, b), 3: (-a, -b), 4: (a, -b)}
    ax.add_patch(Rectangle((-1.35 * a, -1.25 * b), 2.7 * a, 2.5 * b, fill=False, lw=1.5))
    arrow = dict(arrowprops=dict(arrowstyle="->", lw=1.4), annotation_clip=False)
    for i, (x, y) in corners.items():
        ax.plot(x, y, "ko", ms=14, mfc="0.85")
        ax.text(x, y, str(i), ha="center", va="center", fontsize=11, weight="bold")
        ax.annotate("", (x + 0.28 * a, y), (x + 0.1 * a, y), **arrow)
        ax.annotate("", (x, y + 0.2 * b), (x, y + 0.07 * b), **arrow)
        ax.text(x + 0.3 * a, y - 0.07 * b, "fx" + ("12" if i in (1, 2) else "34"), fontsize=8)
        ax.text(x + 0.03 * a, y + 0.22 * b, "fy" + ("14" if i in (1, 4) else "23"), fontsize=8)
        ax.text(x - 0.45 * a, y - 0.16 * b, f"fz{i} (down, into the page)", fontsize=7, color="0.3")
    ax.annotate("", (0.5 * a, 0), (0, 0), **arrow)
    ax.annotate("", (0, 0.45 * b), (0, 0), **arrow)
    ax.text(0.52 * a, -0.06 * b, "$x_K$"), ax.text(0.03 * a, 0.46 * b, "$y_K$")
    ax.text(-0.62 * a, 0.05 * b, "$z_K$ down", fontsize=8)
    R = plate.rotation_kb
    o = np.array([plate.mount_x, plate.mount_y])
    for k, name in ((0, "$x_B$"), (1, "$y_B$")):
        d = 0.35 * min(a, b) * R[:2, k] / max(np.linalg.norm(R[:2, k]), 1e-12)
        ax.annotate("", tuple(o + d), tuple(o), arrowprops=dict(arrowstyle="->", lw=1.4, color="C3"))
        ax.text(*(o + 1.15 * d), name, color="C3")
    ax.plot(*o, "s", color="C3", ms=7)
    ax.text(o[0] - 0.62 * a, o[1] - 0.1 * b, "O ($z_B$ up)", color="C3", fontsize=9)
    ax.set_title(f"force plate, top view: a = {a:g} m, b = {b:g} m, sensor plane {plate.sensor_depth:g} m "
                 "below the top\nchannels: forces on the plate, positive along $x_K$, $y_K$, $z_K$", fontsize=9)
    ax.set_aspect("equal")
    ax.set_xlim(-1.6 * a, 1.6 * a), ax.set_ylim(-1.4 * b, 1.5 * b)
    ax.axis("off")
    fig.tight_layout()
    return fig


def convergence_figure(errors, tolerance: float, ylabel: str, phases=None, phase_tolerance: float | None = None,
                       noise=None, kinds=None) -> Figure:
    """A loop's error per play (log scale) against its tolerance; with ``phases`` [deg] a second panel of the
    phase error against ``phase_tolerance``; ``noise`` the measurement's noise on the same scale, ``kinds`` each
    play's kind (plan, step, step back, design plan) as its marker's label."""
    panels = 2 if phases is not None else 1
    fig = Figure(figsize=(6.5, 3.2 * panels))
    axes = np.atleast_1d(fig.subplots(panels, 1, sharex=True))
    plays = np.arange(1, len(errors) + 1)
    unit = "%"
    series = [(axes[0], errors, tolerance, ylabel, unit)]
    if phases is not None:
        series.append((axes[1], phases, phase_tolerance, "largest phase error [deg]", "deg"))
    for ax, values, tol, label, u in series:
        ax.semilogy(plays, np.maximum(values, 1e-6), "o-", label="measured")
        if tol is not None:
            ax.axhline(tol, color="C3", ls="--", label=f"tolerance {tol:g} {u}")
        if noise is not None and u == "%":
            ax.semilogy(plays, np.maximum(noise, 1e-6), "s:", color="0.5", ms=4, label="the noise alone")
        if kinds is not None:
            for x, y, kind in zip(plays, values, kinds):
                ax.annotate(kind, (x, max(y, 1e-6)), textcoords="offset points", xytext=(4, 4), fontsize=7)
        ax.set_ylabel(label)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    axes[-1].set_xlabel("play"), axes[-1].set_xticks(plays)
    fig.tight_layout()
    return fig


def frf_comparison_figure(frequencies, measured, models: dict, band=None, units: str = "N/N, N m/N",
                          elements: int = 6) -> Figure:
    """The identified response against models', magnitude and phase, for the elements that matter.

    For each wrench channel, its largest element (the leg that drives it most, by the RMS over
    ``frequencies``, the lines where it was identified: a hexapod's legs all push each axis, so the diagonal
    is not where the response is) gets a magnitude panel and a phase panel (unwrapped), ``band`` (the fitted
    lines) shaded.

    Parameters
    ----------
    frequencies : ndarray (f,)
        [Hz]
    measured : ndarray (f, 6, 6)
    models : dict[str, ndarray (f, 6, 6)]
    band : (float, float), optional
        [Hz]
    units : str
        Of the response's entries.
    """
    from matplotlib.ticker import FormatStrFormatter, NullFormatter, ScalarFormatter
    size = np.sqrt(np.mean(np.abs(measured) ** 2, axis=0))            # (6 channels, 6 legs)
    picks = [(c, int(np.argmax(size[c]))) for c in range(6)][:elements]
    fig = Figure(figsize=(12, 2.4 * len(picks)))
    grid = fig.subplots(len(picks), 2, sharex=True, squeeze=False)
    for row, (c, leg) in enumerate(picks):
        mag, ph = grid[row]
        mag.loglog(frequencies, np.abs(measured[:, c, leg]), "k.", ms=2.5, label="identified")
        reference = np.unwrap(np.angle(measured[:, c, leg]))
        turns = 2 * np.pi * np.round(np.median(reference) / (2 * np.pi))
        ph.semilogx(frequencies, np.degrees(reference - turns), "k.", ms=2.5)
        for k, (name, H) in enumerate(models.items()):
            mag.loglog(frequencies, np.abs(H[:, c, leg]), color=f"C{k}", lw=1.0, label=name)
            phase = np.unwrap(np.angle(H[:, c, leg]))
            phase -= 2 * np.pi * np.round(np.median(phase - reference) / (2 * np.pi)) + turns
            ph.semilogx(frequencies, np.degrees(phase), color=f"C{k}", lw=1.0)
        for ax in (mag, ph):
            if band is not None:
                ax.axvspan(max(band[0], frequencies[0]), min(band[1], frequencies[-1]), color="C2", alpha=0.08,
                           label="fitted lines" if ax is mag else None)
            ax.grid(True, which="both", alpha=0.3)
            ax.set_xlim(frequencies[0], frequencies[-1])
            ax.xaxis.set_major_formatter(ScalarFormatter()), ax.xaxis.set_minor_formatter(NullFormatter())
        mag.yaxis.set_major_formatter(FormatStrFormatter("%.3g"))
        mag.yaxis.set_minor_formatter(FormatStrFormatter("%.3g"))
        mag.tick_params(axis="y", which="minor", labelsize=7)
        unit = UNITS[c] + ("/N" if "N/N" in units else "/V")
        mag.set_ylabel(f"|{CHANNELS[c]} / leg {leg + 1}| [{unit}]", fontsize=8)
        ph.set_ylabel(f"phase of {CHANNELS[c]} / leg {leg + 1} [deg]", fontsize=8)
    grid[0, 0].legend(fontsize=7, loc="lower right")
    grid[-1, 0].set_xlabel("frequency [Hz]"), grid[-1, 1].set_xlabel("frequency [Hz]")
    fig.suptitle("the response from drive to measured wrench, each channel's largest element: identified and "
                 "modelled")
    fig.tight_layout()
    return fig


def series_error_figure(comparison) -> Figure:
    """A time series against its reference: ``|R|`` and the error ``|R - Y|`` per channel, amplitude spectra
    over the compared band (a :class:`~microvib.disturbance.spectrum.SeriesComparison`)."""
    fig = Figure(figsize=(12, 8))
    axes = fig.subplots(3, 2, sharex=True).T.ravel()
    f = comparison.frequencies
    for c, ax in enumerate(axes):
        if np.any(comparison.target_amplitude[:, c] > 0):
            ax.semilogy(f, np.maximum(comparison.target_amplitude[:, c], 1e-12), lw=0.8, color="0.5",
                        label="target")
        ax.semilogy(f, np.maximum(comparison.error_amplitude[:, c], 1e-12), lw=0.8, color="C3",
                    label="error |target - measured|")
        e = comparison.rms_error_pct[c]
        ax.set_title(f"{CHANNELS[c]}: RMS error {e:.3g} %, TRAC {comparison.trac[c]:.6f}" if np.isfinite(e)
                     else f"{CHANNELS[c]}: no target", fontsize=9)
        ax.set_ylabel(f"[{UNITS[c]}]")
        ax.grid(alpha=0.3)
    return _finish_six(fig, axes, "frequency [Hz]", "lower right",
                       f"time series against its target, {comparison.band[0]:.4g}-{comparison.band[1]:.4g} Hz")


def order_tracking_figure(comparison) -> Figure:
    """Each wheel order's amplitude error against speed, one panel per channel with a target (an
    :class:`~microvib.disturbance.order_tracking.OrderComparison`)."""
    fig = Figure(figsize=(12, 8))
    axes = fig.subplots(3, 2, sharex=True).T.ravel()
    rpm = comparison.speed * 60 / (2 * np.pi)
    amp = comparison.amplitude_error_pct
    for c, ax in enumerate(axes):
        for j, h in enumerate(comparison.orders):
            if np.any(np.isfinite(amp[:, j, c])):
                ax.plot(rpm, amp[:, j, c], ".-", lw=0.8, label=f"order {h:g}")
        if ax.lines:
            ax.legend(fontsize=7, loc="upper right")
        else:
            ax.text(0.5, 0.5, "no target on this channel", transform=ax.transAxes, ha="center", color="0.4")
        ax.axhline(0.0, color="0.5", lw=0.6)
        ax.set_ylabel(f"{CHANNELS[c]} amplitude error [%]")
        ax.grid(alpha=0.3)
    axes[2].set_xlabel("wheel speed [rpm]"), axes[5].set_xlabel("wheel speed [rpm]")
    fig.suptitle("order tracking: each harmonic's amplitude error against wheel speed")
    fig.tight_layout()
    return fig
