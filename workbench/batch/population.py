"""The population of dampers in a batch's results: each parameter's distribution per current
across dampers, and the dampers that stand out.

    pop = load_population("results.parquet")      # or population(dataframe)
    pop.values        # long table: one row per (session, parameter, current)
    pop.dampers       # one row per session: outliers found, worst robust z, verdict, reason
    pop.stats         # per (parameter, current): n, median, MAD, quartiles, outliers
    write_report(pop, "population.html")

**The outlier rule.** For each parameter at each current, over the sessions that fitted, the
robust z of a value x is (x − median) / (1.4826 · MAD), MAD being the median absolute deviation
from the median (1.4826 · MAD estimates the standard deviation of normal data, and neither
figure moves when a few dampers are far off). A value is an outlier when |z| > k, k = 3.5 by
default (Iglewicz and Hoaglin's cut for the modified z-score). When more than half the values
are equal, MAD is 0; the scale is then 1.2533 × the mean absolute deviation from the median
(the same estimate for normal data), and a parameter with no spread at all (A and n, which the
fit holds) flags nothing. Fewer than `MIN_POINTS` values flag nothing. β and γ are judged on
log10, since they are fitted as logarithms and spread over decades.

Only the rows of one task and one settings hash are compared (by default the set with the most
successful rows): fits made with other settings are other populations.
"""
from __future__ import annotations

import base64
import hashlib
import html
import io
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from workbench.batch import columns as col
from workbench.batch.results import load_results

K_DEFAULT = 3.5
MAD_TO_SIGMA = 1.4826
MEAN_AD_TO_SIGMA = 1.2533          # sqrt(pi / 2)
MIN_POINTS = 3
LOG_PARAMETERS = ("beta", "gamma")
#: above this many sessions the report's plots are PNG (an SVG point per session and plot would
#: make the page tens of MB); the points then do not link, the damper table still does
SVG_MAX_SESSIONS = 1000
#: metrics shown beside each damper, when the task has them
METRIC_COLUMNS = ("nrmse", "validation_nrmse", "rmse_N", "validation_rmse_N")


# ---- the rule ------------------------------------------------------------------------------------

def robust_z(values, *, mad_to_sigma: float = MAD_TO_SIGMA) -> np.ndarray:
    """(x − median) / scale for each value (NaN stays NaN); 0 everywhere when there is no
    spread or fewer than `MIN_POINTS` finite values. See the module doc for the scale."""
    x = np.asarray(values, dtype=float)
    z = np.full(x.shape, np.nan)
    ok = np.isfinite(x)
    if ok.sum() < MIN_POINTS:
        z[ok] = 0.0
        return z
    med = float(np.median(x[ok]))
    dev = np.abs(x[ok] - med)
    scale = mad_to_sigma * float(np.median(dev))
    if scale <= 0.0:
        scale = MEAN_AD_TO_SIGMA * float(np.mean(dev))
    if not scale > 0.0 or not math.isfinite(scale):
        z[ok] = 0.0
        return z
    z[ok] = (x[ok] - med) / scale
    return z


def outliers(values, k: float = K_DEFAULT) -> np.ndarray:
    """True where |robust z| > k (NaN: never)."""
    z = robust_z(values)
    return np.where(np.isfinite(z), np.abs(z) > k, False)


def judged_scale(parameter: str) -> str:
    return "log10" if parameter in LOG_PARAMETERS else "linear"


def on_judged_scale(parameter: str, values) -> np.ndarray:
    x = np.asarray(values, dtype=float)
    if judged_scale(parameter) == "log10":
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(x > 0, np.log10(np.where(x > 0, x, 1.0)), np.nan)
    return x


def box_stats(values) -> dict[str, float]:
    """Quartiles and Tukey whiskers (the most extreme values within 1.5 IQR of the box)."""
    x = np.asarray(values, dtype=float)
    x = x[np.isfinite(x)]
    if not len(x):
        return {k: math.nan for k in ("q1", "median", "q3", "low", "high")}
    q1, med, q3 = np.percentile(x, [25, 50, 75])
    iqr = q3 - q1
    inside = x[(x >= q1 - 1.5 * iqr) & (x <= q3 + 1.5 * iqr)]
    return {"q1": float(q1), "median": float(med), "q3": float(q3),
            "low": float(inside.min()), "high": float(inside.max())}


def jitter(keys, width: float = 0.3) -> np.ndarray:
    """A stable horizontal offset in [−width/2, width/2] per key (the same damper sits at the
    same place in every plot and every run)."""
    out = []
    for key in keys:
        h = int(hashlib.sha1(str(key).encode("utf-8")).hexdigest()[:8], 16) / 0xFFFFFFFF
        out.append((h - 0.5) * width)
    return np.asarray(out, dtype=float)


# ---- the population --------------------------------------------------------------------------

@dataclass
class Population:
    source: str
    task: str
    settings_hash: str
    k: float
    results: pd.DataFrame            # the rows of this task and settings (ok and failed)
    values: pd.DataFrame             # long: session, parameter, current, value, z, judged, outlier
    stats: pd.DataFrame              # per (parameter, current)
    dampers: pd.DataFrame            # per session
    other_sets: list[tuple[str, str, int]] = field(default_factory=list)

    @property
    def parameters(self) -> list[str]:
        """Parameters present, in the model's order; those with no spread at all last."""
        present = [p for p in col.LEVEL_PARAM_NAMES if p in set(self.values["parameter"])]
        return sorted(present, key=lambda p: (not self.varies(p), present.index(p)))

    @property
    def currents(self) -> list[float]:
        return sorted(set(self.values["current_A"])) if len(self.values) else []

    def varies(self, parameter: str) -> bool:
        v = self.values.loc[self.values["parameter"] == parameter, "value"].to_numpy(float)
        v = v[np.isfinite(v)]
        return len(v) > 1 and float(np.ptp(v)) > 0.0

    def of(self, parameter: str) -> pd.DataFrame:
        return self.values[self.values["parameter"] == parameter]

    def path_of(self, row: int) -> str:
        return str(self.dampers.iloc[row]["session_path"])


def result_sets(df: pd.DataFrame) -> list[tuple[str, str, int]]:
    """(task, settings hash, successful rows) of every set in a results table, largest first."""
    if not len(df) or "settings_hash" not in df.columns:
        return []
    ok = df.assign(_ok=(df["status"] == "ok").astype(int))
    g = ok.groupby(["task", "settings_hash"], sort=False)["_ok"].sum().reset_index()
    g = g.sort_values("_ok", ascending=False, kind="stable")
    return [(str(t), str(h), int(n)) for t, h, n in g.itertuples(index=False)]


def population(df: pd.DataFrame, *, task: str | None = None, settings_hash: str | None = None,
               k: float = K_DEFAULT, judged=None, source: str = "") -> Population:
    """The population of one result set. `judged`: the parameters whose outliers count (all
    by default); the others are shown with their robust z but never flagged."""
    sets = result_sets(df)
    if not sets:
        raise ValueError("the results hold no row")
    chosen = [s for s in sets if (task is None or s[0] == task)
              and (settings_hash is None or s[1].startswith(settings_hash))]
    if not chosen:
        raise ValueError(f"no results of task {task or 'any'} with settings "
                         f"{settings_hash or 'any'}; the file has "
                         + ", ".join(f"{t} {h[:12]} ({n} ok)" for t, h, n in sets))
    task, key, _n = chosen[0]
    rows = df[(df["task"] == task) & (df["settings_hash"] == key)].reset_index(drop=True)
    if judged is not None:
        unknown = sorted(set(judged) - set(col.LEVEL_PARAM_NAMES))
        if unknown:
            raise ValueError(f"unknown parameter(s) {', '.join(unknown)}; the model has "
                             f"{', '.join(col.LEVEL_PARAM_NAMES)}")
    values = _long_values(rows, k, None if judged is None else set(judged))
    stats = _stats(values, k)
    dampers = _dampers(rows, values)
    return Population(source, task, key, float(k), rows, values, stats, dampers,
                      [s for s in sets if s[:2] != (task, key)])


def load_population(path: str | os.PathLike, **kw) -> Population:
    return population(load_results(path), source=str(path), **kw)


def _long_values(rows: pd.DataFrame, k: float, judged: set[str] | None) -> pd.DataFrame:
    ok = rows[rows["status"] == "ok"]
    parts = []
    for c in rows.columns:
        parsed = col.parse_param_column(c)
        if parsed is None:
            continue
        name, unit, current = parsed
        v = pd.to_numeric(ok[c], errors="coerce")
        keep = v.notna()
        if not keep.any():
            continue
        part = pd.DataFrame({"session_path": ok.loc[keep, "session_path"].astype(str),
                             "session_id": ok.loc[keep, "session_id"].astype(str),
                             "damper_id": ok.loc[keep, "damper_id"].astype(str),
                             "parameter": name, "unit": col.LEVEL_PARAM_UNITS[name],
                             "column": c, "current_A": current,
                             "value": v[keep].astype(float)})
        shown = on_judged_scale(name, part["value"].to_numpy())
        part["scale"] = judged_scale(name)
        part["z"] = robust_z(shown)
        part["judged"] = judged is None or name in judged
        part["outlier"] = np.where(np.isfinite(part["z"]), np.abs(part["z"]) > k, False) & \
            part["judged"].to_numpy(bool)
        parts.append(part)
    if not parts:
        return pd.DataFrame(columns=["session_path", "session_id", "damper_id", "parameter",
                                     "unit", "column", "current_A", "value", "scale", "z",
                                     "judged", "outlier"])
    return pd.concat(parts, ignore_index=True)


def _stats(values: pd.DataFrame, k: float) -> pd.DataFrame:
    out = []
    for (name, current), g in values.groupby(["parameter", "current_A"], sort=False):
        x = g["value"].to_numpy(float)
        judged = on_judged_scale(name, x)
        finite = judged[np.isfinite(judged)]
        med = float(np.median(finite)) if len(finite) else math.nan
        mad = float(np.median(np.abs(finite - med))) if len(finite) else math.nan
        b = box_stats(x)
        out.append({"parameter": name, "unit": col.LEVEL_PARAM_UNITS[name], "current_A": current,
                    "n": int(len(finite)), "median": b["median"], "q1": b["q1"], "q3": b["q3"],
                    "min": float(np.nanmin(x)), "max": float(np.nanmax(x)),
                    "scale": judged_scale(name), "median_judged": med, "mad_judged": mad,
                    "outliers": int(g["outlier"].sum())})
    df = pd.DataFrame(out)
    if len(df):
        order = {p: i for i, p in enumerate(col.LEVEL_PARAM_NAMES)}
        df = df.sort_values(["parameter", "current_A"], key=lambda s: s.map(order)
                            if s.name == "parameter" else s).reset_index(drop=True)
    return df


def _label(parameter: str, current: float) -> str:
    return f"{parameter}@{col.current_label(current)}A"


def _dampers(rows: pd.DataFrame, values: pd.DataFrame) -> pd.DataFrame:
    flagged = values[values["outlier"]]
    judged = values[values["judged"].astype(bool)]
    worst = judged.assign(absz=judged["z"].abs()).sort_values("absz", ascending=False)
    out = []
    for _, r in rows.iterrows():
        p = str(r["session_path"])
        mine = flagged[flagged["session_path"] == p]
        w = worst[worst["session_path"] == p].head(1)
        entry = {"damper_id": r.get("damper_id") or "", "session_id": r.get("session_id") or "",
                 "status": r.get("status") or "", "verdict": r.get("verdict") or "",
                 "outliers": int(len(mine)),
                 "max_abs_z": float(w["absz"].iloc[0]) if len(w) else math.nan,
                 "worst": _label(w["parameter"].iloc[0], w["current_A"].iloc[0]) if len(w) else "",
                 "flagged": ", ".join(f"{_label(a, c)} (z {z:+.1f})" for a, c, z in
                                      zip(mine["parameter"], mine["current_A"], mine["z"])),
                 "reason": r.get("reason") or ""}
        for m in METRIC_COLUMNS:
            if m in rows.columns:
                entry[m] = pd.to_numeric(pd.Series([r[m]]), errors="coerce").iloc[0]
        entry["session_path"] = p
        out.append(entry)
    df = pd.DataFrame(out)
    if not len(df):
        return df
    df["_failed"] = df["status"] != "ok"
    df = df.sort_values(["_failed", "outliers", "max_abs_z"], ascending=[True, False, False],
                        na_position="last", kind="stable").drop(columns="_failed")
    return df.reset_index(drop=True)


@dataclass
class Strip:
    """What a strip plot of one parameter draws (Qt-free; the window's view draws it)."""

    parameter: str
    unit: str
    log: bool                         # values shown as log10
    currents: list[float]             # category k sits at x = k
    x: np.ndarray                     # per point: category + a stable jitter
    y: np.ndarray                     # per point: the value (log10 when `log`)
    outlier: np.ndarray
    damper_row: np.ndarray            # per point: its row in `Population.dampers`
    labels: list[str]                 # per point: damper id (or session id)
    boxes: list[dict[str, float]]     # per category: box_stats on the shown scale


def strip_data(pop: Population, parameter: str) -> Strip:
    g = pop.of(parameter)
    currents = pop.currents
    pos = {c: i for i, c in enumerate(currents)}
    log = judged_scale(parameter) == "log10"
    y = on_judged_scale(parameter, g["value"].to_numpy(float)) if log else g["value"].to_numpy(float)
    row_of = {p: k for k, p in enumerate(pop.dampers.get("session_path", []))}
    boxes = [box_stats(y[(g["current_A"] == c).to_numpy()]) for c in currents]
    return Strip(parameter, col.LEVEL_PARAM_UNITS[parameter], log, currents,
                 np.array([pos[c] for c in g["current_A"]], float) + jitter(g["session_path"]),
                 y, g["outlier"].to_numpy(bool),
                 np.array([row_of.get(p, -1) for p in g["session_path"]], int),
                 [d or s for d, s in zip(g["damper_id"], g["session_id"])], boxes)


# ---- the HTML report -------------------------------------------------------------------------

def strip_figure(pop: Population, parameter: str, anchors: dict[str, str] | None = None):
    """A matplotlib Figure: the parameter's values per current (box and points, outliers red
    and labelled); with `anchors`, each point links to `#anchor` of its session (SVG)."""
    from matplotlib.figure import Figure

    g = pop.of(parameter)
    currents = pop.currents
    pos = {c: i for i, c in enumerate(currents)}
    fig = Figure(figsize=(max(3.2, 1.1 * len(currents) + 1.6), 3.0))
    ax = fig.add_subplot(1, 1, 1)
    groups = [g.loc[g["current_A"] == c, "value"].to_numpy(float) for c in currents]
    ax.boxplot([x if len(x) else [np.nan] for x in groups], positions=range(len(currents)),
               widths=0.5, showfliers=False, medianprops={"color": "#333"})
    x = np.array([pos[c] for c in g["current_A"]]) + jitter(g["session_path"])
    normal = ~g["outlier"].to_numpy(bool)
    for mask, style in ((normal, {"s": 14, "c": "#1f77b4", "alpha": 0.7}),
                        (~normal, {"s": 36, "c": "#d62728", "edgecolors": "black"})):
        if mask.any():
            sc = ax.scatter(x[mask], g["value"].to_numpy(float)[mask], zorder=3, **style)
            if anchors:
                sc.set_urls([f"#{anchors[p]}" for p in g["session_path"].to_numpy()[mask]])
    for xi, (_, r) in zip(x[~normal], g[~normal].iterrows()):
        ax.annotate(r["damper_id"] or r["session_id"], (xi, r["value"]), fontsize=7,
                    xytext=(4, 2), textcoords="offset points", color="#d62728")
    if judged_scale(parameter) == "log10":
        ax.set_yscale("log")
    ax.set_xticks(range(len(currents)), [f"{col.current_label(c)} A" for c in currents])
    ax.set_title(f"{parameter} [{col.LEVEL_PARAM_UNITS[parameter]}]", fontsize=10)
    ax.grid(True, axis="y", alpha=0.3)
    fig.tight_layout()
    return fig


def _svg_strip_plot(pop: Population, parameter: str, anchors: dict[str, str]) -> str:
    import matplotlib

    fig = strip_figure(pop, parameter, anchors)
    buf = io.StringIO()
    with matplotlib.rc_context({"svg.fonttype": "none",
                                "svg.hashsalt": f"{parameter}-{pop.settings_hash[:8]}"}):
        fig.savefig(buf, format="svg")
    text = buf.getvalue()
    return text[text.index("<svg"):]


def _png_strip_plot(pop: Population, parameter: str) -> str:
    fig = strip_figure(pop, parameter)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    data = base64.b64encode(buf.getvalue()).decode("ascii")
    return f"<img alt='{html.escape(parameter)}' src='data:image/png;base64,{data}'>"


def _cell(v) -> str:
    if isinstance(v, float):
        return "" if not math.isfinite(v) else f"{v:.4g}"
    return html.escape(str(v))


def _table(df: pd.DataFrame, columns: list[str], *, anchors: dict[str, str] | None = None,
           cls: str = "") -> str:
    head = "".join(f"<th>{html.escape(c)}</th>" for c in columns)
    body = []
    for _, r in df.iterrows():
        rid = f" id='{anchors[r['session_path']]}'" if anchors and "session_path" in r else ""
        bad = " class='out'" if r.get("outliers", 0) or r.get("status", "ok") != "ok" else ""
        cells = []
        for c in columns:
            if c == "session_path":
                uri = Path(str(r[c])).as_uri() if os.path.isabs(str(r[c])) else str(r[c])
                cells.append(f"<td><a href='{html.escape(uri)}'>{html.escape(str(r[c]))}</a></td>")
            else:
                cells.append(f"<td>{_cell(r[c])}</td>")
        body.append(f"<tr{rid}{bad}>{''.join(cells)}</tr>")
    return f"<table class='{cls}'><tr>{head}</tr>{''.join(body)}</table>"


STYLE = """body{font-family:sans-serif;margin:1.5em;color:#222}
table{border-collapse:collapse;font-size:12px;margin:0.5em 0 1.5em}
td,th{border:1px solid #ccc;padding:2px 6px;text-align:left}
tr.out td{background:#fde8e8} tr:target td{outline:2px solid #d62728}
.plots{display:flex;flex-wrap:wrap;gap:8px} .plots svg{height:auto;max-width:100%}
code{background:#f4f4f4;padding:1px 3px}"""


def report_html(pop: Population) -> str:
    """The population as one self-contained HTML page (inline SVG plots; each point links to
    its damper's row, which links to the session folder)."""
    e = html.escape
    anchors = {p: f"s{k}" for k, p in enumerate(pop.dampers.get("session_path", []))}
    n_ok = int((pop.results["status"] == "ok").sum())
    n_failed = int(len(pop.results) - n_ok)
    varying = [p for p in pop.parameters if pop.varies(p)]
    fixed = [p for p in pop.parameters if not pop.varies(p)]
    svg = len(pop.results) <= SVG_MAX_SESSIONS
    click = "Click a point to find its damper below. " if svg else ""
    judged = sorted(set(pop.values.loc[pop.values["judged"].astype(bool), "parameter"]))
    judged_note = "" if set(judged) >= set(pop.parameters) else \
        f"; outliers counted for {', '.join(judged)} only"
    parts = [f"<!doctype html><html><head><meta charset='utf-8'><title>Damper population"
             f"</title><style>{STYLE}</style></head><body>",
             "<h1>Damper population</h1>",
             f"<p>{e(pop.source)}: task <b>{e(pop.task)}</b>, settings <code>{e(pop.settings_hash[:16])}"
             f"</code>, {n_ok} session(s) done, {n_failed} failed.</p>",
             f"<p><b>Outliers</b> (red): |x − median| &gt; k · 1.4826 · MAD with k = {pop.k:g}, per "
             "parameter and current across the sessions; β and γ judged on log10"
             f"{judged_note}. {click}Each damper's path opens its session folder (open it in "
             "the workbench with <code>workbench gui</code>, Sessions tab).</p>"]
    if pop.other_sets:
        parts.append("<p>Other result sets in this file (not shown): " + ", ".join(
            f"{e(t)} <code>{e(h[:12])}</code> ({n} ok)" for t, h, n in pop.other_sets) + "</p>")
    if varying:
        parts.append("<h2>Parameters per current</h2><div class='plots'>")
        if svg:
            parts.extend(_svg_strip_plot(pop, p, anchors) for p in varying)
        else:
            parts.extend(_png_strip_plot(pop, p) for p in varying)
        parts.append("</div>")
    if fixed:
        parts.append(f"<p>Held by the fit (the same in every session): {e(', '.join(fixed))}.</p>")
    if len(pop.dampers):
        cols = [c for c in ("damper_id", "session_id", "status", "verdict", "outliers", "max_abs_z",
                            "worst", "flagged", *METRIC_COLUMNS, "reason", "session_path")
                if c in pop.dampers.columns]
        parts.append("<h2>Dampers</h2>" + _table(pop.dampers, cols, anchors=anchors))
    if len(pop.stats):
        parts.append("<h2>Distributions</h2>" + _table(
            pop.stats, ["parameter", "unit", "current_A", "n", "median", "q1", "q3", "min", "max",
                        "scale", "mad_judged", "outliers"]))
    parts.append("</body></html>")
    return "\n".join(parts)


def write_report(pop: Population, path: str | os.PathLike) -> Path:
    """Write the HTML page (a folder gets `population.html` inside); atomic."""
    path = Path(path)
    if path.is_dir() or not path.suffix:
        path.mkdir(parents=True, exist_ok=True)
        path = path / "population.html"
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(report_html(pop), encoding="utf-8")
    os.replace(tmp, path)
    return path

