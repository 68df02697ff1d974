"""Render a diagnosis to PNG figures (matplotlib, Agg) and a short HTML page."""
from __future__ import annotations

import html
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from fits.diagnosis.residuals import ResidualViews
from fits.model.effects import EFFECTS
from fits.report.comparison import KINDS


def _subplots(figsize, *grid, **kw):
    """A bare Figure and its axes: it renders with Agg on savefig, without pyplot, so making a
    report never switches the backend of a GUI that also uses matplotlib."""
    fig = Figure(figsize=figsize)
    return fig, fig.subplots(*grid, **kw)


def _save(fig, path: Path, layout: bool = True) -> str:
    if layout:
        fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path.name


def plot_vs(views: ResidualViews, out: Path) -> str:
    fig, axes = _subplots((11, 7), 2, 2)
    # the comparison plots' axes (time, displacement, velocity), and the acceleration
    specs = [*KINDS.values(), ("acceleration_m_s2", "acceleration [m/s²]", 1.0)]
    for ax, (key, label, k) in zip(axes.flat, specs):
        ax.plot(getattr(views, key) * k, views.residual_N, ".", ms=1, alpha=0.25, color="0.5")
        b = views.vs[key]
        ax.plot(b.centers * k, b.mean, "-", color="C3", lw=2, label="bin mean")
        ax.axhline(0, color="k", lw=0.6)
        ax.set_xlabel(label)
        ax.set_ylabel("residual [N]")
    axes[0, 0].legend(loc="upper right")
    fig.suptitle(f"Residual ({views.sign}), RMS {views.rmse_N:.1f} N")
    return _save(fig, out / "residual_vs.png")


def plot_maps(views: ResidualViews, out: Path) -> str:
    maps = views.xv_maps
    n = max(len(maps), 1)
    fig, axes = _subplots((3.2 * n + 1, 3.4), 1, n, squeeze=False)
    lim = max((np.nanmax(np.abs(m.mean)) for m in maps if np.isfinite(m.mean).any()),
              default=1.0)
    im = None
    for ax, m in zip(axes[0], maps):
        im = ax.pcolormesh(m.x_edges * 1e3, m.v_edges * 1e3, m.mean.T, cmap="RdBu_r",
                           vmin=-lim, vmax=lim, shading="flat")
        ax.set_title(f"{m.current_A:g} A · RMS {m.rmse_N:.1f} N", fontsize=9)
        ax.set_xlabel("x [mm]")
    axes[0, 0].set_ylabel("v [mm/s]")
    if im is not None:
        fig.colorbar(im, ax=axes[0].tolist(), label="mean residual [N]")
    return _save(fig, out / "residual_xv_maps.png", layout=False)   # colorbar spans all axes


def plot_cycles(views: ResidualViews, out: Path) -> str:
    c = views.cycles
    fig, (a1, a2) = _subplots((10, 5.5), 2, 1, sharex=True)
    a1.plot(c.time_s, c.mean_N, ".-", label="mean per cycle")
    a1.plot(c.time_s, c.rms_N, ".-", label="RMS per cycle")
    a1.axhline(0, color="k", lw=0.6)
    a1.set_ylabel("residual [N]")
    a1.legend()
    a1.set_title(f"Per-cycle trend (slope of the mean {c.slope_N_per_s:.3g} N/s)")
    with np.errstate(invalid="ignore", divide="ignore"):
        a2.plot(c.time_s, c.force_amplitude_N / c.model_amplitude_N, ".-", color="C2")
    a2.set_ylabel("measured / model amplitude")
    a2.set_xlabel("time [s]")
    return _save(fig, out / "residual_cycles.png")


def plot_spectrum(views: ResidualViews, out: Path) -> str:
    fig, ax = _subplots((8, 3.8))
    ax.semilogy(views.spectrum_freq_Hz[1:], views.spectrum_psd[1:])
    ax.set_xlim(0, min(60.0, views.spectrum_freq_Hz[-1]))
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("residual PSD [N²/Hz]")
    return _save(fig, out / "residual_spectrum.png")


def plot_correlations(views: ResidualViews, out: Path) -> str:
    names = list(views.correlations)
    vals = [views.correlations[n] for n in names]
    fig, ax = _subplots((8, 3.8))
    ax.barh(names, vals, color=["C3" if v > 0 else "C0" for v in vals])
    ax.axvline(0, color="k", lw=0.6)
    ax.set_xlabel("correlation of the residual with the effect's signature")
    return _save(fig, out / "residual_correlations.png")


def plot_candidates(result: dict, out: Path) -> str:
    cands = result.get("candidates", [])[::-1]          # the best at the top
    fig, ax = _subplots((8, 3.8))
    ax.barh([c["effect"] for c in cands], [c["validation_rmse_N"] for c in cands],
            color=["C2" if c["significant"] else "0.6" for c in cands])
    ref = result.get("reference", result.get("base", {})).get("validation_rmse_N")
    if ref:
        ax.axvline(ref, color="k", ls="--", lw=1, label="base (refitted)")
        ax.legend(loc="lower right")
    ax.set_xlabel("validation RMSE with the effect added [N] (green: significant)")
    return _save(fig, out / "candidates.png")


def plot_history(history: list[dict], out: Path) -> str:
    fig, ax = _subplots((7, 3.8))
    labels = [h["label"] for h in history]
    ax.plot(labels, [h["validation_rmse_N"] for h in history], "o-", label="validation")
    ax.plot(labels, [h["rmse_N"] for h in history], "s--", label="training")
    ax.set_ylabel("RMSE [N]")
    ax.set_ylim(bottom=0)
    ax.legend()
    ax.set_title("Error as effects are added")
    return _save(fig, out / "history.png")


def write_report(out_dir, views: ResidualViews, result: dict, *, hint_text: str = "",
                 title: str = "Damper model diagnosis") -> Path:
    """All figures and `index.html` into `out_dir`; returns the HTML path."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    figs = [plot_vs(views, out), plot_maps(views, out), plot_cycles(views, out),
            plot_spectrum(views, out), plot_correlations(views, out)]
    if result.get("candidates"):
        figs.insert(0, plot_candidates(result, out))
    if len(result.get("history", [])) > 1:
        figs.insert(0, plot_history(result["history"], out))
    verdict = result.get("verdict")
    esc = html.escape
    if verdict:
        eff = EFFECTS[verdict]
        head = (f"<p><b>Most likely missing effect: {esc(verdict)}</b>. {esc(eff.explanation)}"
                f"<br>Where it shows: {esc(eff.signature)}.</p>")
    elif result.get("candidates"):
        head = "<p><b>No missing effect found</b> among the catalogue.</p>"
    else:
        head = ""
    rows = "".join(
        f"<tr><td>{esc(c['effect'])}</td><td>{c['validation_rmse_N']:.2f}</td>"
        f"<td>{c['delta_bic']:.1f}</td><td>{100 * c.get('validation_gain', 0):.1f} %</td>"
        f"<td>{'yes' if c['significant'] else 'no'}</td></tr>"
        for c in result.get("candidates", []))
    base = result.get("base", {})
    table = (f"<table border=1 cellpadding=4><tr><th>effect</th><th>validation RMSE [N]</th>"
             f"<th>ΔBIC</th><th>validation gain</th><th>significant</th></tr>{rows}</table>"
             if rows else "")
    where = views.where.get("summary", "")
    body = (f"<h1>{esc(title)}</h1>{head}"
            f"<p>Base model: RMSE {base.get('rmse_N', float('nan')):.2f} N, validation "
            f"{base.get('validation_rmse_N', float('nan')):.2f} N. {esc(result.get('rule', ''))}</p>"
            f"{table}<p>{esc(where)}</p>"
            + (f"<p>Data-driven hint: {esc(hint_text)}</p>" if hint_text else "")
            + "".join(f'<p><img src="{f}" style="max-width:100%"></p>' for f in figs))
    page = out / "index.html"
    page.write_text(f"<!doctype html><html><head><meta charset='utf-8'><title>{esc(title)}"
                    f"</title></head><body style='font-family:sans-serif'>{body}</body></html>",
                    encoding="utf-8")
    return page
