"""Residual views: where and how the model misses the measured force. Data only, no plotting.

`residual_views(t, x, v, a, current, force, model_force, ...)` returns a `ResidualViews` with

* `vs` — binned residual (mean, spread) against time, displacement, velocity, acceleration;
* `xv_maps` — per current level, the mean residual over the (displacement, velocity) plane;
* `cycles` — per-cycle mean and RMS residual and force amplitude over the session (trends);
* `spectrum` — power spectral density of the residual (Welch);
* `correlations` — correlation of the residual with each catalogue effect's regressor, i.e. the
  shape the effect's signature predicts (REFERENCE §6);
* `where` — error per level and per part of the loop (reversals, fast strokes, stroke ends).

These feed the CLI report (fits.report.diagnosis) and the GUI alike.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import welch

RESIDUAL = "measured − model"       # the sign convention everywhere


@dataclass
class Binned:
    centers: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    count: np.ndarray


@dataclass
class XVMap:
    current_A: float
    x_edges: np.ndarray
    v_edges: np.ndarray
    mean: np.ndarray                 # shape (len(x_edges)-1, len(v_edges)-1), NaN where empty
    rmse_N: float


@dataclass
class CycleTrend:
    time_s: np.ndarray               # cycle mid times
    mean_N: np.ndarray
    rms_N: np.ndarray
    force_amplitude_N: np.ndarray    # half peak-to-peak of the measured force per cycle
    model_amplitude_N: np.ndarray
    current_A: np.ndarray
    slope_N_per_s: float             # trend of the per-cycle mean residual over the session


@dataclass
class ResidualViews:
    time_s: np.ndarray               # decimated raw series, for scatter plots
    residual_N: np.ndarray
    displacement_m: np.ndarray
    velocity_m_s: np.ndarray
    acceleration_m_s2: np.ndarray
    vs: dict[str, Binned]
    xv_maps: list[XVMap]
    cycles: CycleTrend
    spectrum_freq_Hz: np.ndarray
    spectrum_psd: np.ndarray         # N²/Hz
    correlations: dict[str, float]
    where: dict
    rmse_N: float
    sign: str = RESIDUAL


def binned(values: np.ndarray, residual: np.ndarray, bins: int = 40) -> Binned:
    lo, hi = np.percentile(values, [0.5, 99.5])
    if hi <= lo:
        hi = lo + 1e-12
    edges = np.linspace(lo, hi, bins + 1)
    k = np.clip(np.digitize(values, edges) - 1, 0, bins - 1)
    count = np.bincount(k, minlength=bins).astype(float)
    s1 = np.bincount(k, residual, minlength=bins)
    s2 = np.bincount(k, residual ** 2, minlength=bins)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = s1 / count
        std = np.sqrt(np.maximum(s2 / count - mean ** 2, 0.0))
    return Binned(0.5 * (edges[:-1] + edges[1:]), mean, std, count)


def current_levels(current: np.ndarray, tol_A: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    """Level id per sample and the levels: currents rounded to groups within `tol_A`."""
    reps = []
    for c in np.unique(np.round(current, 3)):
        if not reps or c - reps[-1] > tol_A:
            reps.append(c)
    reps = np.array(reps)
    return np.abs(current[:, None] - reps[None, :]).argmin(axis=1), reps


def xv_maps(x, v, current, residual, bins: int = 16) -> list[XVMap]:
    ids, reps = current_levels(current)
    out = []
    for k, c in enumerate(reps):
        m = ids == k
        if m.sum() < 50:
            continue
        xe = np.linspace(*np.percentile(x[m], [0.5, 99.5]), bins + 1)
        ve = np.linspace(*np.percentile(v[m], [0.5, 99.5]), bins + 1)
        s, _, _ = np.histogram2d(x[m], v[m], [xe, ve], weights=residual[m])
        n, _, _ = np.histogram2d(x[m], v[m], [xe, ve])
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = np.where(n > 0, s / n, np.nan)
        out.append(XVMap(float(c), xe, ve, mean, float(np.sqrt(np.mean(residual[m] ** 2)))))
    return out


def cycle_bounds(v: np.ndarray) -> np.ndarray:
    """Sample indices where the velocity crosses zero upwards: one cycle between two of them."""
    s = np.sign(v)
    up = np.flatnonzero((s[:-1] <= 0) & (s[1:] > 0)) + 1
    if up.size < 2:
        return up
    # drop crossings made by noise: keep those at least a fifth of the median period apart
    keep = [up[0]]
    min_gap = 0.2 * np.median(np.diff(up))
    for i in up[1:]:
        if i - keep[-1] >= min_gap:
            keep.append(i)
    return np.array(keep)


def cycle_trend(t, v, current, force, model_force) -> CycleTrend:
    b = cycle_bounds(v)
    r = force - model_force
    rows = [(0.5 * (t[lo] + t[hi - 1]), np.mean(r[lo:hi]), np.sqrt(np.mean(r[lo:hi] ** 2)),
             0.5 * np.ptp(force[lo:hi]), 0.5 * np.ptp(model_force[lo:hi]), np.median(current[lo:hi]))
            for lo, hi in zip(b[:-1], b[1:]) if hi - lo >= 8]
    mids, means, rms, amp, mamp, cur = np.array(rows, float).reshape(-1, 6).T
    slope = float(np.polyfit(mids, means, 1)[0]) if mids.size > 2 else 0.0
    return CycleTrend(mids, means, rms, amp, mamp, cur, slope)


def _corr(a: np.ndarray, b: np.ndarray) -> float:
    a = a - a.mean()
    b = b - b.mean()
    den = np.sqrt((a @ a) * (b @ b))
    return float(a @ b / den) if den > 0 else 0.0


def signature_regressors(t, x, v, a, current, model_force) -> dict[str, np.ndarray]:
    """For each catalogue effect, the residual shape its signature predicts (to first order)."""
    dt = float(np.median(np.diff(t)))
    vmax = np.percentile(np.abs(v), 99) or 1.0
    dfdt = np.gradient(model_force, t)
    heat = np.cumsum(np.abs(model_force * v)) * dt
    # time since the last current step, as an exponentially fading transient
    steps = np.flatnonzero(np.abs(np.diff(current)) > 0.05) + 1
    since = np.full(len(t), np.inf)
    for s in steps:
        since[s:] = np.minimum(since[s:], t[s:] - t[s])
    transient = np.where(np.isfinite(since), np.exp(-since / 0.03), 0.0) * np.sign(
        np.gradient(current)).cumsum().clip(-1, 1) * np.sign(model_force)
    xc = x - np.median(x)
    rev = np.exp(-np.abs(v) / (0.05 * vmax)) * np.sign(model_force)
    return {
        "fluid_inertia": a,
        "coulomb_friction": np.tanh(v / (0.02 * vmax)),
        "gas_spring": xc ** 2,
        "asymmetric_damping": np.abs(model_force),
        "free_play": -rev,
        "current_lag": -transient,
        "thermal_fade": -heat * np.sign(model_force) * np.abs(v) / vmax,
        "channel_skew": -dfdt,
    }


def where_it_fails(x, v, current, residual) -> dict:
    """RMS residual per current level and per part of the loop."""
    ids, reps = current_levels(current)
    vmax = np.percentile(np.abs(v), 99) or 1.0
    xs = np.abs(x - np.median(x))
    xmax = np.percentile(xs, 99) or 1.0
    parts = {
        "reversals (|v| < 15 % of peak)": np.abs(v) < 0.15 * vmax,
        "fast strokes (|v| > 60 % of peak)": np.abs(v) > 0.6 * vmax,
        "positive velocity": v > 0.15 * vmax,
        "negative velocity": v < -0.15 * vmax,
        "stroke ends (|x| > 80 % of amplitude)": xs > 0.8 * xmax,
        "mid-stroke (|x| < 30 % of amplitude)": xs < 0.3 * xmax,
    }
    rms = lambda m: float(np.sqrt(np.mean(residual[m] ** 2))) if m.any() else float("nan")
    total = rms(np.ones_like(residual, bool))
    stroking = np.abs(v) > 0.15 * vmax
    levels = [{"current_A": float(c), "rmse_N": rms(ids == k),
               "yield_misfit_N": yield_misfit(residual, v, (ids == k) & stroking)}
              for k, c in enumerate(reps)]
    loop = {name: rms(m) for name, m in parts.items()}
    worst_part = max(loop, key=loop.get)
    return {"rmse_N": total, "levels": levels, "loop_parts": loop,
            "worst_level_A": max(levels, key=lambda d: d["rmse_N"])["current_A"] if levels else None,
            "worst_part": worst_part,
            "summary": _where_sentence(total, levels, loop, worst_part)}


def yield_misfit(residual: np.ndarray, v: np.ndarray, mask: np.ndarray) -> float:
    """How far the measured yield force sits above the model's (N): the residual's mean in the
    direction of motion, mean(r·sign(v)), over the stroking samples of `mask`."""
    return float(np.mean(residual[mask] * np.sign(v[mask]))) if mask.any() else float("nan")


#: per-level yield-force misfits this far from a straight line in the current (against the
#: overall RMS), at three levels or more, say that the force does not follow the model's law
CURRENT_LAW_MISFIT = 0.5


def current_law_sentence(levels: list[dict], total: float) -> str | None:
    """A sentence when the yield force misses the model's current law level by level, beyond
    what a straight line in the current takes up (the same misfit at every level is a
    friction, one growing with the current a law's slope; a saturating coil under a linear
    law bends: −, +, +, − along the current)."""
    known = [d for d in levels if np.isfinite(d["yield_misfit_N"])]
    if len(known) < 3 or not total > 0:
        return None
    u = np.array([d["current_A"] for d in known])
    m = np.array([d["yield_misfit_N"] for d in known])
    bend = m - np.polyval(np.polyfit(u, m, 1), u)
    if np.abs(bend).max() < CURRENT_LAW_MISFIT * total:
        return None
    values = ", ".join(f"{d['yield_misfit_N']:+.0f} N at {d['current_A']:g} A" for d in known)
    return (f"The yield force misses the model's current law level by level ({values}): the "
            "damper's force does not follow it (a coil that saturates, or a law too simple); "
            "a per-level fit (mode per_level) follows each level.")


def _where_sentence(total, levels, loop, worst_part) -> str:
    if not levels:
        return "no data"
    bad = [d for d in levels if d["rmse_N"] > 1.3 * total]
    lv = ("worst at " + ", ".join(f"{d['current_A']:g} A" for d in bad)) if bad else \
        "spread evenly over the current levels"
    ratio = loop[worst_part] / total if total > 0 else 1.0
    law = current_law_sentence(levels, total)
    return (f"Residual RMS {total:.1f} N, {lv}; largest in the {worst_part} "
            f"({ratio:.1f}× the overall RMS)." + (f" {law}" if law else ""))


def residual_views(t, x, v, a, current, force, model_force, *, mask=None,
                   max_points: int = 20000) -> ResidualViews:
    """All views of `force − model_force` over the samples selected by `mask`."""
    t, x, v, a, current, force, model_force = (np.asarray(z, float) for z in
                                               (t, x, v, a, current, force, model_force))
    m = np.ones(len(t), bool) if mask is None else np.asarray(mask, bool)
    r = force - model_force
    rm = r[m]
    vs = {"time_s": binned(t[m], rm, 60), "displacement_m": binned(x[m], rm),
          "velocity_m_s": binned(v[m], rm), "acceleration_m_s2": binned(a[m], rm)}
    maps = xv_maps(x[m], v[m], current[m], rm)
    cycles = cycle_trend(t, v, current, force, model_force)
    dt = float(np.median(np.diff(t)))
    nper = int(min(len(rm), max(256, 2 ** int(np.log2(max(len(rm) // 8, 256))))))
    freq, psd = welch(rm - rm.mean(), fs=1.0 / dt, nperseg=nper)
    regs = signature_regressors(t, x, v, a, current, model_force)
    corr = {k: _corr(rm, g[m]) for k, g in regs.items()}
    step = max(1, int(m.sum() // max_points))
    idx = np.flatnonzero(m)[::step]
    return ResidualViews(t[idx], r[idx], x[idx], v[idx], a[idx], vs, maps, cycles, freq, psd,
                         corr, where_it_fails(x[m], v[m], current[m], rm),
                         float(np.sqrt(np.mean(rm ** 2))))
