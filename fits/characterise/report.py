"""The characterisation report: an HTML page with PNG figures, and a PDF of the same figures
and tables (matplotlib's own PDF backend: no other library).

    write_report(result, "report/", pdf=True) -> [report/index.html, ..., report/report.pdf]
"""
from __future__ import annotations

import html
import math
from pathlib import Path

from fits.characterise import figures

CSS = ("body{font-family:sans-serif;max-width:1100px;margin:1em auto;color:#222}"
       "table{border-collapse:collapse;margin:.5em 0 1.5em;font-size:13px}"
       "td,th{border:1px solid #ccc;padding:3px 7px;text-align:right}"
       "th{background:#f0f0f0}td.l,th.l{text-align:left}"
       ".PASS{background:#d8f5d8}.FAIL{background:#f9d0d0}.NOT{background:#eee}"
       ".banner{font-size:20px;padding:.4em .8em;display:inline-block;border-radius:4px}"
       "img{max-width:100%}")
VERDICT_COLOURS = {"PASS": "#d8f5d8", "FAIL": "#f9d0d0"}      # else #eee (as .NOT)
PDF_ROWS = 28                                                   # table rows per PDF page


def cell_text(v) -> str:
    """A table cell as text: numbers to 4 digits, nothing (or not finite) as a dash."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def _f(v) -> str:
    return html.escape(cell_text(v))


def _cells(tag: str, texts) -> str:
    """One row's cells: the first left-aligned (class l), the rest right-aligned."""
    return "".join(f'<{tag} class="{"" if k else "l"}">{c}</{tag}>' for k, c in enumerate(texts))


def _table(header: list[str], rows: list[list], classes=None) -> str:
    body = "".join((f'<tr class="{classes[n]}">' if classes else "<tr>")
                   + _cells("td", map(_f, r)) + "</tr>" for n, r in enumerate(rows))
    return f"<table><tr>{_cells('th', map(html.escape, header))}</tr>{body}</table>"


def sections(result) -> list[tuple[str, list[str], list[list], list[str] | None]]:
    """(title, header, rows, row classes) of every table, for HTML and PDF alike."""
    out = []

    def add(title, header, rows, classes=None):
        out.append((title, header, rows, classes))

    if result.spec is not None:
        add(f"Spec {result.spec.name}: {result.spec.verdict}",
            ["item", "condition", "target", "measured", "unit", "verdict", "note"],
            [[r.item, r.condition, r.target, r.measured, r.unit, r.verdict, r.note]
             for r in result.spec.rows],
            [r.verdict.split()[0] for r in result.spec.rows])
    net = result.gas_subtracted
    add("Characteristic points",
        ["step", "current [A]", "direction", "peak velocity [m/s]", "force [N]",
         "net force [N]" if net else "net force [N] (no gas test)", "peak force [N]",
         "cycles", "temperature [°C]"],
        [[p.label, p.current_A, p.direction, p.velocity_m_s, p.force_N,
          p.force_net_N if net else None, p.peak_force_N, p.n_cycles, p.temperature_C]
         for p in result.points])
    add("Loops: energy per cycle and equivalent damping",
        ["step", "current [A]", "frequency [Hz]", "amplitude [mm]", "peak velocity [m/s]",
         "energy [J]", "c_eq [N·s/m]", "power [W]", "fullness"],
        [[lp.label, lp.current_A, lp.frequency_Hz, lp.amplitude_m * 1e3, lp.peak_velocity_m_s,
          lp.energy_J, lp.c_eq_Ns_m, lp.power_W, lp.fullness] for lp in result.loops])
    add("Loop quality",
        ["step", "current [A]", "empty stroke top [mm]", "bottom [mm]", "largest [% stroke]",
         "δ rebound [%]", "δ compression [%]", "flags"],
        [[q.label, q.current_A, q.empty_stroke_top_m * 1e3, q.empty_stroke_bottom_m * 1e3,
          100 * q.empty_stroke_fraction, q.fluctuation_rebound_pct,
          q.fluctuation_compression_pct,
          ", ".join(n for n, on in (("empty stroke", q.empty_stroke_flag),
                                    ("fluctuation", q.fluctuation_flag)) if on) or "–"]
         for q in result.quality])
    if (g := result.gas) is not None:
        add("Gas force", ["quantity", "value"],
            [["gas force at mid-stroke (pushing the rod out) [N]", g.gas_force_mid_N],
             ["gas stiffness [N/m]", g.stiffness_N_m],
             ["measured at peak velocity up to [m/s]", g.speed_m_s],
             ["steps", ", ".join(str(s + 1) for s in g.segments)]])
    if (f := result.friction) is not None:
        add("Friction", ["step", "current [A]", "peak velocity [mm/s]", "friction [N]"],
            [[p.segment + 1, p.current_A, p.speed_m_s * 1e3, p.friction_N] for p in f.points]
            + [["at zero speed (viscous share out)", None, 0.0, f.friction_zero_speed_N]])
    if result.dynamic_range:
        add("Dynamic range", ["direction", "peak velocity [m/s]", "I low [A]", "I high [A]",
                              "F low [N]", "F high [N]", "ratio"],
            [[d.direction, d.speed_m_s, d.current_low_A, d.current_high_A, d.force_low_N,
              d.force_high_N, d.ratio] for d in result.dynamic_range])
    if result.steps:
        add("Current-step response", ["step", "t10 current [s]", "response t10→t90 [ms]",
                                      "rise t10→t90 force [ms]", "overshoot [%]", "note"],
            [[f"{s.current_from_A:g} → {s.current_to_A:g} A", s.t10_current_s,
              s.response_time_s * 1e3, s.rise_time_s * 1e3, s.overshoot_pct, s.note]
             for s in result.steps])
    if result.hysteresis:
        add("Hysteresis (current up vs down)",
            ["direction", "current [A]", "F up [N]", "F down [N]", "difference [N]",
             "of range [%]"],
            [[h.direction, h.current_A, h.force_up_N, h.force_down_N, h.difference_N,
              h.share_of_range_pct] for h in result.hysteresis])
    if result.thermal:
        add("Force against temperature",
            ["current [A]", "direction", "T min [°C]", "T max [°C]", "slope [N/K]", "fade [%/K]"],
            [[t.current_A, t.direction, t.t_min_C, t.t_max_C, t.slope_N_K, t.fade_pct_per_K]
             for t in result.thermal])
    return out


def write_html(result, out: Path, images: list[str]) -> Path:
    forces = "net of the measured gas force (raw kept)" if result.gas_subtracted else "as recorded"
    parts = [f"<!doctype html><meta charset='utf-8'><title>Characterisation "
             f"{html.escape(result.session_id)}</title><style>{CSS}</style>",
             f"<h1>Damper characterisation</h1><p>session {html.escape(result.session_id)} "
             f"({html.escape(result.source)}); compression = "
             f"{html.escape(result.settings.compression.replace('_', ' '))}; evaluation window "
             f"±{100 * result.settings.window_fraction:g} % of the stroke around mid-stroke; "
             f"forces {forces}.</p>"]
    if result.spec is not None:
        v = result.spec.verdict
        c = result.spec.counts()
        parts.append(f"<p class='banner' style='background:{VERDICT_COLOURS.get(v, '#eee')}'>"
                     f"{html.escape(result.spec.name)}: "
                     f"<b>{v}</b> ({c['PASS']} pass, {c['FAIL']} fail, {c['NOT MEASURED']} not "
                     "measured)</p>")
    parts += [f"<p><img src='{html.escape(name)}' alt='{html.escape(name)}'></p>" for name in images]
    for title, header, rows, classes in sections(result):
        if rows:
            parts.append(f"<h2>{html.escape(title)}</h2>" + _table(header, rows, classes))
    if result.notes:
        parts.append("<h2>Notes</h2><ul>" + "".join(f"<li>{html.escape(n)}</li>"
                                                    for n in result.notes) + "</ul>")
    page = out / "index.html"
    page.write_text("\n".join(parts), encoding="utf-8")
    return page


def write_pdf(result, out: Path, figs) -> Path | None:
    """report.pdf: the figures, then the tables; None, and no file, when there is nothing to
    put in it (no figure, no table row)."""
    from matplotlib.backends.backend_pdf import PdfPages
    from matplotlib.figure import Figure

    path = out / "report.pdf"
    path.unlink(missing_ok=True)        # an earlier report's PDF is not this one's
    tables = sections(result)
    if not figs and not any(rows for _, _, rows, _ in tables):
        return None
    with PdfPages(path) as pdf:
        for _, fig in figs:
            pdf.savefig(fig)
        for title, header, rows, classes in tables:
            for start in range(0, len(rows), PDF_ROWS):
                chunk = rows[start:start + PDF_ROWS]
                fig = Figure(figsize=(11.7, 8.3))
                ax = fig.subplots()
                ax.axis("off")
                ax.set_title(title + (" (continued)" if start else ""), loc="left")
                cells = [[cell_text(c) for c in r] for r in chunk]
                tab = ax.table(cellText=cells, colLabels=header, loc="upper left",
                               cellLoc="right")
                tab.auto_set_font_size(False)
                tab.set_fontsize(7)
                tab.scale(1, 1.25)
                if classes:
                    for k, cls in enumerate(classes[start:start + PDF_ROWS]):
                        for j in range(len(header)):
                            tab[k + 1, j].set_facecolor(VERDICT_COLOURS.get(cls, "#eee"))
                pdf.savefig(fig)
    return path


def write_report(result, out_dir, *, others=(), pdf: bool = False) -> list[Path]:
    """Figures as PNG, index.html, and report.pdf with `pdf` (unless it would be empty);
    returns the files written."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    figs = figures.all_figures(result, others)
    written = [out / f"{stem}.png" for stem, _ in figs]
    for (_, fig), p in zip(figs, written):
        fig.tight_layout()
        fig.savefig(p, dpi=110)
    written.append(write_html(result, out, [p.name for p in written]))
    if pdf and (pdf_path := write_pdf(result, out, figs)) is not None:
        written.append(pdf_path)
    return written
