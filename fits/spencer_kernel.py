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


@njit(cache=True, nogil=True)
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


@njit(cache=True, nogil=True)
def interpolate_row(u, levels, rows, extrapolate):
    out = np.empty(N_PARAMS)
    interpolate_into(u, levels, rows, extrapolate, out)
    return out


@njit(cache=True, nogil=True)
def _powers(az, n):
    """(|z|^(n−1), |z|^n) without pow() for the usual n = 2 (and n = 1)."""
    if n == 2.0:
        return az, az * az
    if n == 1.0:
        return 1.0, az
    zn1 = az ** (n - 1.0)
    return zn1, zn1 * az


@njit(cache=True, nogil=True)
def derivatives(x, v, y, z, p):
    """Return (ẏ, ż, force) of the Spencer model at one instant for parameter row p."""
    s = p[_C0] + p[_C1]
    ydot = (p[_ALPHA] * z + p[_C0] * v + p[_K0] * (x - y)) / s
    w = v - ydot
    zn1, zn = _powers(abs(z), p[_N])
    zdot = -p[_GAMMA] * abs(w) * z * zn1 - p[_BETA] * w * zn + p[_A] * w
    force = p[_C1] * ydot + p[_K1] * (x - p[_X0])
    return ydot, zdot, force


@njit(cache=True, nogil=True)
def _rates_and_jacobian(x, v, y, z, p):
    """(ẏ, ż), the 2×2 Jacobian of (ẏ, ż) in (y, z), and ∂ż/∂w with w = ẋ − ẏ."""
    s = p[_C0] + p[_C1]
    ydot = (p[_ALPHA] * z + p[_C0] * v + p[_K0] * (x - y)) / s
    w = v - ydot
    n = p[_N]
    zn1, zn = _powers(abs(z), n)
    zdot = -p[_GAMMA] * abs(w) * z * zn1 - p[_BETA] * w * zn + p[_A] * w
    sgn_w = 1.0 if w > 0 else (-1.0 if w < 0 else 0.0)
    sgn_z = 1.0 if z > 0 else (-1.0 if z < 0 else 0.0)
    dzdot_dw = -p[_GAMMA] * sgn_w * z * zn1 - p[_BETA] * zn + p[_A]
    dzdot_dz_explicit = -n * zn1 * (p[_GAMMA] * abs(w) + p[_BETA] * w * sgn_z)
    j11 = -p[_K0] / s
    j12 = p[_ALPHA] / s
    j21 = dzdot_dw * (p[_K0] / s)
    j22 = dzdot_dz_explicit - dzdot_dw * (p[_ALPHA] / s)
    return ydot, zdot, j11, j12, j21, j22, dzdot_dw


@njit(cache=True, nogil=True)
def z_bound(p):
    """The invariant bound of |z|: (A/(β+γ))^(1/n) for γ ≥ 0 and β+γ > 0, else inf.

    Starting inside, the exact solution never leaves it, so clipping to it only removes the
    overshoot of a linearly implicit step taken where ∂ż/∂z vanishes (z = 0, n > 1).
    """
    bg = p[_BETA] + p[_GAMMA]
    if p[_GAMMA] >= 0.0 and bg > 0.0 and p[_A] > 0.0:
        if p[_N] == 2.0:
            return math.sqrt(p[_A] / bg)
        return (p[_A] / bg) ** (1.0 / p[_N])
    return np.inf


@njit(cache=True, nogil=True)
def _clip(z, bound):
    if z > bound:
        return bound
    if z < -bound:
        return -bound
    return z


@njit(cache=True, nogil=True)
def _rosenbrock_step(h, y, z, xa, va, ua, xb, vb, ub, xc, vc, uc, dx, dv, varying, levels,
                     rows, extrap, p, bound):
    """One ode23s step of length h from (y, z) with inputs at the start (a), middle (b) and
    end (c) of the step and input slopes dx, dv at the start.

    Returns (ok, yn, zn, error vector ey, ez, k1y, k1z, k2y, k2z); ok is False when W is
    singular. `p` holds the start's parameters on entry (and the end's when `varying`).
    """
    f0y, f0z, j11, j12, j21, j22, dzdot_dw = _rates_and_jacobian(xa, va, y, z, p)
    s = p[_C0] + p[_C1]
    # ∂f/∂t through the inputs (the slow drift of parameters with the field is left out).
    ty = (p[_K0] * dx + p[_C0] * dv) / s
    tz = dzdot_dw * (dv - ty)
    # W = I − h·d·J, solved by Cramer's rule.
    hd = h * _D
    a11 = 1.0 - hd * j11
    a12 = -hd * j12
    a21 = -hd * j21
    a22 = 1.0 - hd * j22
    det = a11 * a22 - a12 * a21
    if not (abs(det) > 1e-300) or not math.isfinite(det):
        return False, y, z, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    r1 = f0y + hd * ty
    r2 = f0z + hd * tz
    k1y = (a22 * r1 - a12 * r2) / det
    k1z = (a11 * r2 - a21 * r1) / det
    if varying:
        interpolate_into(ub, levels, rows, extrap, p)
    f1y, f1z, _ = derivatives(xb, vb, y + 0.5 * h * k1y, _clip(z + 0.5 * h * k1z, bound), p)
    r1 = f1y - k1y
    r2 = f1z - k1z
    k2y = (a22 * r1 - a12 * r2) / det + k1y
    k2z = (a11 * r2 - a21 * r1) / det + k1z
    yn = y + h * k2y
    zn = z + h * k2z
    if varying:
        interpolate_into(uc, levels, rows, extrap, p)
    f2y, f2z, _ = derivatives(xc, vc, yn, _clip(zn, bound), p)
    r1 = f2y - _E32 * (k2y - f1y) - 2.0 * (k1y - f0y) + hd * ty
    r2 = f2z - _E32 * (k2z - f1z) - 2.0 * (k1z - f0z) + hd * tz
    k3y = (a22 * r1 - a12 * r2) / det
    k3z = (a11 * r2 - a21 * r1) / det
    ey = h / 6.0 * (k1y - 2.0 * k2y + k3y)
    ez = h / 6.0 * (k1z - 2.0 * k2z + k3z)
    return True, yn, zn, ey, ez, k1y, k1z, k2y, k2z


@njit(cache=True, nogil=True)
def _error_norm(ey, ez, y, yn, z, zn, rtol, atol_y, atol_z):
    return max(abs(ey) / (atol_y + rtol * max(abs(y), abs(yn))),
               abs(ez) / (atol_z + rtol * max(abs(z), abs(zn))))


@njit(cache=True, nogil=True)
def _next_h(h, err, h_floor):
    factor = 0.8 * err ** (-1.0 / 3.0) if err > 0.0 else 5.0
    return max(h * min(5.0, max(0.2, factor)), h_floor)


@njit(cache=True, nogil=True)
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
    dx = (x1 - x0) / span
    dv = (v1 - v0) / span
    varying = levels.shape[0] > 1 and u1 != u0     # parameters move only with the field
    tau = t0
    steps = 0
    while tau < t1:
        steps += 1
        if steps > 50 * MAX_SUBSTEPS:      # last-resort guard; never reached in tests
            return y, z, h_floor
        if tau + h > t1 or t1 - (tau + h) < 1e-12 * span:
            h = t1 - tau
        wa = (tau - t0) / span
        wb = (tau + 0.5 * h - t0) / span
        wc = (tau + h - t0) / span
        interpolate_into(u0 + wa * (u1 - u0), levels, rows, extrap, p)
        bound = z_bound(p)
        ok, yn, zn, ey, ez, _, _, _, _ = _rosenbrock_step(
            h, y, z, x0 + wa * (x1 - x0), v0 + wa * (v1 - v0), u0 + wa * (u1 - u0),
            x0 + wb * (x1 - x0), v0 + wb * (v1 - v0), u0 + wb * (u1 - u0),
            x0 + wc * (x1 - x0), v0 + wc * (v1 - v0), u0 + wc * (u1 - u0),
            dx, dv, varying, levels, rows, extrap, p, bound)
        err = _error_norm(ey, ez, y, yn, z, zn, rtol, atol_y, atol_z) if ok else np.inf
        if not math.isfinite(err) or not math.isfinite(yn) or not math.isfinite(zn):
            h *= 0.25
            if h < h_min:
                return y, z, h_min
            continue
        if err <= 1.0 or h <= h_floor:
            tau += h
            y = yn
            z = _clip(zn, bound)
        h = _next_h(h, err, h_floor)
    return y, z, h


@njit(cache=True, nogil=True)
def _sample_input(tau, t, x, v, u, j):
    """Inputs at time tau, linear between samples; j is a search hint (interval index)."""
    last = t.shape[0] - 2
    while j < last and t[j + 1] <= tau:
        j += 1
    while j > 0 and t[j] > tau:
        j -= 1
    span = t[j + 1] - t[j]
    w = (tau - t[j]) / span
    return (x[j] + w * (x[j + 1] - x[j]), v[j] + w * (v[j + 1] - v[j]),
            u[j] + w * (u[j + 1] - u[j]), (x[j + 1] - x[j]) / span, (v[j + 1] - v[j]) / span, j)


@njit(cache=True, nogil=True)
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


@njit(cache=True, nogil=True)
def simulate_table(t, x, v, u, levels, rows, extrap, y0, z0, rtol, max_step_samples):
    """Force and states at every sample.

    With `max_step_samples` ≤ 1 every step ends on a sample (at least one step per interval):
    the result is then a smooth function of the parameters, which finite-difference fitting
    needs. Larger values let steps span that many intervals where the response is smooth, the
    states at the samples inside a step coming from the scheme's continuous extension."""
    n = t.shape[0]
    force = np.empty(n)
    ys = np.empty(n)
    zs = np.empty(n)
    p = np.empty(N_PARAMS)
    z_scale = z_scale_of(rows)
    atol_y = rtol * 1e-3
    atol_z = rtol * z_scale
    y = y0
    z = z0
    interpolate_into(u[0], levels, rows, extrap, p)
    _, _, force[0] = derivatives(x[0], v[0], y, z, p)
    ys[0] = y
    zs[0] = z
    tau = t[0]
    h = t[1] - t[0]
    j = 0
    i_out = 1
    steps = 0
    while i_out < n:
        dt_local = t[min(j + 1, n - 1)] - t[j]
        if max_step_samples <= 1.0:
            h = min(h, t[i_out] - tau)
        else:
            h = min(h, max_step_samples * dt_local, t[n - 1] - tau)
        h_floor = dt_local / MAX_SUBSTEPS
        h_min = dt_local * 1e-9
        xa, va, ua, dx, dv, j = _sample_input(tau, t, x, v, u, j)
        xb, vb, ub, _, _, jb = _sample_input(tau + 0.5 * h, t, x, v, u, j)
        xc, vc, uc, _, _, jc = _sample_input(tau + h, t, x, v, u, jb)
        varying = levels.shape[0] > 1 and not (ua == ub == uc)
        interpolate_into(ua, levels, rows, extrap, p)
        bound = z_bound(p)
        ok, yn, zn, ey, ez, k1y, k1z, k2y, k2z = _rosenbrock_step(
            h, y, z, xa, va, ua, xb, vb, ub, xc, vc, uc, dx, dv, varying, levels, rows, extrap,
            p, bound)
        err = _error_norm(ey, ez, y, yn, z, zn, rtol, atol_y, atol_z) if ok else np.inf
        steps += 1
        bad = not math.isfinite(err) or not math.isfinite(yn) or not math.isfinite(zn)
        if bad and h * 0.25 >= h_min and steps < 50 * MAX_SUBSTEPS * n:
            h *= 0.25
            continue
        if bad:                          # hold the state over this sample (never in tests)
            yn, zn, k1y, k1z, k2y, k2z = y, z, 0.0, 0.0, 0.0, 0.0
            h = t[i_out] - tau
            err = 0.0
        if err <= 1.0 or h <= h_floor or bad:
            end = tau + h
            while i_out < n and t[i_out] <= end + 1e-9 * dt_local:   # round-off tolerance
                # Continuous extension of ode23s (Shampine & Reichelt 1997).
                th = (t[i_out] - tau) / h
                c1 = th * (1.0 - th) / (1.0 - 2.0 * _D)
                c2 = th * (th - 2.0 * _D) / (1.0 - 2.0 * _D)
                yi = y + h * (c1 * k1y + c2 * k2y)
                zi = z + h * (c1 * k1z + c2 * k2z)
                if levels.shape[0] > 1:          # one row: p already holds it
                    interpolate_into(u[i_out], levels, rows, extrap, p)
                    zi = _clip(zi, z_bound(p))
                else:
                    zi = _clip(zi, bound)
                _, _, force[i_out] = derivatives(x[i_out], v[i_out], yi, zi, p)
                ys[i_out] = yi
                zs[i_out] = zi
                i_out += 1
            tau = t[i_out - 1] if t[i_out - 1] > end else end
            y = yn
            z = _clip(zn, bound)
        h = _next_h(h, err, h_floor)
    return force, ys, zs


@njit(cache=True, nogil=True)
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
