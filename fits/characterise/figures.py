"""Matplotlib figures of a characterisation, for the HTML and PDF reports: bare `Figure`s,
not pyplot's, so that importing this module (the GUI does) leaves matplotlib's backend alone
and no figure outlives its report."""
from __future__ import annotations

import matplotlib
import numpy as np
from matplotlib.figure import Figure

from fits.characterise.loops import closed  # (the GUI takes it from here too)

PASS_COLOUR, FAIL_COLOUR, MISSING_COLOUR = "#2ca02c", "#d62728", "#7f7f7f"


def _colours(n: int):
    cmap = matplotlib.colormaps["viridis"]
    return [cmap(0.1 + 0.75 * k / max(n - 1, 1)) for k in range(n)]


def _axes(ax, xlabel: str, ylabel: str | None = None, title: str | None = None, **title_kw):
    """Label an axes (and title it) and draw its grid."""
    ax.set_xlabel(xlabel)
    if ylabel:
        ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title, **title_kw)
    ax.grid(alpha=0.3)


def fv_figure(result, others=()):
    """Peak force against peak velocity per current, rebound solid, compression dashed (as
    magnitudes on one side, the way dyno software plots them), with the spec's targets and
    the curves of other runs (`others`: (label, result) pairs) in grey."""
    fig = Figure(figsize=(7.5, 5.0))
    ax = fig.subplots()
    levels = sorted({c.current_A for c in result.curves})
    cols = dict(zip(levels, _colours(len(levels))))
    net = result.gas_subtracted
    for c in result.curves:
        f = np.abs(c.force_net_N if net else c.force_N)
        ax.plot(c.speed_m_s, f, "-o" if c.direction == "rebound" else "--s", ms=4,
                color=cols[c.current_A], label=f"{c.current_A:g} A {c.direction}")
    for label, other in others:
        for c in other.curves:
            f = np.abs(c.force_net_N if other.gas_subtracted else c.force_N)
            ax.plot(c.speed_m_s, f, "-" if c.direction == "rebound" else "--", color="0.6", lw=1)
        ax.plot([], [], "-", color="0.6", lw=1, label=label)
    if result.spec is not None:
        for r in result.spec.rows:
            if r.velocity_m_s is None:
                continue
            colour = {"PASS": PASS_COLOUR, "FAIL": FAIL_COLOUR}.get(r.verdict, MISSING_COLOUR)
            mid = 0.5 * (r.lower + r.upper)
            ax.errorbar([r.velocity_m_s], [mid], yerr=[[mid - r.lower], [r.upper - mid]],
                        fmt="none", ecolor=colour, elinewidth=2.5, capsize=5)
            if r.measured is not None:
                ax.plot([r.velocity_m_s], [r.measured], "x", color=colour, ms=9, mew=2)
        ax.plot([], [], "|", color=PASS_COLOUR, ms=12, mew=2.5, label="spec band (pass)")
        ax.plot([], [], "|", color=FAIL_COLOUR, ms=12, mew=2.5, label="spec band (fail)")
    _axes(ax, "peak velocity [m/s]",
          "force at peak velocity [N]" + (" (gas subtracted)" if net else ""),
          "Characteristic: rebound (solid), compression (dashed)")
    ax.set_xlim(left=0)
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=7, ncol=2)
    return fig


def characteristic_loops(result) -> dict[float, list]:
    """The loops the views draw: the characteristic steps', by current level (every step's
    when the session has no characteristic step)."""
    loops = [lp for lp in result.loops if lp.test in ("", "characteristic")] or result.loops
    levels: dict[float, list] = {}
    tol = result.settings.level_tol_A
    for lp in sorted(loops, key=lambda q: (q.current_A, q.peak_velocity_m_s)):
        key = next((k for k in levels if abs(k - lp.current_A) <= tol), lp.current_A)
        levels.setdefault(key, []).append(lp)
    return levels


def loops_figure(result, max_panels: int = 4):
    """Force against displacement of each characteristic step's last evaluated cycle, one
    panel per current, every speed overlaid, with each loop's energy."""
    levels = characteristic_loops(result)
    keys = list(levels)[:max_panels]
    n = max(len(keys), 1)
    fig = Figure(figsize=(4.2 * n + 1, 4.4))
    axes = fig.subplots(1, n, squeeze=False, sharey=True)
    for ax, key in zip(axes[0], keys):
        ls = levels[key]
        for lp, c in zip(ls, _colours(len(ls))):
            x, f = closed(lp.x_m * 1e3, lp.force_N)
            ax.plot(x, f, color=c, lw=1.2,
                    label=f"{lp.peak_velocity_m_s:.3g} m/s: {lp.energy_J:.3g} J")
        _axes(ax, "displacement [mm]", title=f"{key:g} A", fontsize=10)
        ax.legend(fontsize=6.5, loc="lower right")
    axes[0, 0].set_ylabel("force [N]")
    fig.suptitle("Force–displacement loops (last evaluated cycle; energy per cycle)", fontsize=11)
    return fig


def energy_figure(result):
    fig = Figure(figsize=(10, 4))
    ax = fig.subplots(1, 2)
    levels = sorted({lp.current_A for lp in result.loops})
    for lv, colour in zip(levels, _colours(len(levels))):
        ls = sorted((lp for lp in result.loops if lp.current_A == lv),
                    key=lambda lp: lp.peak_velocity_m_s)
        v = [lp.peak_velocity_m_s for lp in ls]
        ax[0].plot(v, [lp.energy_J for lp in ls], "-o", ms=4, color=colour, label=f"{lv:g} A")
        ax[1].plot(v, [lp.c_eq_Ns_m for lp in ls], "-o", ms=4, color=colour)
    _axes(ax[0], "peak velocity [m/s]", "energy per cycle [J]")
    _axes(ax[1], "peak velocity [m/s]", "equivalent damping c_eq [N·s/m]")
    ax[0].legend(fontsize=7)
    return fig


def mr_figure(result):
    fig = Figure(figsize=(10, 4))
    ax = fig.subplots(1, 2)
    for direction, style in (("rebound", "-o"), ("compression", "--s")):
        ds = [d for d in result.dynamic_range if d.direction == direction]
        ax[0].plot([d.speed_m_s for d in ds], [d.ratio for d in ds], style, ms=4,
                   label=direction)
    _axes(ax[0], "peak velocity [m/s]", "dynamic range F(I_max)/F(I_min)", "Dynamic range")
    if result.dynamic_range:
        ax[0].legend(fontsize=7)
    for s in result.steps:
        ax[1].plot(s.time_ms, s.fraction, lw=1, ls="-" if s.reliable else ":",
                   label=f"{s.current_from_A:g}→{s.current_to_A:g} A: {s.response_time_s * 1e3:.1f} ms"
                         + ("" if s.reliable else " (not reliable)"))
    if result.steps:
        ax[1].plot(result.steps[0].time_ms, result.steps[0].current_fraction, color="k", lw=0.8,
                   alpha=0.5, label="current (first step)")
        for level in (0.9, 0.1):
            ax[1].axhline(level, color="0.5", ls=":", lw=0.8)
        ax[1].legend(fontsize=6.5)
        t90 = [s.response_time_s * 1e3 for s in result.steps if np.isfinite(s.response_time_s)]
        right = 5 * float(np.median(t90 or [100.0]))
        ax[1].set_xlim(-0.05 * right, right)
    _axes(ax[1], "time from t10 of the current [ms]", "force response (0 → 1)",
          "Current-step response")
    ax[1].set_ylim(-0.2, 1.3)
    return fig


def gas_friction_figure(result):
    fig = Figure(figsize=(10, 4))
    ax = fig.subplots(1, 2)
    g = result.gas
    if g is not None:
        ax[0].plot(g.position_m * 1e3, g.gas_force_N, "-o", ms=3, label="gas force (push-out)")
        ax[0].plot(g.position_m * 1e3, g.half_difference_N, "--", label="half difference (friction)")
        ax[0].legend(fontsize=7)
        ax[0].set_title(f"Gas force {g.gas_force_mid_N:.1f} N at mid-stroke, "
                        f"{g.stiffness_N_m:.0f} N/m", fontsize=9)
    _axes(ax[0], "displacement [mm]", "force [N]")
    f = result.friction
    if f is not None:
        sp = np.array([p.speed_m_s for p in f.points])
        ff = np.array([p.friction_N for p in f.points])
        ax[1].plot(sp * 1e3, ff, "o", label="measured")
        if f.friction_zero_speed_N is not None:
            xs = np.linspace(0, sp.max() * 1.1, 20)
            ax[1].plot(xs * 1e3, f.friction_zero_speed_N + f.viscous_Ns_m * xs, ":",
                       label=f"zero speed: {f.friction_zero_speed_N:.1f} N")
        ax[1].legend(fontsize=7)
        ax[1].set_title(f"Friction {f.friction_N:.1f} N at {f.speed_m_s * 1e3:.2g} mm/s",
                        fontsize=9)
    _axes(ax[1], "peak velocity [mm/s]", "friction (F_reb − F_comp)/2 [N]")
    ax[1].set_xlim(left=0)
    return fig


def thermal_figure(result):
    fig = Figure(figsize=(7.5, 4))
    ax = fig.subplots()
    for t in result.thermal:
        ax.plot(t.temperature_C, t.force_N, ".", ms=3,
                label=f"{t.current_A:g} A {t.direction}: {t.fade_pct_per_K:+.2f} %/K")
    _axes(ax, "temperature [°C]", "|force| at peak velocity [N]", "Force against temperature")
    if result.thermal:
        ax.legend(fontsize=7)
    return fig


def all_figures(result, others=()) -> list[tuple[str, object]]:
    """(file stem, figure) of every figure the result has data for."""
    out = []
    if result.curves:
        out.append(("characteristic", fv_figure(result, others)))
    if result.loops:
        out.append(("loops", loops_figure(result)))
        out.append(("energy", energy_figure(result)))
    if result.dynamic_range or result.steps:
        out.append(("mr", mr_figure(result)))
    if result.gas is not None or result.friction is not None:
        out.append(("gas_friction", gas_friction_figure(result)))
    if result.thermal:
        out.append(("thermal", thermal_figure(result)))
    return out
