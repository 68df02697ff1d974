"""Compiled integration kernel of the Spencer model (numba).

The z state is stiff (rates of 1e4–1e7 1/s near reversals at high field), so the kernel uses a
linearly implicit, L-stable Rosenbrock (2,3) pair (Shampine & Reichelt's ode23s formulas) with
an analytic 2×2 Jacobian and adaptive substeps inside each sample interval. Inputs (x, ẋ, field)
are linearly interpolated between samples; parameters are interpolated in the field level.

Everything here is plain numba so that other kernels (the vehicle simulator) can call
`advance` and `derivatives` directly.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

LEVEL_PARAM_NAMES = ("alpha", "c0", "c1", "k0", "k1", "x0", "beta", "gamma", "A", "n")
N_PARAMS = len(LEVEL_PARAM_NAMES)
_ALPHA, _C0, _C1, _K0, _K1, _X0, _BETA, _GAMMA, _A, _N = range(N_PARAMS)

MAX_SUBSTEPS = 400
_D = 1.0 / (2.0 + math.sqrt(2.0))
_E32 = 6.0 + math.sqrt(2.0)


@njit(cache=True)
def interpolate_into(u, levels, rows, extrapolate, out):
    k = levels.shape[0]
    if k == 1:
        for i in range(N_PARAMS):
            out[i] = rows[0, i]
        return
    if u <= levels[0]:
        j = 0
        if not extrapolate:
            for i in range(N_PARAMS):
                out[i] = rows[0, i]
            return
    elif u >= levels[k - 1]:
        j = k - 2
        if not extrapolate:
            for i in range(N_PARAMS):
                out[i] = rows[k - 1, i]
            return
    else:
        j = 0
        while levels[j + 1] < u:
            j += 1
    w = (u - levels[j]) / (levels[j + 1] - levels[j])
    for i in range(N_PARAMS):
        out[i] = rows[j, i] + w * (rows[j + 1, i] - rows[j, i])


@njit(cache=True)
def interpolate_row(u, levels, rows, extrapolate):
    out = np.empty(N_PARAMS)
    interpolate_into(u, levels, rows, extrapolate, out)
    return out


@njit(cache=True)
def derivatives(x, v, y, z, p):
    """Return (ẏ, ż, force) of the Spencer model at one instant for parameter row p."""
    s = p[_C0] + p[_C1]
    ydot = (p[_ALPHA] * z + p[_C0] * v + p[_K0] * (x - y)) / s
    w = v - ydot
    az = abs(z)
    n = p[_N]
    zn = az ** n
    zn1 = az ** (n - 1.0)
    zdot = -p[_GAMMA] * abs(w) * z * zn1 - p[_BETA] * w * zn + p[_A] * w
    force = p[_C1] * ydot + p[_K1] * (x - p[_X0])
    return ydot, zdot, force


@njit(cache=True)
def _jacobian(x, v, y, z, p):
    s = p[_C0] + p[_C1]
    ydot = (p[_ALPHA] * z + p[_C0] * v + p[_K0] * (x - y)) / s
    w = v - ydot
    az = abs(z)
    n = p[_N]
    zn = az ** n
    zn1 = az ** (n - 1.0)
    sgn_w = 1.0 if w > 0 else (-1.0 if w < 0 else 0.0)
    sgn_z = 1.0 if z > 0 else (-1.0 if z < 0 else 0.0)
    dzdot_dw = -p[_GAMMA] * sgn_w * z * zn1 - p[_BETA] * zn + p[_A]
    dzdot_dz_explicit = -p[_GAMMA] * abs(w) * n * zn1 - p[_BETA] * w * n * zn1 * sgn_z
    j11 = -p[_K0] / s
    j12 = p[_ALPHA] / s
    j21 = dzdot_dw * (p[_K0] / s)
    j22 = dzdot_dz_explicit - dzdot_dw * (p[_ALPHA] / s)
    return j11, j12, j21, j22


@njit(cache=True)
def z_bound(p):
    """The invariant bound of |z|: (A/(β+γ))^(1/n) for γ ≥ 0 and β+γ > 0, else inf.

    Starting inside, the exact solution never leaves it, so clipping to it only removes the
    overshoot of a linearly implicit step taken where ∂ż/∂z vanishes (z = 0, n > 1).
    """
    bg = p[_BETA] + p[_GAMMA]
    if p[_GAMMA] >= 0.0 and bg > 0.0 and p[_A] > 0.0:
        return (p[_A] / bg) ** (1.0 / p[_N])
    return np.inf


@njit(cache=True)
def _clip(z, bound):
    if z > bound:
        return bound
    if z < -bound:
        return -bound
    return z


@njit(cache=True)
def _rhs(tau, t0, h_int, x0, x1, v0, v1, u0, u1, levels, rows, extrap, y, z, p):
    w = (tau - t0) / h_int
    x = x0 + w * (x1 - x0)
    v = v0 + w * (v1 - v0)
    interpolate_into(u0 + w * (u1 - u0), levels, rows, extrap, p)
    ydot, zdot, _ = derivatives(x, v, y, _clip(z, z_bound(p)), p)
    return ydot, zdot, x, v


@njit(cache=True)
def advance(t0, t1, x0, x1, v0, v1, u0, u1, levels, rows, extrap, y, z, h, rtol, z_scale, p):
    """Advance (y, z) from t0 to t1 with inputs linear in between.

    `h` is the suggested substep (pass ≤ 0 to start with one step per interval); returns the new
    (y, z, h). `p` is a work array of length N_PARAMS. Never returns a non-finite state for
    finite, positive parameters: a failed step is retried smaller, and at the smallest step the
    state is held.
    """
    span = t1 - t0
    if h <= 0.0 or h > span:
        h = span
    h_min = span * 1e-9
    # Cost cap: below this substep a step is accepted whatever its error estimate. The scheme
    # is L-stable, so such steps stay bounded; they only lose accuracy at parameter sets so
    # stiff that a fit would not keep them.
    h_floor = span / MAX_SUBSTEPS
    atol_y = rtol * 1e-3
    atol_z = rtol * z_scale
    tau = t0
    steps = 0
    while tau < t1:
        steps += 1
        if steps > 50 * MAX_SUBSTEPS:      # last-resort guard; never reached in tests
            return y, z, h_floor
        if tau + h > t1 or t1 - (tau + h) < 1e-12 * span:
            h = t1 - tau
        f0y, f0z, x, v = _rhs(tau, t0, span, x0, x1, v0, v1, u0, u1, levels, rows, extrap, y, z, p)
        j11, j12, j21, j22 = _jacobian(x, v, y, z, p)
        dt_fd = 1e-7 * span
        fty, ftz, _, _ = _rhs(tau + dt_fd, t0, span, x0, x1, v0, v1, u0, u1, levels, rows,
                              extrap, y, z, p)
        ty = (fty - f0y) / dt_fd
        tz = (ftz - f0z) / dt_fd
        # W = I − h·d·J, solved by Cramer's rule.
        hd = h * _D
        a11 = 1.0 - hd * j11
        a12 = -hd * j12
        a21 = -hd * j21
        a22 = 1.0 - hd * j22
        det = a11 * a22 - a12 * a21
        if not (abs(det) > 1e-300) or not math.isfinite(det):
            h *= 0.25
            if h < h_min:
                return y, z, h_min
            continue
        r1 = f0y + hd * ty
        r2 = f0z + hd * tz
        k1y = (a22 * r1 - a12 * r2) / det
        k1z = (a11 * r2 - a21 * r1) / det
        f1y, f1z, _, _ = _rhs(tau + 0.5 * h, t0, span, x0, x1, v0, v1, u0, u1, levels, rows,
                              extrap, y + 0.5 * h * k1y, z + 0.5 * h * k1z, p)
        r1 = f1y - k1y
        r2 = f1z - k1z
        k2y = (a22 * r1 - a12 * r2) / det + k1y
        k2z = (a11 * r2 - a21 * r1) / det + k1z
        yn = y + h * k2y
        zn = z + h * k2z
        f2y, f2z, _, _ = _rhs(tau + h, t0, span, x0, x1, v0, v1, u0, u1, levels, rows,
                              extrap, yn, zn, p)
        r1 = f2y - _E32 * (k2y - f1y) - 2.0 * (k1y - f0y) + hd * ty
        r2 = f2z - _E32 * (k2z - f1z) - 2.0 * (k1z - f0z) + hd * tz
        k3y = (a22 * r1 - a12 * r2) / det
        k3z = (a11 * r2 - a21 * r1) / det
        ey = h / 6.0 * (k1y - 2.0 * k2y + k3y)
        ez = h / 6.0 * (k1z - 2.0 * k2z + k3z)
        err = max(abs(ey) / (atol_y + rtol * max(abs(y), abs(yn))),
                  abs(ez) / (atol_z + rtol * max(abs(z), abs(zn))))
        if not math.isfinite(err) or not math.isfinite(yn) or not math.isfinite(zn):
            h *= 0.25
            if h < h_min:
                return y, z, h_min
            continue
        if err <= 1.0 or h <= h_floor:
            tau += h
            y = yn
            z = _clip(zn, z_bound(p))
        factor = 0.8 * err ** (-1.0 / 3.0) if err > 0.0 else 5.0
        h *= min(5.0, max(0.2, factor))
        if h < h_floor:
            h = h_floor
    return y, z, h


@njit(cache=True)
def z_scale_of(rows):
    """A typical |z| for the error tolerance: the smallest steady-sliding |z| in the table."""
    scale = np.inf
    for j in range(rows.shape[0]):
        bg = rows[j, _BETA] + rows[j, _GAMMA]
        if bg > 0.0 and rows[j, _A] > 0.0:
            zs = (rows[j, _A] / bg) ** (1.0 / rows[j, _N])
            if zs < scale:
                scale = zs
    if not math.isfinite(scale):
        scale = 1e-3
    return max(scale, 1e-12)


@njit(cache=True)
def simulate_table(t, x, v, u, levels, rows, extrap, y0, z0, rtol):
    n = t.shape[0]
    force = np.empty(n)
    ys = np.empty(n)
    zs = np.empty(n)
    p = np.empty(N_PARAMS)
    z_scale = z_scale_of(rows)
    y = y0
    z = z0
    h = 0.0
    for i in range(n):
        if i > 0:
            y, z, h = advance(t[i - 1], t[i], x[i - 1], x[i], v[i - 1], v[i], u[i - 1], u[i],
                              levels, rows, extrap, y, z, h, rtol, z_scale, p)
        interpolate_into(u[i], levels, rows, extrap, p)
        _, _, f = derivatives(x[i], v[i], y, z, p)
        force[i] = f
        ys[i] = y
        zs[i] = z
    return force, ys, zs


@njit(cache=True)
def first_order_lag(t, command, eta, u0):
    """Exact response of u̇ = −η(u − v) to a command linear between samples."""
    n = t.shape[0]
    u = np.empty(n)
    u[0] = u0
    for i in range(1, n):
        h = t[i] - t[i - 1]
        slope = (command[i] - command[i - 1]) / h
        decay = math.exp(-eta * h)
        u[i] = command[i] - slope / eta + (u[i - 1] - command[i - 1] + slope / eta) * decay
    return u
