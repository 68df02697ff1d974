"""A data-driven hint beyond the catalogue: sparse regression of the residual on a term library.

When no catalogue effect explains the residual, the residual is regressed on a small library of
candidate terms of displacement x, velocity v, acceleration a, sign and energy terms, by
sequentially thresholded least squares (STLSQ, as in SINDy): fit all terms, drop those whose
standardised coefficient is small, refit, repeat. The surviving terms, with their share of the
residual variance they explain, are a hint at the missing physics, e.g. "0.8·|v|·v" means a
quadratic (orifice-like) damping term is missing.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


@dataclass
class Term:
    name: str
    coefficient: float               # in SI units of force per unit of the term
    unit: str
    share: float                     # fraction of the residual variance this term alone explains


@dataclass
class SparseHint:
    terms: list[Term]
    explained: float                 # R² of the sparse model on the residual
    text: str

    def to_dict(self) -> dict:
        return asdict(self)


def term_library(x, v, a, heat_J=None, model_force=None, dt_s: float = 1e-3
                 ) -> dict[str, tuple[np.ndarray, str]]:
    """Candidate terms, each with the unit its coefficient carries (dF/dt over the sample
    interval `dt_s`)."""
    x = np.asarray(x, float) - np.median(x)
    v = np.asarray(v, float)
    a = np.asarray(a, float)
    vmax = float(np.percentile(np.abs(v), 99)) or 1.0
    lib = {
        "1": (np.ones_like(x), "N"),
        "x": (x, "N/m"), "x²": (x ** 2, "N/m²"), "x³": (x ** 3, "N/m³"),
        "v": (v, "N·s/m"), "|v|": (np.abs(v), "N·s/m"), "|v|·v": (np.abs(v) * v, "N·s²/m²"),
        "v³": (v ** 3, "N·s³/m³"),
        "sign(v)": (np.tanh(v / (0.02 * vmax)), "N"),
        "a": (a, "kg"),
        "x·v": (x * v, "N·s/m²"), "x·|v|": (x * np.abs(v), "N·s/m²"),
    }
    if heat_J is not None:
        q = np.asarray(heat_J, float)
        lib["Q·v"] = (q * v, "N·s/(m·J)")
        lib["Q·sign(v)"] = (q * np.tanh(v / (0.02 * vmax)), "N/J")
    if model_force is not None:
        f = np.asarray(model_force, float)
        lib["|F|"] = (np.abs(f), "1")
        lib["dF/dt"] = (np.gradient(f) / dt_s, "s")
    return lib


def stlsq(theta: np.ndarray, y: np.ndarray, threshold: float = 0.05,
          max_iter: int = 10) -> np.ndarray:
    """Sequentially thresholded least squares on standardised columns; returns coefficients
    for the standardised columns (zero where pruned)."""
    active = np.ones(theta.shape[1], bool)
    coef = np.zeros(theta.shape[1])
    ystd = float(np.std(y)) or 1.0
    for _ in range(max_iter):
        if not active.any():
            break
        sol, *_ = np.linalg.lstsq(theta[:, active], y, rcond=None)
        coef[:] = 0.0
        coef[active] = sol
        small = np.abs(coef) < threshold * ystd
        new_active = active & ~small
        if np.array_equal(new_active, active):
            break
        active = new_active
    return coef


def sparse_hint(residual, x, v, a, *, heat_J=None, model_force=None, dt_s: float = 1e-3,
                threshold: float = 0.05, max_points: int = 40000) -> SparseHint:
    r = np.asarray(residual, float)
    step = max(1, len(r) // max_points)
    lib = term_library(x, v, a, heat_J, model_force, dt_s)
    names = list(lib)
    cols = np.column_stack([lib[n][0][::step] for n in names])
    y = r[::step] - np.mean(r[::step])
    mean = cols.mean(axis=0)
    std = cols.std(axis=0)
    const = std == 0
    std[const] = 1.0
    theta = (cols - mean) / std
    theta[:, const] = 0.0
    coef_std = stlsq(theta, y, threshold)
    fitted = theta @ coef_std
    total = float(y @ y) or 1.0
    explained = 1.0 - float((y - fitted) @ (y - fitted)) / total
    terms = sorted((Term(names[j], float(coef_std[j] / std[j]), lib[names[j]][1],
                         float(np.dot(theta[:, j] * coef_std[j], y)) / total)
                    for j in np.flatnonzero(coef_std)), key=lambda t: -abs(t.share))
    if not terms or explained < 0.05:
        text = "no simple term explains the residual (it looks like noise)"
    else:
        parts = [f"{t.coefficient:.3g} {t.unit} × {t.name} ({100 * t.share:.0f} %)"
                 for t in terms[:4]]
        text = (f"the residual is {100 * explained:.0f} % explained by: " + ", ".join(parts))
    return SparseHint(terms, explained, text)
