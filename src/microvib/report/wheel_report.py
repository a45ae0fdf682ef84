"""A wheel fit's report: the waterfall with the fitted lines and modes over it, the tables, measured against
modelled spectra (``microvib wheel fit --report``)."""

from __future__ import annotations

import base64
import html

import numpy as np
from matplotlib.figure import Figure

from ..disturbance.wheel_fit import CHANNEL_AXES
from ..disturbance.wheel_ladder import FALSE_CHANNEL, FALSE_HARMONIC
from ..disturbance.wheel_modes import amplification
from .plots import png_bytes

UNIT = {"radial_force": "N", "axial_force": "N", "rocking_moment": "N m", "axial_moment": "N m"}


def waterfall_figure(fit) -> Figure:
    """Campbell diagram of each channel: PSD (log colour) against speed and frequency, with the fitted
    harmonics (lines ``h nu``, dashed) and modes (solid) drawn over it."""
    channels = fit.channels
    fig = Figure(figsize=(5.2 * len(channels), 4.6), constrained_layout=True)
    axes = fig.subplots(1, len(channels), squeeze=False)[0]
    rpm = 60 * fit.speeds_hz
    f = fit.frequency
    inside = (f >= fit.band[0]) & (f <= min(fit.band[1], 1.3 * max(h.order for h in fit.harmonics) * rpm.max() / 60
                                            if fit.harmonics else fit.band[1]))
    for ax, c in zip(axes, channels):
        level = 10 * np.log10(np.maximum(fit.psd[c][:, inside], 1e-30))
        mesh = ax.pcolormesh(f[inside], rpm, level, shading="nearest", cmap="viridis",
                             vmin=np.percentile(level, 5), vmax=level.max())
        for h in fit.harmonics:
            if c in h.coefficient:
                ax.plot(h.order * rpm / 60, rpm, "w--", lw=0.6)
        for m in fit.modes:
            if m.gains.get(c, 0) > 0:
                ax.plot(m.frequency_at(rpm / 60), rpm, "r-", lw=1.0)
        ax.set_xlabel("frequency [Hz]")
        ax.set_ylabel("wheel speed [rpm]")
        ax.set_title(c.replace("_", " "))
        fig.colorbar(mesh, ax=ax, label=f"PSD [dB re 1 {UNIT[c]}^2/Hz]")
    fig.suptitle("waterfall: measured PSD; dashed: fitted harmonics h nu; red: fitted modes")
    return fig


def spectra_figure(fit, picks) -> Figure:
    """Measured PSD against the fitted model (tones as lines of their power, floor as a density) and the
    cumulative RMS of both, at the segments ``picks``."""
    channels = fit.channels
    fig = Figure(figsize=(4.6 * len(channels), 3.2 * len(picks) * 2 / 2 + 1), constrained_layout=True)
    axes = fig.subplots(2 * len(picks), len(channels), squeeze=False)
    f = fit.frequency
    df = f[1] - f[0]
    inside = (f >= fit.band[0]) & (f <= fit.band[1])
    for r, j in enumerate(picks):
        nu = fit.speeds_hz[j]
        for k, c in enumerate(channels):
            n_axes = len(CHANNEL_AXES[c])
            measured = n_axes * fit.psd[c][j]
            model = n_axes * fit.modelled_psd(c, j).copy()
            for h in fit.harmonics:
                if c in h.coefficient:
                    line = int(round(h.order * nu / df))
                    if 0 <= line < f.size:
                        a = h.coefficient[c] * (2 * np.pi * nu) ** 2 * abs(
                            amplification(fit.modes, c, h.order * nu, nu))
                        model[line] += n_axes * a**2 / 2 / df
            ax = axes[2 * r, k]
            ax.semilogy(f[inside], measured[inside], lw=0.6, label="measured")
            ax.semilogy(f[inside], model[inside], lw=0.6, label="model", alpha=0.8)
            ax.set_title(f"{c.replace('_', ' ')}, {60 * nu:.0f} rpm", fontsize=9)
            ax.set_ylabel(f"PSD [{UNIT[c]}^2/Hz]")
            ax2 = axes[2 * r + 1, k]
            ax2.plot(f[inside], np.sqrt(np.cumsum(measured[inside]) * df), label="measured")
            ax2.plot(f[inside], np.sqrt(np.cumsum(model[inside]) * df), "--", label="model")
            ax2.set_ylabel(f"cumulative RMS [{UNIT[c]}]")
            ax2.set_xlabel("frequency [Hz]")
            if k == 0 and r == 0:
                ax.legend(fontsize=8)
    return fig


def _img(fig, alt):
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{base64.b64encode(png_bytes(fig)).decode()}">'


def summary(fit) -> dict:
    """The fit as plain data (JSON): harmonics, modes, floor, waterfall error per speed, findings."""
    rms = {}
    for c in fit.channels:
        measured, model = fit.band_rms(c)
        _, empirical = fit.band_rms(c, empirical=True)
        rms[c] = {"measured": measured.tolist(), "model": model.tolist(), "empirical": empirical.tolist(),
                  "model_error_pct": (100 * (model / measured - 1)).tolist(),
                  "empirical_error_pct": (100 * (empirical / measured - 1)).tolist()}
    return {"speeds_rpm": (60 * fit.speeds_hz).tolist(), "band_hz": list(fit.band), "records": fit.sources,
            "seconds": fit.seconds,
            "harmonics": [{"order": h.order, "order_sigma": h.order_sigma, "confidence": h.confidence,
                           "segments": h.segments, "coefficient": h.coefficient,
                           "coefficient_sigma": h.coefficient_sigma, "empirical_coefficient": h.empirical,
                           "ladder_snr": h.snr, "false_alarm": h.false_alarm, "searched_in": list(h.searched),
                           "reduced_chi2": h.reduced_chi2}
                          for h in fit.harmonics],
            "search_threshold": fit.thresholds,
            "modes": [{"kind": m.kind, "transmission": m.transmission, "frequency_hz": m.frequency,
                       "damping": m.damping, "gyroscopic": m.gyroscopic, "gains": m.gains, "sigma": s}
                      for m, s in zip(fit.modes, fit.mode_fit.sigma)],
            "transmission_reduced_chi2": fit.mode_fit.transmission_chi2,
            "floor": {"frequency_hz": fit.mode_fit.floor.frequency.tolist(),
                      "asd": {c: v.tolist() for c, v in fit.mode_fit.floor.asd.items()},
                      "relative_sigma": {c: v.tolist() for c, v in (fit.mode_fit.floor_sigma or {}).items()}},
            "floor_reduced_chi2": fit.mode_fit.reduced_chi2, "band_rms": rms, "findings": fit.findings}


def wheel_fit_report(fit) -> str:
    """The report page (HTML, figures inline)."""
    s = summary(fit)
    rows = "".join(
        f"<tr><td>{h['order']:.4f} &plusmn; {h['order_sigma']:.1g}</td><td>{h['confidence']:.2f} "
        f"({h['segments']})</td>" + "".join(
            f"<td>{h['coefficient'][c]:.4g} &plusmn; {h['coefficient_sigma'][c]:.2g} (SNR {h['ladder_snr'][c]:.3g})</td>"
            if c in h["coefficient"] else "<td>-</td>" for c in fit.channels)
        + f"<td>{max(h['reduced_chi2'].values(), default=float('nan')):.3g}</td></tr>" for h in s["harmonics"])
    head = "".join(f"<th>C {c.replace('_', ' ')} [{'kg m^2' if c.endswith('moment') else 'kg m'}]</th>"
                   for c in fit.channels)
    modes = "".join(f"<tr><td>{m['kind'].replace('_', ' ')}</td><td>{m['transmission']}</td><td>{m['frequency_hz']:.5g}"
                    f" &plusmn; {m['sigma']['frequency']:.2g}</td><td>{m['gyroscopic']:.4g} &plusmn; "
                    f"{m['sigma']['gyroscopic']:.2g}</td><td>{m['damping']:.4g} &plusmn; "
                    f"{m['sigma']['damping']:.2g}</td><td>"
                    + ", ".join(f"{c} {g:.3g} &plusmn; {m['sigma']['gains'].get(c, float('nan')):.2g}"
                                for c, g in m["gains"].items()) + "</td></tr>" for m in s["modes"])
    rms_rows = "".join(f"<tr><td>{rpm:.0f}</td>" + "".join(
        f"<td>{s['band_rms'][c]['model_error_pct'][j]:+.1f} / {s['band_rms'][c]['empirical_error_pct'][j]:+.1f}</td>"
        for c in fit.channels) + "</tr>" for j, rpm in enumerate(s["speeds_rpm"]))
    picks = sorted({0, len(fit.speeds_hz) // 2, len(fit.speeds_hz) - 1})
    findings = "".join(f"<li>{html.escape(x)}</li>" for x in fit.findings)
    return f"""<!doctype html><html><head><meta charset="utf-8"><title>wheel fit</title>
<style>body{{font-family:sans-serif;max-width:1400px;margin:auto}}td,th{{padding:2px 8px;text-align:right}}
img{{max-width:100%}}</style></head><body>
<h1>Wheel fit</h1>
<p>{len(fit.sources)} records, {len(fit.speeds_hz)} speeds {s['speeds_rpm'][0]:.0f}-{s['speeds_rpm'][-1]:.0f} rpm,
band {fit.band[0]:.3g}-{fit.band[1]:.4g} Hz, fitted in {fit.seconds:.1f} s.</p>
{_img(waterfall_figure(fit), "waterfall")}
<h2>Harmonics</h2><p>Each harmonic was searched over all the speeds at once, every channel's orders against the
fitted floor (a chance of {FALSE_HARMONIC:g} per channel that noise alone makes one), and sought at its order on the
other channels (a chance of {FALSE_CHANNEL:g} each); each channel's chance for it is in <code>fit.json</code>.
Confidence: the share of the segments whose band holds the harmonic where it stands three standard errors out (in
brackets, how many): a harmonic no single record shows can have none. C with its standard error (the modes'
uncertainty included) and the ladder SNR (C &Omega;&sup2;|T| over its noise, summed in quadrature over the speeds);
the model's amplitude is C &Omega;&sup2; times the modes' transmissibility |T|. The misfit of each C to the Rice law
of its amplitudes is its reduced chi-square (the largest over the channels here); the floor's is below the modes.</p>
<table><tr><th>h</th><th>confidence</th>{head}<th>reduced chi-square</th></tr>{rows}</table>
<h2>Modes</h2><p>Transmission: <code>mount</code>, a mass on a spring and damper, the mode acting on everything its
channel passes; <code>rotor</code>, a spinning rotor's whirl, the forward one acting on what rotates forward and the
backward on what rotates backward (the guide's derivation). The whirls were fitted both ways (reduced chi-square
{", ".join(f"{k} {v:.4g}" for k, v in s["transmission_reduced_chi2"].items())}).</p>
<table><tr><th>kind</th><th>transmission</th><th>f0 [Hz]</th><th>gyroscopic a</th><th>damping</th>
<th>share of each channel</th></tr>
{modes}</table><p>Floor fit reduced chi-square {s['floor_reduced_chi2']:.3g}. Floor ASD at its breakpoints
({", ".join(f"{f:.3g}" for f in s["floor"]["frequency_hz"])} Hz):</p><ul>{"".join(
    f"<li>{c.replace('_', ' ')}: " + ", ".join(f"{a:.3g} (&plusmn;{100 * r:.2g} %)" for a, r in
                                             zip(s["floor"]["asd"][c], s["floor"]["relative_sigma"].get(c, [])))
    + f" {UNIT[c]}/&radic;Hz</li>" for c in fit.channels)}</ul>
<h2>Waterfall error</h2><p>Band RMS of the model against the measured, in %, at each speed: the fitted model
(modes included) / the purely empirical model (C &Omega;&sup2;, no modes).</p>
<table><tr><th>rpm</th>{"".join(f"<th>{c.replace('_', ' ')}</th>" for c in fit.channels)}</tr>{rms_rows}</table>
<h2>Measured against modelled</h2>{_img(spectra_figure(fit, picks), "spectra")}
<h2>What the fit cannot find</h2><ul>{findings}</ul>
</body></html>"""
