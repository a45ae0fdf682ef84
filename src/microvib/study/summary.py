"""A study's table read back as answers: distributions, budgets, which tolerance drives what, sweeps.

* each figure's P50, P95 and P99 (numpy's linear percentiles over the machines that gave it);
* the fraction of machines within each budget (``FIGURE<=VALUE`` or ``FIGURE>=VALUE``);
* each drawn tolerance ranked by how strongly its size drives each figure: Spearman's rank correlation of
  the drawn deviation's magnitude (``|drawn|``: a machine 3 % light is as far off as one 3 % heavy) with the
  figure, over the machines; the tolerance with the largest correlation is the one to tighten first;
* for a sweep, each figure against the swept keys.
"""

from __future__ import annotations

import html
import math
import re

import numpy as np

from ..errors import RequestError

PERCENTILES = (50, 95, 99)


def parse_budget(text: str) -> tuple[str, str, float]:
    """``"max_difference_pct<=0.5"`` -> ``("max_difference_pct", "<=", 0.5)``."""
    match = re.fullmatch(r"\s*([A-Za-z0-9_]+)\s*(<=|>=)\s*([-+0-9.eE]+)\s*", text)
    if not match:
        raise RequestError("budget", f"expected FIGURE<=VALUE or FIGURE>=VALUE (max_difference_pct<=0.5), "
                                     f"got {text!r}")
    try:
        value = float(match.group(3))
    except ValueError:
        raise RequestError("budget", f"{match.group(3)!r} is not a number") from None
    if not math.isfinite(value):
        raise RequestError("budget", f"the budget must be finite, got {text!r}")
    return match.group(1), match.group(2), value


def numeric(table, name) -> np.ndarray:
    """A column as floats (true/false as 1/0, anything else as nan)."""
    column = table[name]
    if column.dtype == bool:
        return column.to_numpy(dtype=float)
    values = np.asarray([_number(v) for v in column], dtype=float)
    return values


def _number(value) -> float:
    if isinstance(value, (bool, np.bool_)):
        return float(value)
    if isinstance(value, str):
        return {"true": 1.0, "false": 0.0}.get(value.lower(), math.nan)
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


def distribution(values: np.ndarray) -> dict:
    """Count, P50/P95/P99, smallest and largest of the finite values."""
    v = values[np.isfinite(values)]
    if v.size == 0:
        return {"count": 0}
    out = {"count": int(v.size), "min": float(v.min()), "max": float(v.max())}
    out.update({f"p{p}": float(np.percentile(v, p)) for p in PERCENTILES})
    return out


def within_budget(values: np.ndarray, sense: str, limit: float) -> tuple[int, int]:
    """(machines within the budget, machines with the figure)."""
    v = values[np.isfinite(values)]
    return int(np.sum(v <= limit if sense == "<=" else v >= limit)), int(v.size)


#: Fewer machines than this cannot rank tolerances: a rank correlation's 95 % interval is then about +-0.45 wide.
MIN_RANK_SAMPLE = 20


def rho_interval(rho: float, n: int, level: float = 0.95) -> tuple[float, float]:
    """The ``level`` confidence interval of a Spearman correlation ``rho`` from ``n`` pairs: Fisher's ``z`` with
    the Bonett-Wright standard error ``sqrt((1 + rho^2 / 2) / (n - 3))``."""
    from scipy.stats import norm
    if n <= 3:
        return -1.0, 1.0
    z = np.arctanh(np.clip(rho, -0.999999, 0.999999))
    half = norm.ppf(0.5 + level / 2) * np.sqrt((1 + rho**2 / 2) / (n - 3))
    return float(np.tanh(z - half)), float(np.tanh(z + half))


def tolerance_ranking(table, drawn_columns, figure) -> list[tuple[str, float, float]]:
    """``(drawn column, Spearman's rho of |drawn| with the figure, its p-value)``, strongest first (the
    machines counted by :func:`numeric`; see :data:`MIN_RANK_SAMPLE` and :func:`rho_interval`)."""
    from scipy.stats import spearmanr
    y = numeric(table, figure)
    out = []
    for name in drawn_columns:
        x = np.abs(numeric(table, name))
        ok = np.isfinite(x) & np.isfinite(y)
        if ok.sum() < 3 or np.ptp(x[ok]) == 0 or np.ptp(y[ok]) == 0:
            continue
        rho, p = spearmanr(x[ok], y[ok])
        out.append((name, float(rho), float(p)))
    return sorted(out, key=lambda r: -abs(r[1]))


def write_report(path, table, identity, key_columns, drawn_columns, figures, budgets) -> None:
    """``report.html``: each figure's distribution, the budgets, the tolerances' ranking, the sweeps."""
    import base64

    from ..files import write_text
    from ..report.plots import png_bytes
    from ..report.study_plots import distribution_figure, sweep_figure

    def img(fig, alt):
        return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{base64.b64encode(png_bytes(fig)).decode()}">'

    numeric_figures = [f for f in figures if np.isfinite(numeric(table, f)).any()]
    parts = [f"<h1>microvib study: {len(table)} machines, {html.escape(identity['evaluate'])}</h1>",
             f"<p>design {html.escape(identity['design'])} (sha256 {identity['design_sha256'][:12]}), "
             + ("drawn from tolerances" if drawn_columns else "swept over " + ", ".join(key_columns))
             + f"; target sha256 {identity['target_sha256'][:12]}.</p>"]
    errors = table["error"].dropna() if "error" in table else []
    if len(errors):
        parts.append(f"<p><b>{len(errors)} machines could not be evaluated</b>; first: "
                     f"{html.escape(str(errors.iloc[0]))}</p>")
    rows = []
    for f in numeric_figures:
        d = distribution(numeric(table, f))
        rows.append([f, d.get("count", 0)] + [_fmt(d.get(k)) for k in ("p50", "p95", "p99", "min", "max")])
    parts.append("<h2>Distributions</h2>" + _html_table(["figure", "machines", "P50", "P95", "P99", "min", "max"],
                                                        rows))
    if budgets:
        rows = []
        for name, sense, limit in budgets:
            ok, n = within_budget(numeric(table, name), sense, limit)
            rows.append([f"{name} {sense} {limit:g}", f"{ok} of {n}", _fmt(ok / n if n else math.nan)])
        parts.append("<h2>Within budget</h2>" + _html_table(["budget", "machines", "fraction"], rows))
    if drawn_columns and len(table) < MIN_RANK_SAMPLE:
        parts.append(f"<h2>Which tolerance drives each figure</h2><p>Not ranked: {len(table)} machines are too few "
                     f"(at least {MIN_RANK_SAMPLE}; below that a rank correlation's 95 % interval is wider than "
                     "+-0.45, and the strongest of several tolerances is often chance).</p>")
    elif drawn_columns:
        rows = []
        alpha = 0.05 / max(len(drawn_columns), 1)           # Bonferroni over the tolerances ranked
        for f in numeric_figures:
            ranking = tolerance_ranking(table, drawn_columns, f)
            n = int(np.isfinite(numeric(table, f)).sum())
            cells = []
            for name, rho, p in ranking[:3]:
                lo, hi = rho_interval(rho, n)
                cells.append(f"{name} (rho {rho:+.2f}, 95 % [{lo:+.2f}, {hi:+.2f}], p {p:.1e}"
                             + (")" if p <= alpha else "; not significant)"))
            rows.append([f] + cells)
        parts.append("<h2>Which tolerance drives each figure</h2><p>Spearman's rank correlation of each drawn "
                     "deviation's magnitude with the figure, strongest first, with its 95 % interval: tighten the "
                     f"first. \"Not significant\": p above {alpha:.2g} (0.05 over the {len(drawn_columns)} "
                     "tolerances), which chance alone gives.</p>"
                     + _html_table(["figure", "first", "second", "third"], rows))
    for f in numeric_figures:
        parts.append(img(distribution_figure(numeric(table, f), f), f"distribution of {f}"))
    if key_columns and not drawn_columns:
        keys = {k: numeric(table, k) for k in key_columns}
        for f in numeric_figures:
            parts.append(img(sweep_figure(keys, numeric(table, f), f), f"{f} against the swept keys"))
    write_text(path, "<!doctype html><html><head><meta charset='utf-8'><title>microvib study</title>"
                     "<style>body{font-family:sans-serif;max-width:1100px;margin:auto}"
                     "td,th{padding:2px 8px;border-bottom:1px solid #ddd;text-align:right}</style></head><body>"
                     + "\n".join(parts) + "</body></html>\n")


def _fmt(value) -> str:
    return "-" if value is None or not np.isfinite(value) else f"{value:.4g}"


def _html_table(head, rows) -> str:
    cells = "".join(f"<th>{html.escape(str(h))}</th>" for h in head)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in row) + "</tr>" for row in rows)
    return f"<table><tr>{cells}</tr>{body}</table>"
