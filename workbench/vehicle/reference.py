"""A plain `scipy.integrate.solve_ivp` version of the vehicle, written independently of
`model.state_space`: each mass's force balance spelled out, the MR damper's (y, z) and the
field in the state vector. Slow; used to cross-check the compiled kernel and as the benchmark's
baseline.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp

from workbench.vehicle.control import MRDamper
from workbench.vehicle.model import VehicleParams


def _spencer_force(xr, vr, y, z, p):
    """(ẏ, ż, force about static equilibrium) of the Spencer model, one parameter row."""
    alpha, c0, c1, k0, k1, x0, beta, gamma, A, n = p
    ydot = (alpha * z + c0 * vr + k0 * (xr - y)) / (c0 + c1)
    w = vr - ydot
    az = abs(z)
    zdot = -gamma * abs(w) * z * az ** (n - 1) - beta * w * az ** n + A * w
    force = c1 * ydot + k1 * (xr - x0) + k1 * x0
    return ydot, zdot, force


def _row(damper: MRDamper, u: float) -> np.ndarray:
    lv, rows = damper.levels, damper.rows
    if len(lv) == 1:
        return rows[0]
    if not damper.extrapolate:
        u = min(max(u, lv[0]), lv[-1])
    j = int(np.clip(np.searchsorted(lv, u) - 1, 0, len(lv) - 2))
    w = (u - lv[j]) / (lv[j + 1] - lv[j])
    return rows[j] + w * (rows[j + 1] - rows[j])


def rhs_factory(p: VehicleParams, road, damper: MRDamper | None = None, current: float = 0.0):
    """Right-hand side f(t, state) for solve_ivp; state = 14 vehicle states (+ y, z, field)."""
    m = [p.m1_kg, p.m2_kg, p.m3_kg, p.m4_kg, p.m5_kg, p.ms_kg, p.mu_kg]
    k = [p.k1_N_m, p.k2_N_m, p.k3_N_m, p.k4_N_m, p.k5_N_m, p.ks_N_m]
    c = [p.c1_Ns_m, p.c2_Ns_m, p.c3_Ns_m, p.c4_Ns_m, p.c5_Ns_m, p.cs_Ns_m]
    eta = damper.eta_1_s if damper is not None else math.inf

    def rhs(t, s):
        x, v = s[:7], s[7:14]
        q, qd = road.sample(t)
        link = [k[j] * (x[j] - x[j + 1]) + c[j] * (v[j] - v[j + 1]) for j in range(6)]
        extra = []
        if damper is not None:
            y, z, u = s[14], s[15], s[16]
            xr, vr = x[5] - x[6], v[5] - v[6]
            ydot, zdot, f_mr = _spencer_force(xr, vr, y, z, _row(damper, u))
            link[5] = k[5] * xr + f_mr           # MR replaces cs
            udot = 0.0 if not math.isfinite(eta) else -eta * (u - current)
            extra = [ydot, zdot, udot]
        tyre = p.kt_N_m * (x[6] - q) + p.ct_Ns_m * (v[6] - qd)
        below = link + [tyre]
        acc = [((link[j - 1] if j > 0 else 0.0) - below[j]) / m[j] for j in range(7)]
        return np.concatenate([v, acc, extra])

    return rhs


def solve(p: VehicleParams, road, t_eval, damper: MRDamper | None = None,
          current: float = 0.0, method: str | None = None, rtol=1e-8, atol=1e-10,
          max_step: float = np.inf):
    """Integrate with solve_ivp; returns (states at t_eval, solver result)."""
    n = 14 if damper is None else 17
    s0 = np.zeros(n)
    if damper is not None:
        s0[16] = current
    method = method or ("RK45" if damper is None else "LSODA")
    rhs = rhs_factory(p, road, damper, current)
    sol = solve_ivp(rhs, (t_eval[0], t_eval[-1]), s0, method=method, t_eval=t_eval, rtol=rtol,
                    atol=atol, max_step=max_step)
    if not sol.success:
        raise RuntimeError(f"solve_ivp failed: {sol.message}")
    return sol.y.T, sol
