"""A measured force–velocity table as the vehicle's damper, beside the fitted Spencer model.

    damper = load_table_damper("tables/damper_table.csv")     # `workbench characterise --export`
    simulate(paper(), road, damper, parse_control("skyhook"))

The table (fits.characterise.export, format 1) gives the force at each velocity per coil
current, extension (rebound) positive, tension positive, as the vehicle's suspension link. The
damper force is F(v_rel, u): linear in the velocity between rows (continued along the end
segments beyond them), linear in the field level u between current columns (held beyond the
first and last). It has no state: the stroke's history (the MR hysteresis loop, the Spencer
model's pre-yield) is not in a peak-velocity table. The field follows the command through a
first-order lag with the table's `field_time_constant_s` when it gives one (measured from the
current-step response), else at once.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class TableDamper:
    velocity_m_s: np.ndarray          # (n_v,) strictly increasing
    currents_A: np.ndarray            # (n_i,) strictly increasing
    force_N: np.ndarray               # (n_v, n_i)
    eta_1_s: float = float("inf")     # field lag 1/τ (inf: none)
    i_min: float = 0.0
    i_max: float = 1.0
    unit: str = "A"
    name: str = "table"
    notes: tuple[str, ...] = field(default=())

    def __post_init__(self):
        if not self.i_max >= self.i_min:
            raise ValueError("damper range needs i_max ≥ i_min")

    def with_range(self, i_min: float, i_max: float) -> TableDamper:
        return replace(self, i_min=float(i_min), i_max=float(i_max))

    def describe(self) -> str:
        lag = "no lag" if not np.isfinite(self.eta_1_s) else f"τ {1e3 / self.eta_1_s:.3g} ms"
        return (f"{self.name} (F–v table, {len(self.velocity_m_s)} velocities × "
                f"{len(self.currents_A)} currents, {self.i_min:g}–{self.i_max:g} {self.unit}, {lag})")

    def force(self, velocity_m_s, current_A: float) -> np.ndarray:
        """F(v, I) with the kernel's interpolation (for checks and plots)."""
        from workbench.vehicle.table_kernel import table_force
        v = np.atleast_1d(np.asarray(velocity_m_s, dtype=float))
        out = np.array([table_force(float(x), float(current_A), self.velocity_m_s,
                                    self.currents_A, self.force_N)[0] for x in v])
        return out if np.ndim(velocity_m_s) else out[0]


def load_table_damper(path) -> TableDamper:
    """The damper of a damper-table file; ValueError (one line naming the file) otherwise."""
    from fits.characterise.export import read_damper_table

    t = read_damper_table(path)
    tau = t.field_time_constant_s
    return TableDamper(np.ascontiguousarray(t.velocity_m_s, dtype=np.float64),
                       np.ascontiguousarray(t.currents_A, dtype=np.float64),
                       np.ascontiguousarray(t.force_N, dtype=np.float64),
                       1.0 / tau if tau else float("inf"), float(t.currents_A[0]),
                       float(t.currents_A[-1]), "A", Path(path).name,
                       ("the table's damper has no stroke history (no hysteresis loop)",))
