"""Where a ride run drives the fitted damper beyond the data it was fitted on.

A fit file carries `data_range` (fits.estimation.fitfile.data_range): the [min, max] of the stroke,
stroke velocity, current and force of the samples the model was fitted to. Over a bump the
suspension can reach velocities several times those of a characterisation test; there the
forces are the model's extrapolation, and the comfort figures rest on them.
"""
from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from workbench.vehicle.model import N_BODIES, SPRUNG, UNSPRUNG

#: a run may exceed the fitted span by this fraction before it is called extrapolation
MARGIN = 0.10

_SHOWN = {"velocity_m_s": ("stroke velocity", 1e3, "mm/s"),
          "displacement_m": ("stroke", 1e3, "mm"),
          "force_N": ("damper force", 1e-3, "kN")}


def _figure(value: float) -> str:
    return f"{value:,.0f}" if abs(value) >= 100 else f"{value:.3g}"


def stroke_of(run) -> dict[str, np.ndarray]:
    """The damper's stroke, stroke velocity and force over a run (SimResult)."""
    s = run.states
    return {"displacement_m": s[:, SPRUNG] - s[:, UNSPRUNG],
            "velocity_m_s": s[:, N_BODIES + SPRUNG] - s[:, N_BODIES + UNSPRUNG],
            "force_N": np.asarray(run.damper_force_N, float)}


def extrapolation_notes(data_range: Mapping[str, list[float]] | None, run) -> list[str]:
    """One sentence per channel the run drives beyond the fitted data (relative stroke is
    not checked: the car's static deflection shifts it); [] when it stays inside or the fit
    file says nothing of its data."""
    if not data_range:
        return []
    notes = []
    seen = stroke_of(run)
    for name in ("velocity_m_s", "force_N"):
        if name not in data_range:
            continue
        lo, hi = data_range[name]
        span = max(abs(lo), abs(hi))
        values = seen[name][np.isfinite(seen[name])]
        if values.size == 0 or span <= 0:
            continue
        peak = float(np.max(np.abs(values)))
        if peak > (1.0 + MARGIN) * span:
            what, scale, unit = _SHOWN[name]
            notes.append(f"the {what} reaches {_figure(scale * peak)} {unit}, {peak / span:.1f}× "
                         f"the ±{_figure(scale * span)} {unit} of the data the damper was fitted "
                         "on: the forces there are the model's extrapolation")
    return notes
