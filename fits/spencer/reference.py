"""Plain scipy simulation of the Spencer model: the accuracy reference and speed baseline.

Deliberately straightforward (a Python right-hand side for `solve_ivp`), so that tests and
benchmarks compare the compiled kernel against an independent implementation.
"""
from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.integrate import solve_ivp

from fits.spencer.parameters import SpencerLevel


def simulate_scipy(time_s: np.ndarray, displacement: Callable[[float], float],
                   velocity: Callable[[float], float], level: SpencerLevel, *,
                   method: str = "Radau", rtol: float = 1e-9, atol: float | None = 1e-12,
                   analytic_jacobian: bool = True) -> np.ndarray:
    """Force at `time_s` for a constant-field level, inputs given as functions of time.

    `atol=None` and `analytic_jacobian=False` give a plain `solve_ivp` call (the speed baseline).
    """
    p = level

    def rates(t, s):
        y, z = s
        x, v = displacement(t), velocity(t)
        ydot = (p.alpha * z + p.c0 * v + p.k0 * (x - y)) / (p.c0 + p.c1)
        w = v - ydot
        zdot = (-p.gamma * abs(w) * z * abs(z) ** (p.n - 1) - p.beta * w * abs(z) ** p.n
                + p.A * w)
        return [ydot, zdot]

    def jac(t, s):
        y, z = s
        x, v = displacement(t), velocity(t)
        c = p.c0 + p.c1
        w = v - (p.alpha * z + p.c0 * v + p.k0 * (x - y)) / c
        dz_dw = -p.gamma * np.sign(w) * z * abs(z) ** (p.n - 1) - p.beta * abs(z) ** p.n + p.A
        dz_dz = (-p.gamma * abs(w) * p.n * abs(z) ** (p.n - 1)
                 - p.beta * w * p.n * abs(z) ** (p.n - 1) * np.sign(z))
        return [[-p.k0 / c, p.alpha / c], [dz_dw * p.k0 / c, dz_dz - dz_dw * p.alpha / c]]

    t = np.asarray(time_s, dtype=float)
    start = [displacement(t[0]), 0.0]            # at rest: y = x, z = 0
    kwargs = {"jac": jac} if analytic_jacobian and method in ("Radau", "BDF", "LSODA") else {}
    if atol is not None:
        kwargs["atol"] = atol
    sol = solve_ivp(rates, (t[0], t[-1]), start, method=method, t_eval=t, rtol=rtol, **kwargs)
    if not sol.success:
        raise RuntimeError(f"solve_ivp failed: {sol.message}")
    y, z = sol.y
    x = np.array([displacement(ti) for ti in t])
    v = np.array([velocity(ti) for ti in t])
    ydot = (p.alpha * z + p.c0 * v + p.k0 * (x - y)) / (p.c0 + p.c1)
    return p.c1 * ydot + p.k1 * (x - p.x0)
