"""Goodness-of-fit metrics, defined once for fitting, evaluation, the CLI and the GUI.

All functions take measured and predicted force arrays (N) of equal shape and an optional boolean
`mask` selecting the samples to score; non-finite predictions count as misses (they are scored,
with the residual replaced by the measured peak-to-peak, so a diverged model never looks good).

Definitions (n scored samples, e = predicted − measured):

    rmse  = sqrt(mean(e²))                                    [N]
    nrmse = rmse / (max(measured) − min(measured))            [fraction; ×100 for %]
    r2    = 1 − Σe² / Σ(measured − mean(measured))²
    aic   = n·ln(Σe²/n) + 2k                                  Gaussian log-likelihood form with the
    bic   = n·ln(Σe²/n) + k·ln(n)                             noise variance profiled out; k params

AIC/BIC drop the constant n·(1 + ln 2π), so they compare models on the SAME samples only.
"""
from __future__ import annotations

import math

import numpy as np


def _scored(measured, predicted, mask=None) -> tuple[np.ndarray, np.ndarray]:
    m = np.asarray(measured, dtype=float).reshape(-1)
    p = np.asarray(predicted, dtype=float).reshape(-1)
    if m.shape != p.shape:
        raise ValueError(f"measured ({m.size}) and predicted ({p.size}) differ in length")
    if mask is not None:
        sel = np.asarray(mask, dtype=bool).reshape(-1)
        m, p = m[sel], p[sel]
    keep = np.isfinite(m)
    return m[keep], p[keep]


def residuals(measured, predicted, mask=None) -> np.ndarray:
    m, p = _scored(measured, predicted, mask)
    e = p - m
    bad = ~np.isfinite(e)
    if bad.any():
        e[bad] = float(np.ptp(m)) if m.size else 1.0
    return e


def rmse(measured, predicted, mask=None) -> float:
    e = residuals(measured, predicted, mask)
    return float(np.sqrt(np.mean(e * e))) if e.size else float("nan")


def peak_to_peak(measured, mask=None) -> float:
    m, _ = _scored(measured, measured, mask)
    return float(np.ptp(m)) if m.size else float("nan")


def nrmse(measured, predicted, mask=None) -> float:
    """RMS error over the peak-to-peak of the measured force (a fraction, not %)."""
    ptp = peak_to_peak(measured, mask)
    return rmse(measured, predicted, mask) / ptp if ptp > 0 else float("nan")


def r2(measured, predicted, mask=None) -> float:
    m, _ = _scored(measured, predicted, mask)
    e = residuals(measured, predicted, mask)
    ss_tot = float(np.sum((m - m.mean()) ** 2)) if m.size else 0.0
    return 1.0 - float(np.sum(e * e)) / ss_tot if ss_tot > 0 else float("nan")


def information(rss: float, n: int, penalty: float) -> float:
    """n·ln(RSS/n) + penalty (Gaussian errors, variance profiled out): AIC with 2k, BIC with
    k·ln(n)."""
    return n * math.log(max(rss / n, 1e-300)) + penalty


def aic(measured, predicted, n_params: int, mask=None) -> float:
    e = residuals(measured, predicted, mask)
    return information(float(np.sum(e * e)), e.size, 2.0 * n_params) if e.size else math.nan


def bic(measured, predicted, n_params: int, mask=None) -> float:
    e = residuals(measured, predicted, mask)
    return (information(float(np.sum(e * e)), e.size, n_params * math.log(e.size))
            if e.size else math.nan)


def score(measured, predicted, n_params: int = 0, mask=None) -> dict[str, float]:
    """All metrics as one dict (the shape used in fit results, JSON files and the CLI)."""
    m, _ = _scored(measured, predicted, mask)
    return {
        "rmse_N": rmse(measured, predicted, mask),
        "nrmse": nrmse(measured, predicted, mask),
        "r2": r2(measured, predicted, mask),
        "aic": aic(measured, predicted, n_params, mask),
        "bic": bic(measured, predicted, n_params, mask),
        "n_samples": int(m.size),
        "n_params": int(n_params),
    }
