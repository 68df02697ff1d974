"""Compiled time stepping of the vehicle (numba).

The 14 linear states advance by the exact discretisation of ẋ = A·x + B·[q, q̇, f] with every
input linear over a substep (first-order hold: x⁺ = Φ·x + Γ0·u⁻ + Γ1·u⁺). The passive case is
therefore exact up to the road's piecewise-linear interpolation.

With an MR damper the link force f at the end of a substep depends on the state it produces, and
the damper can nearly lock the suspension (effective damping c0·c1/(c0+c1) up to 10⁵ N·s/m), so
an explicit force would be unstable. The force is found implicitly instead: x⁺ is affine in f⁺,
and f⁺ = F_MR(x_rel⁺, v_rel⁺, y⁺, z⁺) where (y, z) are advanced over the substep by the Spencer
kernel's stiff `advance`, with the relative motion linear in between. A Newton iteration on f⁺
uses the damper's instantaneous stiffness and damping as slope; from a linearly extrapolated
guess one iteration (one `advance` per substep) agrees with three to ~1e-4 of the peak, below
the discretisation error (tests).

Controllers (semi-active) set the command current once per substep from the state at its start;
the field follows through the lag u̇ = −η·(u − command), exactly integrated for a constant command.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from fits.spencer import jit_cache
from fits.spencer import kernel as spencer_kernel
from fits.spencer.kernel import N_PARAMS, advance, derivatives, interpolate_into, z_scale_of

jit_cache.drop_if_changed(__file__, spencer_kernel)    # the kernels here inline `advance`

# Controller codes (see control.py for the laws in words).
CONSTANT, SKYHOOK_ONOFF, SKYHOOK, GROUNDHOOK_ONOFF, GROUNDHOOK, HYBRID = range(6)
# Controller parameter vector: [current, i_min, i_max, c_sky, c_ground, hybrid_alpha]
N_CTRL = 6

_XS, _XU, _VS, _VU = 5, 6, 12, 13
_C0, _C1, _K0, _K1, _X0 = 1, 2, 3, 4, 5


@njit(cache=True, nogil=True)
def _step_linear(phi, g0, g1, x, u0, u1, out):
    n = x.shape[0]
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += phi[i, j] * x[j]
        for j in range(3):
            acc += g0[i, j] * u0[j] + g1[i, j] * u1[j]
        out[i] = acc


@njit(cache=True, nogil=True)
def _damper_force(xr, vr, y, z, p):
    """MR force about static equilibrium: the preload k1·(0 − x0) is carried statically."""
    _, _, f = derivatives(xr, vr, y, z, p)
    return f + p[_K1] * p[_X0]


@njit(cache=True, nogil=True)
def _command(mode, ctrl, x, y, z, levels, rows, extrap, p):
    """Coil command for the next substep from the state at its start."""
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
    # Continuous laws: a desired link force (tension positive), realised by the current that
    # makes the model's instantaneous force equal to it (linear between i_min and i_max).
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
    xr = x[_XS] - x[_XU]
    interpolate_into(i_min, levels, rows, extrap, p)
    f_lo = _damper_force(xr, vr, y, z, p)
    interpolate_into(i_max, levels, rows, extrap, p)
    f_hi = _damper_force(xr, vr, y, z, p)
    span = f_hi - f_lo
    if span == 0.0:
        return i_min
    w = (desired - f_lo) / span
    w = min(max(w, 0.0), 1.0)
    return i_min + w * (i_max - i_min)


@njit(cache=True, nogil=True)
def simulate_passive(phi, g0, g1, a_c, b_c, x0, q, qd, sub):
    """Linear model with the road sampled every substep; outputs every `sub` substeps.

    Returns (states (n_out, 14), accelerations (n_out, 7)).
    """
    n_steps = q.shape[0] - 1
    n_out = n_steps // sub + 1
    states = np.empty((n_out, 14))
    acc = np.empty((n_out, 7))
    x = x0.copy()
    xn = np.empty(14)
    u0 = np.zeros(3)
    u1 = np.zeros(3)
    k_out = 0
    for k in range(n_steps + 1):
        if k % sub == 0:
            _store(states, acc, k_out, x, a_c, b_c, q[k], qd[k], 0.0)
            k_out += 1
        if k == n_steps:
            break
        u0[0] = q[k]
        u0[1] = qd[k]
        u1[0] = q[k + 1]
        u1[1] = qd[k + 1]
        _step_linear(phi, g0, g1, x, u0, u1, xn)
        x[:] = xn
    return states, acc


@njit(cache=True, nogil=True)
def _store(states, acc, k, x, a_c, b_c, q, qd, f):
    for i in range(14):
        states[k, i] = x[i]
    for i in range(7):
        r = 7 + i
        s = b_c[r, 0] * q + b_c[r, 1] * qd + b_c[r, 2] * f
        for j in range(14):
            s += a_c[r, j] * x[j]
        acc[k, i] = s


@njit(cache=True, nogil=True)
def simulate_mr(phi, g0, g1, a_c, b_c, x0, q, qd, sub, dt, levels, rows, extrap, eta,
                mode, ctrl, n_iter, rtol):
    """Vehicle with the Spencer MR damper in the suspension link and a semi-active controller.

    Returns (states (n_out,14), accelerations (n_out,7), force, command, field, y, z) with the
    per-output arrays of length n_out.
    """
    n_steps = q.shape[0] - 1
    n_out = n_steps // sub + 1
    states = np.empty((n_out, 14))
    acc = np.empty((n_out, 7))
    force_o = np.empty(n_out)
    cmd_o = np.empty(n_out)
    field_o = np.empty(n_out)
    y_o = np.empty(n_out)
    z_o = np.empty(n_out)
    p = np.empty(N_PARAMS)
    z_scale = z_scale_of(rows)
    lag = math.exp(-eta * dt) if math.isfinite(eta) else 0.0

    x = x0.copy()
    base = np.empty(14)
    u0 = np.zeros(3)
    u1 = np.zeros(3)
    y = x[_XS] - x[_XU]    # damper at rest before the record
    z = 0.0
    h = 0.0
    cmd = _command(mode, ctrl, x, y, z, levels, rows, extrap, p)
    u = cmd                # field settled at the first command
    interpolate_into(u, levels, rows, extrap, p)
    f = _damper_force(x[_XS] - x[_XU], x[_VS] - x[_VU], y, z, p)
    f_prev = f
    # Sensitivity of the end-of-step relative motion to the end-of-step force.
    bx = g1[_XS, 2] - g1[_XU, 2]
    bv = g1[_VS, 2] - g1[_VU, 2]
    k_out = 0
    for k in range(n_steps + 1):
        if k % sub == 0:
            _store(states, acc, k_out, x, a_c, b_c, q[k], qd[k], f)
            force_o[k_out] = f
            cmd_o[k_out] = cmd
            field_o[k_out] = u
            y_o[k_out] = y
            z_o[k_out] = z
            k_out += 1
        if k == n_steps:
            break
        cmd = _command(mode, ctrl, x, y, z, levels, rows, extrap, p)
        u_next = cmd + (u - cmd) * lag
        # Everything of x⁺ except the end force: Φx + Γ0·u⁻ + Γ1·[q⁺, q̇⁺, 0].
        u0[0] = q[k]
        u0[1] = qd[k]
        u0[2] = f
        u1[0] = q[k + 1]
        u1[1] = qd[k + 1]
        u1[2] = 0.0
        _step_linear(phi, g0, g1, x, u0, u1, base)
        ax = base[_XS] - base[_XU]
        av = base[_VS] - base[_VU]
        xr0 = x[_XS] - x[_XU]
        vr0 = x[_VS] - x[_VU]
        f_new = 2.0 * f - f_prev   # linear extrapolation as the first guess
        y_new = y
        z_new = z
        h_new = h
        for _ in range(n_iter):
            xr1 = ax + bx * f_new
            vr1 = av + bv * f_new
            y_new, z_new, h_new = advance(0.0, dt, xr0, xr1, vr0, vr1, u, u_next, levels, rows,
                                          extrap, y, z, h, rtol, z_scale, p)
            interpolate_into(u_next, levels, rows, extrap, p)
            g = _damper_force(xr1, vr1, y_new, z_new, p)
            s = p[_C0] + p[_C1]
            c_eff = p[_C0] * p[_C1] / s
            k_eff = p[_C1] * p[_K0] / s + p[_K1]
            slope = 1.0 - c_eff * bv - k_eff * bx
            f_new = f_new - (f_new - g) / slope
        for i in range(14):
            x[i] = base[i] + g1[i, 2] * f_new
        y = y_new
        z = z_new
        h = h_new
        u = u_next
        f_prev = f
        f = f_new
    return states, acc, force_o, cmd_o, field_o, y_o, z_o
