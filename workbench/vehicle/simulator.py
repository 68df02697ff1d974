"""Run the vehicle over a road: passive or with an MR damper and a semi-active law."""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from scipy.linalg import expm

from workbench.vehicle import kernel
from workbench.vehicle.control import Control, MRDamper
from workbench.vehicle.model import BODIES, N_BODIES, N_STATES, SPRUNG, UNSPRUNG, VehicleParams, state_space
from workbench.vehicle.table_damper import TableDamper

DEFAULT_DT_OUT_S = 1e-3
DEFAULT_SUBSTEPS = 2          # 0.5 ms integration step at 1 kHz output (see docs/results/vehicle.md)


@lru_cache(maxsize=64)
def discretise(params: VehicleParams, h_s: float, suspension_damping: bool = True):
    """(Φ, Γ0, Γ1, A, B): first-order-hold exact discretisation over a step h (as lsim does)."""
    A, B = state_space(params, suspension_damping=suspension_damping)
    n, m = A.shape[0], B.shape[1]
    big = np.zeros((n + 2 * m, n + 2 * m))
    big[:n, :n] = A * h_s
    big[:n, n:n + m] = B * h_s
    big[n:n + m, n + m:] = np.eye(m)
    e = expm(big)
    phi = e[:n, :n]
    gamma1 = e[:n, n:n + m]         # ∫ e^{Aσ} dσ B
    gamma2 = e[:n, n + m:]          # ∫ e^{Aσ}(h − σ)/h dσ B  (ramp part)
    g1 = gamma2
    g0 = gamma1 - gamma2
    return (np.ascontiguousarray(phi), np.ascontiguousarray(g0), np.ascontiguousarray(g1),
            np.ascontiguousarray(A), np.ascontiguousarray(B))


@dataclass
class SimResult:
    """One run. Arrays share the time axis; accelerations are absolute, m/s², per body."""

    time_s: np.ndarray
    states: np.ndarray             # (n, 14): positions then velocities, m and m/s
    accel_m_s2: np.ndarray         # (n, 7) in BODIES order
    road_m: np.ndarray
    road_velocity_m_s: np.ndarray
    damper_force_N: np.ndarray     # force of the damping element (cs·vrel or f_MR)
    command: np.ndarray            # coil command (NaN for passive)
    field: np.ndarray              # lagged field level (NaN for passive)
    vehicle: VehicleParams
    label: str = ""
    info: dict = field(default_factory=dict)

    @property
    def dt_s(self) -> float:
        return float(self.time_s[1] - self.time_s[0])

    def accel(self, body: str) -> np.ndarray:
        return self.accel_m_s2[:, BODIES.index(body)]

    def displacement(self, body: str) -> np.ndarray:
        return self.states[:, BODIES.index(body)]

    @property
    def suspension_travel_m(self) -> np.ndarray:
        """xs − xu (extension positive) about static equilibrium."""
        return self.states[:, SPRUNG] - self.states[:, UNSPRUNG]

    @property
    def tyre_force_N(self) -> np.ndarray:
        """Dynamic tyre load kt·(q − xu) + ct·(q̇ − ẋu): positive presses harder on the road."""
        p = self.vehicle
        return (p.kt_N_m * (self.road_m - self.states[:, UNSPRUNG])
                + p.ct_Ns_m * (self.road_velocity_m_s - self.states[:, N_BODIES + UNSPRUNG]))


def simulate(vehicle: VehicleParams, road, damper: MRDamper | TableDamper | None = None,
             control: Control | None = None, *, duration_s: float | None = None,
             dt_out_s: float = DEFAULT_DT_OUT_S, substeps: int = DEFAULT_SUBSTEPS,
             n_iter: int = 1, rtol: float = 1e-4, label: str = "") -> SimResult:
    """Simulate from rest at static equilibrium.

    `damper=None` is the passive suspension (ks, cs); otherwise the MR damper (a fitted
    Spencer model, or a measured force–velocity `TableDamper`) replaces cs and `control`
    (default constant 0.4) sets its command. The integration step is
    dt_out_s / substeps; outputs are every dt_out_s.
    """
    if substeps < 1 or dt_out_s <= 0:
        raise ValueError("need dt_out_s > 0 and substeps ≥ 1")
    duration = float(road.duration_s if duration_s is None else duration_s)
    n_out = int(round(duration / dt_out_s)) + 1
    h = dt_out_s / substeps
    t_sub = np.arange((n_out - 1) * substeps + 1) * h
    q, qd = road.sample(t_sub)
    q = np.ascontiguousarray(q, dtype=np.float64)
    qd = np.ascontiguousarray(qd, dtype=np.float64)
    x0 = np.zeros(N_STATES)
    t_out = t_sub[::substeps]
    if damper is None:
        phi, g0, g1, A, B = discretise(vehicle, h, True)
        states, acc = kernel.simulate_passive(phi, g0, g1, A, B, x0, q, qd, substeps)
        vrel = states[:, N_BODIES + SPRUNG] - states[:, N_BODIES + UNSPRUNG]
        nan = np.full(n_out, np.nan)
        return SimResult(t_out, states, acc, q[::substeps], qd[::substeps],
                         vehicle.cs_Ns_m * vrel, nan, nan.copy(), vehicle, label or "passive",
                         {"h_s": h})
    control = control or Control()
    phi, g0, g1, A, B = discretise(vehicle, h, False)
    if isinstance(damper, TableDamper):
        from workbench.vehicle.table_kernel import simulate_table_mr
        states, acc, force, cmd, fld = simulate_table_mr(
            phi, g0, g1, A, B, x0, q, qd, substeps, h, damper.velocity_m_s, damper.currents_A,
            damper.force_N, float(damper.eta_1_s), control.code,
            control.vector(damper.i_min, damper.i_max))
        return SimResult(t_out, states, acc, q[::substeps], qd[::substeps], force, cmd, fld,
                         vehicle, label or f"MR table {control.describe()}",
                         {"h_s": h, "damper": damper.describe(), "control": control.describe()})
    args = (phi, g0, g1, A, B, x0, q, qd, substeps, h, damper.levels, damper.rows,
            damper.extrapolate, float(damper.eta_1_s), control.code,
            control.vector(damper.i_min, damper.i_max), int(n_iter), float(rtol))
    info = {"h_s": h, "damper": damper.describe(), "control": control.describe()}
    effects = (np.zeros(kernel.N_EFFECT_PARAMS) if damper.effects is None
               else np.ascontiguousarray(damper.effects, dtype=np.float64))
    states, acc, force, cmd, fld, y, z, heat = kernel.simulate_mr(*args, effects)
    if damper.effects is not None:
        info.update(effects=damper.effect_names, heat_J=heat)
    return SimResult(t_out, states, acc, q[::substeps], qd[::substeps], force, cmd, fld, vehicle,
                     label or f"MR {control.describe()}", {**info, "y_m": y, "z_m": z})
