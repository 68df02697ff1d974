"""Compiled time stepping of the vehicle with a force–velocity table damper (numba).

The linear states advance as in `kernel` (exact first-order-hold discretisation). The link
force at the end of a substep depends on the relative velocity it produces, v⁺ = a + b·f⁺, so
f⁺ solves g(f) = f − T(a + b·f, u⁺) = 0. T rises with v and b < 0, so g rises with slope ≥ 1
and has one root; Newton's method on the piecewise-linear T converges in a few steps, and a
bisection finishes any case it leaves (a kink it keeps stepping over).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from fits.spencer import jit_cache
from workbench.vehicle import kernel
from workbench.vehicle.kernel import (
    CONSTANT,
    GROUNDHOOK,
    GROUNDHOOK_ONOFF,
    SKYHOOK,
    SKYHOOK_ONOFF,
    step_linear,
    store_outputs,
)

jit_cache.drop_if_changed(__file__, kernel)       # the kernels here inline kernel's stepping

_XS, _XU, _VS, _VU = 5, 6, 12, 13
NEWTON_STEPS = 30


@njit(cache=True, nogil=True)
def _column(v, vel, col):
    """Column `col` of the table at velocity v, and its slope there (linear, continued)."""
    n = vel.shape[0]
    if n == 1:
        return col[0], 0.0
    j = np.searchsorted(vel, v) - 1
    if j < 0:
        j = 0
    elif j > n - 2:
        j = n - 2
    slope = (col[j + 1] - col[j]) / (vel[j + 1] - vel[j])
    return col[j] + slope * (v - vel[j]), slope


@njit(cache=True, nogil=True)
def table_force(v, u, vel, cur, force):
    """(F, dF/dv) at velocity v and field level u (linear between current columns, held
    beyond the first and last)."""
    m = cur.shape[0]
    if m == 1 or u <= cur[0]:
        return _column(v, vel, force[:, 0])
    if u >= cur[m - 1]:
        return _column(v, vel, force[:, m - 1])
    k = np.searchsorted(cur, u) - 1
    if k > m - 2:
        k = m - 2
    w = (u - cur[k]) / (cur[k + 1] - cur[k])
    f0, s0 = _column(v, vel, force[:, k])
    f1, s1 = _column(v, vel, force[:, k + 1])
    return (1.0 - w) * f0 + w * f1, (1.0 - w) * s0 + w * s1


@njit(cache=True, nogil=True)
def _command(mode, ctrl, x, vel, cur, force):
    i_min = ctrl[1]
    i_max = ctrl[2]
    if mode == CONSTANT:
        return min(max(ctrl[0], i_min), i_max)
    vs = x[_VS]
    vu = x[_VU]
    vr = vs - vu
    if mode == SKYHOOK_ONOFF:
        return i_max if vs * vr > 0.0 else i_min
    if mode == GROUNDHOOK_ONOFF:
        return i_max if -vu * vr > 0.0 else i_min
    desired = 0.0
    if mode == SKYHOOK:
        if vs * vr > 0.0:
            desired = ctrl[3] * vs
    elif mode == GROUNDHOOK:
        if -vu * vr > 0.0:
            desired = -ctrl[4] * vu
    else:  # HYBRID
        a = ctrl[5]
        sky = vs if vs * vr > 0.0 else 0.0
        gnd = -vu if -vu * vr > 0.0 else 0.0
        desired = a * ctrl[3] * sky + (1.0 - a) * ctrl[4] * gnd
    if desired == 0.0:
        return i_min
    f_lo, _ = table_force(vr, i_min, vel, cur, force)
    f_hi, _ = table_force(vr, i_max, vel, cur, force)
    span = f_hi - f_lo
    if span == 0.0:
        return i_min
    w = min(max((desired - f_lo) / span, 0.0), 1.0)
    return i_min + w * (i_max - i_min)


@njit(cache=True, nogil=True)
def _solve(a, b, u, guess, vel, cur, force):
    """The f with f = T(a + b·f, u)."""
    f = guess
    for _ in range(NEWTON_STEPS):
        t, s = table_force(a + b * f, u, vel, cur, force)
        g = f - t
        slope = 1.0 - s * b
        if slope <= 0.0:
            break
        step = g / slope
        f -= step
        if abs(step) <= 1e-10 * (1.0 + abs(f)):
            return f
    # bisection on g (rising): bracket the root around f
    lo = f - 1.0
    hi = f + 1.0
    while lo - table_force(a + b * lo, u, vel, cur, force)[0] > 0.0:
        lo = f - 2.0 * (f - lo)
    while hi - table_force(a + b * hi, u, vel, cur, force)[0] < 0.0:
        hi = f + 2.0 * (hi - f)
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if mid - table_force(a + b * mid, u, vel, cur, force)[0] > 0.0:
            hi = mid
        else:
            lo = mid
        if hi - lo <= 1e-10 * (1.0 + abs(mid)):
            break
    return 0.5 * (lo + hi)


@njit(cache=True, nogil=True)
def simulate_table_mr(phi, g0, g1, a_c, b_c, x0, q, qd, sub, dt, vel, cur, force, eta,
                      mode, ctrl):
    """Vehicle with the table damper in the suspension link and a semi-active controller.
    Returns (states, accelerations, force, command, field) per output sample."""
    n_steps = q.shape[0] - 1
    n_out = n_steps // sub + 1
    states = np.empty((n_out, 14))
    acc = np.empty((n_out, 7))
    force_o = np.empty(n_out)
    cmd_o = np.empty(n_out)
    field_o = np.empty(n_out)
    lag = math.exp(-eta * dt) if math.isfinite(eta) else 0.0
    x = x0.copy()
    base = np.empty(14)
    u0 = np.zeros(3)
    u1 = np.zeros(3)
    cmd = _command(mode, ctrl, x, vel, cur, force)
    u = cmd
    f, _ = table_force(x[_VS] - x[_VU], u, vel, cur, force)
    bv = g1[_VS, 2] - g1[_VU, 2]
    k_out = 0
    for k in range(n_steps + 1):
        if k % sub == 0:
            store_outputs(states, acc, k_out, x, a_c, b_c, q[k], qd[k], f)
            force_o[k_out] = f
            cmd_o[k_out] = cmd
            field_o[k_out] = u
            k_out += 1
        if k == n_steps:
            break
        cmd = _command(mode, ctrl, x, vel, cur, force)
        u_next = cmd + (u - cmd) * lag
        u0[0] = q[k]
        u0[1] = qd[k]
        u0[2] = f
        u1[0] = q[k + 1]
        u1[1] = qd[k + 1]
        u1[2] = 0.0
        step_linear(phi, g0, g1, x, u0, u1, base)
        av = base[_VS] - base[_VU]
        f = _solve(av, bv, u_next, f, vel, cur, force)
        for i in range(14):
            x[i] = base[i] + g1[i, 2] * f
        u = u_next
    return states, acc, force_o, cmd_o, field_o
