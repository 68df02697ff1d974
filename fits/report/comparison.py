"""Comparison plots like the source paper's Figs. 4–6: measured vs model force against time,
displacement and velocity, each with its residual panel beneath (matplotlib).

    fig = comparison_figure(samples, predicted, kind="velocity", level=0.5)
    paths = save_comparison_plots(samples, predicted, "out/", level=0.5)

`samples` is a sessions.schema table; `predicted` the model force per row (e.g.
`FitResult.predict(samples)`). The diagnosis report plots its residual against the same axes
(`KINDS`).
"""
from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np

# A bare Figure renders with Agg on savefig; no pyplot, so importing this module never switches
# the backend of a GUI that also uses matplotlib.
from matplotlib.figure import Figure

from fits.estimation import metrics

KINDS = {"time": ("time_s", "time [s]", 1.0),
         "displacement": ("displacement_m", "displacement [mm]", 1e3),
         "velocity": ("velocity_m_s", "velocity [mm/s]", 1e3)}


def level_rows(samples, level: float | None, tol_A: float = 0.05,
               mask: np.ndarray | None = None) -> np.ndarray:
    """Boolean rows at one current level (all rows when `level` is None)."""
    rows = np.ones(len(samples), dtype=bool) if mask is None else np.asarray(mask, bool).copy()
    if level is not None:
        rows &= np.abs(samples["current_A"].to_numpy() - float(level)) <= tol_A
    return rows


def _broken(index, step, *columns):
    """The columns at rows `index` with a NaN wherever it skips rows (other levels, settle
    intervals), so that no straight line joins the end of one segment to the start of the next."""
    gaps = np.flatnonzero(np.diff(index) > step) + 1
    return [np.insert(np.asarray(c, dtype=float)[index], gaps, np.nan) for c in columns]


def comparison_figure(samples, predicted, *, kind: str = "time", level: float | None = None,
                      mask: np.ndarray | None = None, title: str | None = None,
                      max_points: int = 20000) -> Figure:
    """One figure: force vs `kind` (time | displacement | velocity), measured and model, with
    the residual (model − measured) in a panel beneath. Returns the Figure (not shown)."""
    if kind not in KINDS:
        raise ValueError(f"unknown plot kind {kind!r}; choose from {', '.join(KINDS)}")
    col, label, scale = KINDS[kind]
    rows = level_rows(samples, level, mask=mask)
    pred = np.asarray(predicted, dtype=float)
    rows &= np.isfinite(pred)
    if not rows.any():
        raise ValueError("no samples to plot at this level")
    xval = samples[col].to_numpy() * scale
    force = samples["force_N"].to_numpy()
    meas, model = force[rows], pred[rows]
    step = max(1, len(meas) // max_points)
    xs, ms, mo = _broken(np.flatnonzero(rows)[::step], step, xval, force, pred)
    fig = Figure(figsize=(8.0, 6.0), dpi=100)
    ax, axr = fig.subplots(2, 1, sharex=True, gridspec_kw={"height_ratios": [3, 1]})
    if mask is not None:         # rows left out of scoring (transients, settle), drawn grey
        grey = np.flatnonzero(level_rows(samples, level) & ~np.asarray(mask, bool))[::step]
        if grey.size:
            ax.plot(*_broken(grey, step, xval, force), "-", color="0.75", lw=0.8,
                    label="not scored (transients)")
    ax.plot(xs, ms, "-", color="0.2", lw=1.0, label="measured")
    ax.plot(xs, mo, "-", color="tab:red", lw=1.0, alpha=0.85, label="model")
    ax.set_ylabel("force [N]")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    rm, nr = metrics.rmse(meas, model), metrics.nrmse(meas, model)
    head = title or (f"force vs {kind}" + ("" if level is None else f" at {level:.3g} A"))
    ax.set_title(f"{head}  (RMSE {rm:.1f} N, NRMSE {100 * nr:.2f} %)", fontsize=10)
    axr.plot(xs, mo - ms, "-", color="tab:blue", lw=0.8)
    axr.axhline(0.0, color="0.5", lw=0.8)
    axr.set_ylabel("residual [N]")
    axr.set_xlabel(label)
    axr.grid(True, alpha=0.3)
    fig.tight_layout()
    return fig


def levels_of(samples, tol_A: float = 0.05) -> list[float]:
    """Distinct current levels of a session (medians of segments, merged within tol)."""
    seg = samples["segment"].to_numpy()
    cur = samples["current_A"].to_numpy()
    meds = sorted(float(np.median(cur[seg == s])) for s in np.unique(seg))
    out: list[float] = []
    for m in meds:
        if not out or abs(m - out[-1]) > tol_A:
            out.append(m)
    return out


def save_comparison_plots(samples, predicted, out_dir, *, level: float | None = None,
                          kinds: Iterable[str] = ("time", "displacement", "velocity"),
                          mask: np.ndarray | None = None, prefix: str = "") -> list[Path]:
    """Write force-vs-time/displacement/velocity PNGs for one level (or every level when
    `level` is None and the session has several). Returns the written paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    levels = [level] if level is not None else levels_of(samples)
    written = []
    for lv in levels:
        tag = f"{round(lv, 3) + 0.0:g}A".replace(".", "p")   # + 0.0: no "-0"
        for kind in kinds:
            fig = comparison_figure(samples, predicted, kind=kind, level=lv, mask=mask)
            path = out / f"{prefix}force_vs_{kind}_{tag}.png"
            fig.savefig(path)
            written.append(path)
    return written
