"""The campaign's report: one HTML page of what the loop did on a machine (``report.html``).

Edge module: figures and tables from a :class:`~microvib.loop.closed_loop.LoopResult` and the campaign's
summary; it writes nothing itself.
"""

from __future__ import annotations

import base64
import html

import numpy as np

from ..disturbance.targets import CHANNELS
from .reproduce import _table


def campaign_report(summary: dict, result, design_rig, fs: float, model, orders=None) -> str:
    """The campaign's HTML page: convergence, the response measured against the design and the calibrated
    model, the calibration's verdict, the parameters' changes, the final errors and the drives' peaks against
    the limits."""
    from . import plots

    cal, frf = result.calibration, result.frf
    best = result.best
    final = None if best is None else (best.comparison, orders)

    def img(fig, alt):
        data = base64.b64encode(plots.png_bytes(fig)).decode()
        return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{data}">'

    plays = summary["plays"]
    if summary["target_kind"] == "random":
        return _random_report(summary, result, design_rig, fs, model, img)
    tones = summary["target_kind"] == "tones"
    key = "max_difference_pct" if tones else "rms_error_pct"
    aborted = [p for p in plays if p.get("aborted")]
    plays = [p for p in plays if not p.get("aborted")]       # an aborted play has no errors: listed apart
    f = frf.frequency_hz
    excited = summary["settings"]["excitation_band"]
    lines = ((f >= max(1.0, excited[0])) & (f <= excited[1]) & np.all(np.isfinite(frf.H), axis=(1, 2))
             & (np.min(frf.coherence, axis=1) >= 0.5))           # where the response was identified
    if not np.any(lines):
        lines = (f >= 1.0) & np.all(np.isfinite(frf.H), axis=(1, 2))
    command = model.actuators is not None
    figures = [img(plots.convergence_figure(
        [p[key] for p in plays], summary["settings"]["tolerance_pct"],
        "largest amplitude error [%]" if tones else "largest RMS error [%]",
        phases=[p["max_phase_error_deg"] for p in plays] if tones else None,
        phase_tolerance=summary["settings"]["tolerance_deg"] if tones else None,
        noise=[p["noise_floor_pct"] for p in plays], kinds=[p["kind"] for p in plays]), "convergence"),
        img(plots.frf_comparison_figure(f[lines], frf.H[lines], {
            "design": design_rig.response(f[lines], fs), "calibrated": cal.rig.response(f[lines], fs)},
            band=cal.band_hz if cal.lines else None, units="N/V, N m/V" if command else "N/N, N m/N"),
            "measured response against the design and the calibrated model")]
    if tones:
        rows = [[p["index"], p["kind"], p["max_difference_pct"], p["max_phase_error_deg"], p["max_vector_error_pct"],
                 p["max_leakage_pct"], p["noise_floor_pct"]] for i, p in enumerate(plays)]
        convergence = _table(["play", "kind", "amplitude error [%]", "phase error [deg]", "vector error [%]",
                              "leakage [%]", "noise [%]"], rows)
    else:
        rows = [[p["index"], p["kind"], p["rms_error_pct"], p["trac_min"]] + p["rms_error_pct_per_channel"]
                + [p["noise_floor_pct"]] for i, p in enumerate(plays)]
        convergence = _table(["play", "kind", "largest RMS error [%]", "smallest TRAC", "Fx", "Fy", "Fz", "Mx", "My",
                              "Mz", "noise [%]"], rows, fmt="{:.6g}")
    final_section = ""
    if final is not None:
        comparison, orders = final
        final_section = (f"<h2>Final errors ({summary['final_drive']})</h2>"
                         f"<pre>{html.escape(comparison.table())}</pre>")
        if not tones:
            final_section += img(plots.series_error_figure(comparison), "error spectrum")
        if orders is not None:
            final_section += (img(plots.order_tracking_figure(orders), "order tracking")
                              + f"<pre>{html.escape(orders.table(CHANNELS))}</pre>")
    params = _table(["parameter", "design", "fitted", "change", "uncertainty", "unit"],
                    [[p.name, p.design, v, v - p.design, sd, p.unit] for p, v, sd in
                     zip(cal.parameters, cal.fitted, cal.uncertainty)], fmt="{:.5g}")
    limit = model.max_force
    peaks = _table(["play"] + [f"leg {i + 1} peak" for i in range(6)] + ["limit"],
                   [[p["index"]] + p["peak_drive"] + [limit if limit is not None else "none"] for i, p in enumerate(plays)])
    return f"""<!doctype html><html><head><meta charset="utf-8"><title>microvib campaign</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:auto}} table{{border-collapse:collapse;margin:1em 0}}
td,th{{border:1px solid #bbb;padding:2px 6px;text-align:right}} img{{max-width:100%}}</style></head><body>
<h1>microvib campaign</h1>
<p>Design: {html.escape(summary['design'])}. {html.escape(str(summary['stopped']))}. Best drive:
{html.escape(str(summary['final_drive']))} (measured: {html.escape(str(summary['final_measured']))}).
</p>
<h2>Convergence</h2>{figures[0]}{convergence}{_aborted_list(aborted)}
{final_section}
<h2>Identified response, design and calibrated model</h2>
<p>Misfit over {cal.lines} lines ({cal.band_hz[0]:g}-{cal.band_hz[1]:g} Hz) and {cal.record_samples} samples of
played records' low band: design {cal.misfit_design_pct:.3g} %, calibrated {cal.misfit_pct:.3g} %.
{len(cal.indistinguishable)} combinations of parameters the data cannot tell apart stay near the design.</p>
<pre>{html.escape(cal.verdict())}</pre>
<p>{"The plans and steps used this calibration." if result.trusted else "The plans and steps did not use this calibration: the design, and the identified response where it has one."}</p>
{figures[1]}
<h2>Parameters</h2>{params}
<h2>Drive peaks against the limit</h2>{peaks}
</body></html>
"""


def _calibration_section(summary, result, design_rig, fs: float, model, img) -> str:
    """The identified response against the design and the calibrated model, the verdict and the parameters."""
    from . import plots
    cal, frf = result.calibration, result.frf
    f = frf.frequency_hz
    excited = summary["settings"]["excitation_band"]
    lines = ((f >= max(1.0, excited[0])) & (f <= excited[1]) & np.all(np.isfinite(frf.H), axis=(1, 2))
             & (np.min(frf.coherence, axis=1) >= 0.5))
    if not np.any(lines):
        lines = (f >= 1.0) & np.all(np.isfinite(frf.H), axis=(1, 2))
    figure = img(plots.frf_comparison_figure(f[lines], frf.H[lines], {
        "design": design_rig.response(f[lines], fs), "calibrated": cal.rig.response(f[lines], fs)},
        band=cal.band_hz if cal.lines else None,
        units="N/V, N m/V" if model.actuators is not None else "N/N, N m/N"),
        "measured response against the design and the calibrated model")
    params = _table(["parameter", "design", "fitted", "change", "uncertainty", "unit"],
                    [[p.name, p.design, v, v - p.design, sd, p.unit] for p, v, sd in
                     zip(cal.parameters, cal.fitted, cal.uncertainty)], fmt="{:.5g}")
    used = ("The drive's matrix used this calibration." if result.trusted else
            "The drive's matrix did not use this calibration: the identified response in its band, the design elsewhere.")
    return (f"<h2>Identified response, design and calibrated model</h2><pre>{html.escape(cal.verdict())}</pre>"
            f"<p>{used}</p>{figure}<h2>Parameters</h2>{params}")


def _random_report(summary, result, design_rig, fs: float, model, img) -> str:
    """A random test's page: the level schedule and each play's figures of merit, the best full-level play's
    ASDs against the target's bands and its coherences, then the calibration."""
    from . import random_plots
    settings = summary["random_settings"]
    rows = [[p["index"], p["kind"], p.get("rms_db", float("nan")), p.get("max_abs_db", float("nan")),
             100 * p.get("within_1_5_db", float("nan")), p.get("max_coherence_error", float("nan")),
             p.get("noise_rms_db", float("nan")), p.get("dof", float("nan")), p["aborted"] or ""] for p in summary["plays"]]
    table = _table(["play", "kind", "RMS dB error (worst axis)", "largest |dB|", "lines within 1.5 dB [%]",
                    "coherence error", "averaging alone [dB RMS]", "dof", "aborted"], rows, fmt="{:.4g}")
    best = result.best
    figures = ""
    if best is not None and best.comparison is not None:
        figures = (f"<h2>Play {best.index} ({html.escape(best.kind)})</h2>"
                   f"<pre>{html.escape(best.comparison.table())}</pre>"
                   + img(random_plots.asd_figure(best.comparison, warning_db=settings["warning_db"],
                                                 abort_db=settings["abort_db"]), "ASD per axis")
                   + img(random_plots.coherence_figure(best.comparison), "coherences"))
    return f"""<!doctype html><html><head><meta charset="utf-8"><title>microvib random campaign</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:auto}} table{{border-collapse:collapse;margin:1em 0}}
td,th{{border:1px solid #bbb;padding:2px 6px;text-align:right}} img{{max-width:100%}}</style></head><body>
<h1>microvib random campaign</h1>
<p>Design: {html.escape(summary['design'])}. {html.escape(str(summary['stopped']))}.</p>
<h2>Levels and plays</h2>{table}
{figures}
{_calibration_section(summary, result, design_rig, fs, model, img)}
</body></html>
"""


def _aborted_list(aborted) -> str:
    """The plays stopped part way, each with why (they have no errors to plot)."""
    if not aborted:
        return ""
    items = "".join(f"<li>play {p['index']} ({html.escape(p['kind'])}): {html.escape(str(p['aborted']))}</li>"
                    for p in aborted)
    return f"<p>Aborted part way (kept in the folder, not in the table):</p><ul>{items}</ul>"
