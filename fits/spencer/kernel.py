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
_INV_1M2D = 1.0 / (1.0 - 2.0 * _D)      # of the continuous extension


@njit(cache=True, nogil=True)
def interpolate_into(u, levels, rows, extrapolate, out):
    k = levels.shape[0]
    if k == 1 or (not extrapolate and u <= levels[0]):
        out[:] = rows[0]
        return
    if not extrapolate and u >= levels[k - 1]:
        out[:] = rows[k - 1]
        return
    j = 0
    if u >= levels[k - 1]:
        j = k - 2
    elif u > levels[0]:
        while levels[j + 1] < u:
            j += 1
    w = (u - levels[j]) / (levels[j + 1] - levels[j])
    for i in range(N_PARAMS):
        out[i] = rows[j, i] + w * (rows[j + 1, i] - rows[j, i])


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


# The rates with their divisions done once per parameter row (a step then only multiplies):
# (α/s, c0/s, k0/s, γ, β, A, n, |z| bound, c1, k1, x0) with s = c0 + c1.
_AY, _CY, _KY, _GAM, _BET, _AA, _NN, _BOUND, _FC1, _FK1, _FX0 = range(11)


@njit(cache=True, nogil=True)
def coefficients_at(u, levels, rows, extrap, p):
    """The rate and force coefficients at field u (the `c` of `advance_c`, `force_c`); `p`
    receives the interpolated parameter row."""
    interpolate_into(u, levels, rows, extrap, p)
    inv_s = 1.0 / (p[_C0] + p[_C1])
    return (p[_ALPHA] * inv_s, p[_C0] * inv_s, p[_K0] * inv_s, p[_GAMMA], p[_BETA], p[_A],
            p[_N], z_bound(p), p[_C1], p[_K1], p[_X0])


@njit(cache=True, nogil=True)
def _rates(x, v, y, z, c):
    ydot = c[_AY] * z + c[_CY] * v + c[_KY] * (x - y)
    w = v - ydot
    zn1, zn = _powers(abs(z), c[_NN])
    return ydot, -c[_GAM] * abs(w) * z * zn1 - c[_BET] * w * zn + c[_AA] * w


@njit(cache=True, nogil=True)
def force_c(x, v, y, z, c):
    """Spencer's force from the state and the coefficients `c` (`coefficients_at`)."""
    ydot = c[_AY] * z + c[_CY] * v + c[_KY] * (x - y)
    return c[_FC1] * ydot + c[_FK1] * (x - c[_FX0])


@njit(cache=True, nogil=True)
def _rosenbrock_step(h, y, z, xa, va, xb, vb, xc, vc, dx, dv, ca, cb, cc):
    """One ode23s step of length h from (y, z): inputs at the start (a), middle (b) and end (c)
    of the step, input slopes dx, dv, and the rate coefficients at those three instants.

    Returns (ok, yn, zn, error vector ey, ez, k1y, k1z, k2y, k2z, w_start, w_end, the start's
    |z| bound) with w = ẋ − ẏ; ok is False when W is singular.
    """
    # rates and the analytic 2×2 Jacobian in (y, z) at the start
    f0y = ca[_AY] * z + ca[_CY] * va + ca[_KY] * (xa - y)
    w = va - f0y
    n = ca[_NN]
    zn1, zn = _powers(abs(z), n)
    f0z = -ca[_GAM] * abs(w) * z * zn1 - ca[_BET] * w * zn + ca[_AA] * w
    sgn_w = 1.0 if w > 0 else (-1.0 if w < 0 else 0.0)
    sgn_z = 1.0 if z > 0 else (-1.0 if z < 0 else 0.0)
    dzdot_dw = -ca[_GAM] * sgn_w * z * zn1 - ca[_BET] * zn + ca[_AA]
    j21 = dzdot_dw * ca[_KY]
    j22 = -n * zn1 * (ca[_GAM] * abs(w) + ca[_BET] * w * sgn_z) - dzdot_dw * ca[_AY]
    # ∂f/∂t through the inputs (the slow drift of parameters with the field is left out)
    ty = ca[_KY] * dx + ca[_CY] * dv
    tz = dzdot_dw * (dv - ty)
    # W = I − h·d·J, solved by Cramer's rule
    hd = h * _D
    a11 = 1.0 + hd * ca[_KY]
    a12 = -hd * ca[_AY]
    a21 = -hd * j21
    a22 = 1.0 - hd * j22
    det = a11 * a22 - a12 * a21
    if not (abs(det) > 1e-300) or not math.isfinite(det):
        return False, y, z, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, w, w, ca[_BOUND]
    inv = 1.0 / det
    bound = ca[_BOUND]
    r1 = f0y + hd * ty
    r2 = f0z + hd * tz
    k1y = (a22 * r1 - a12 * r2) * inv
    k1z = (a11 * r2 - a21 * r1) * inv
    f1y, f1z = _rates(xb, vb, y + 0.5 * h * k1y, _clip(z + 0.5 * h * k1z, bound), cb)
    r1 = f1y - k1y
    r2 = f1z - k1z
    k2y = (a22 * r1 - a12 * r2) * inv + k1y
    k2z = (a11 * r2 - a21 * r1) * inv + k1z
    yn = y + h * k2y
    zn = z + h * k2z
    f2y, f2z = _rates(xc, vc, yn, _clip(zn, bound), cc)
    r1 = f2y - _E32 * (k2y - f1y) - 2.0 * (k1y - f0y) + hd * ty
    r2 = f2z - _E32 * (k2z - f1z) - 2.0 * (k1z - f0z) + hd * tz
    k3y = (a22 * r1 - a12 * r2) * inv
    k3z = (a11 * r2 - a21 * r1) * inv
    ey = h / 6.0 * (k1y - 2.0 * k2y + k3y)
    ez = h / 6.0 * (k1z - 2.0 * k2z + k3z)
    return True, yn, zn, ey, ez, k1y, k1z, k2y, k2z, w, vc - f2y, bound


@njit(cache=True, nogil=True, inline="always")
def _step_between(h, y, z, xa, va, ua, xb, vb, ub, xc, vc, uc, dx, dv, varying, c, levels, rows,
                  extrap, p):
    """`_rosenbrock_step` with the coefficients `c` throughout or, when `varying`, at the field
    levels ua, ub, uc. (The coefficient tuples are never reassigned, so LLVM keeps them in
    registers.)"""
    if varying:
        return _rosenbrock_step(h, y, z, xa, va, xb, vb, xc, vc, dx, dv,
                                coefficients_at(ua, levels, rows, extrap, p),
                                coefficients_at(ub, levels, rows, extrap, p),
                                coefficients_at(uc, levels, rows, extrap, p))
    return _rosenbrock_step(h, y, z, xa, va, xb, vb, xc, vc, dx, dv, c, c, c)


@njit(cache=True, nogil=True)
def _kink_step(h, w_start, w_end, h_floor):
    """A shorter step ending just past the zero of w = ẋ − ẏ inside this step, or 0.

    |w| has a kink there (ż switches branch), which the error estimate does not see reliably
    on steps spanning several samples; ending a step on it lets the next Jacobian take the new
    branch. Steps of at most one sample (`advance`) do without: their error is as small
    without the cut (3e-6 of peak), and the cut, moving with the parameters, would make the
    force a rougher function of them (the free-play refit ended at 12.8 instead of 7.1 N)."""
    if w_start * w_end >= 0.0:
        return 0.0
    theta = w_start / (w_start - w_end)
    if theta > 0.99 or theta * h <= h_floor:
        return 0.0
    return theta * h * 1.001


@njit(cache=True, nogil=True)
def _error_norm(ey, ez, y, yn, z, zn, rtol, atol_y, atol_z):
    return max(abs(ey) / (atol_y + rtol * max(abs(y), abs(yn))),
               abs(ez) / (atol_z + rtol * max(abs(z), abs(zn))))


@njit(cache=True, nogil=True)
def _next_h(h, err, h_floor):
    # 0.8·err^(−1/3) clamped to [0.2, 5]; pow() only where the clamp does not decide
    if err <= 0.004096:
        factor = 5.0
    elif err >= 64.0:
        factor = 0.2
    else:
        factor = 0.8 / np.cbrt(err)
    return max(h * factor, h_floor)


@njit(cache=True, nogil=True)
def advance(t0, t1, x0, x1, v0, v1, u0, u1, levels, rows, extrap, y, z, h, rtol, z_scale, p):
    """Advance (y, z) from t0 to t1 with inputs linear in between.

    `h` is the suggested substep (pass ≤ 0 to start with one step per interval); returns the new
    (y, z, h). `p` is a work array of length N_PARAMS. Never returns a non-finite state for
    finite, positive parameters: a failed step is retried smaller, and at the smallest step the
    state is held.
    """
    c = coefficients_at(u0, levels, rows, extrap, p)
    varying = levels.shape[0] > 1 and u1 != u0     # parameters move only with the field
    return advance_c(t0, t1, x0, x1, v0, v1, u0, u1, levels, rows, extrap, y, z, h, rtol,
                     z_scale, p, c, varying)


@njit(cache=True, nogil=True)
def advance_c(t0, t1, x0, x1, v0, v1, u0, u1, levels, rows, extrap, y, z, h, rtol, z_scale, p,
              c, varying):
    """`advance` with the coefficients `c` at u0 given (used throughout when not `varying`)."""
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
    inv_span = 1.0 / span
    dx = (x1 - x0) * inv_span
    dv = (v1 - v0) * inv_span
    tau = t0
    steps = 0
    while tau < t1:
        steps += 1
        if steps > 50 * MAX_SUBSTEPS:      # last-resort guard; never reached in tests
            return y, z, h_floor
        last = tau + h > t1 or t1 - (tau + h) < 1e-12 * span
        if last:
            h = t1 - tau
        wa = (tau - t0) * inv_span
        wb = (tau + 0.5 * h - t0) * inv_span
        wc = (tau + h - t0) * inv_span
        xa, va = x0 + wa * (x1 - x0), v0 + wa * (v1 - v0)
        xb, vb = x0 + wb * (x1 - x0), v0 + wb * (v1 - v0)
        xc, vc = x0 + wc * (x1 - x0), v0 + wc * (v1 - v0)
        ok, yn, zn, ey, ez, _, _, _, _, _, _, bound = _step_between(
            h, y, z, xa, va, u0 + wa * (u1 - u0), xb, vb, u0 + wb * (u1 - u0), xc, vc,
            u0 + wc * (u1 - u0), dx, dv, varying, c, levels, rows, extrap, p)
        err = _error_norm(ey, ez, y, yn, z, zn, rtol, atol_y, atol_z) if ok else np.inf
        if not math.isfinite(err) or not math.isfinite(yn) or not math.isfinite(zn):
            h *= 0.25
            if h < h_min:
                return y, z, h_min
            continue
        if err <= 1.0 or h <= h_floor:
            tau = t1 if last else tau + h     # t0 + (t1 − t0) may round below t1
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
    inv_span = 1.0 / (t[j + 1] - t[j])
    w = (tau - t[j]) * inv_span
    return (x[j] + w * (x[j + 1] - x[j]), v[j] + w * (v[j + 1] - v[j]),
            u[j] + w * (u[j + 1] - u[j]), (x[j + 1] - x[j]) * inv_span,
            (v[j + 1] - v[j]) * inv_span, (u[j + 1] - u[j]) * inv_span, j)


@njit(cache=True, nogil=True, inline="always")
def _write_extension(i0, i1, t, x, v, tau, h, y, z, k1y, k1z, k2y, k2z, c, force, ys, zs):
    """Force and states at samples i0..i1−1 inside a step from tau, from the continuous
    extension of ode23s (Shampine & Reichelt 1997); a branch-free loop LLVM can vectorise."""
    inv_h = 1.0 / h
    bound = c[_BOUND]
    for i in range(i0, i1):
        th = (t[i] - tau) * inv_h
        c1 = th * (1.0 - th) * _INV_1M2D
        c2 = th * (th - 2.0 * _D) * _INV_1M2D
        yi = y + h * (c1 * k1y + c2 * k2y)
        zi = min(max(z + h * (c1 * k1z + c2 * k2z), -bound), bound)
        force[i] = force_c(x[i], v[i], yi, zi, c)
        ys[i] = yi
        zs[i] = zi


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
    c = coefficients_at(u[0], levels, rows, extrap, p)     # both loops go on from sample 0
    force[0] = force_c(x[0], v[0], y0, z0, c)
    ys[0] = y0
    zs[0] = z0
    if max_step_samples <= 1.0:
        _simulate_on_samples(t, x, v, u, levels, rows, extrap, y0, z0, rtol, z_scale, c, force,
                             ys, zs, p)
    else:
        _simulate_spanning(t, x, v, u, levels, rows, extrap, y0, z0, rtol, z_scale, c,
                           max_step_samples, force, ys, zs, p)
    return force, ys, zs


@njit(cache=True, nogil=True)
def _simulate_on_samples(t, x, v, u, levels, rows, extrap, y, z, rtol, z_scale, c, force, ys,
                         zs, p):
    n = t.shape[0]
    h = 0.0
    many = levels.shape[0] > 1
    for i in range(1, n):
        varying = many and u[i] != u[i - 1]
        y, z, h = advance_c(t[i - 1], t[i], x[i - 1], x[i], v[i - 1], v[i], u[i - 1], u[i],
                            levels, rows, extrap, y, z, h, rtol, z_scale, p, c, varying)
        if varying:
            c = coefficients_at(u[i], levels, rows, extrap, p)
        force[i] = force_c(x[i], v[i], y, z, c)
        ys[i] = y
        zs[i] = z


@njit(cache=True, nogil=True)
def _simulate_spanning(t, x, v, u, levels, rows, extrap, y, z, rtol, z_scale, c,
                       max_step_samples, force, ys, zs, p):
    n = t.shape[0]
    atol_y = rtol * 1e-3
    atol_z = rtol * z_scale
    many = levels.shape[0] > 1
    u_c = u[0]                          # the field level `c` belongs to
    tau = t[0]
    h = t[1] - t[0]
    j = 0
    i_out = 1
    steps = 0
    while i_out < n:
        dt_local = t[min(j + 1, n - 1)] - t[j]
        h = min(h, max_step_samples * dt_local, t[n - 1] - tau)
        h_floor = dt_local / MAX_SUBSTEPS
        h_min = dt_local * 1e-9
        xa, va, ua, dx, dv, du, j = _sample_input(tau, t, x, v, u, j)
        if tau + h <= t[j + 1]:          # inside one interval: the inputs are linear
            xb, vb, ub = xa + 0.5 * h * dx, va + 0.5 * h * dv, ua + 0.5 * h * du
            xc, vc, uc = xa + h * dx, va + h * dv, ua + h * du
        else:
            xb, vb, ub, _, _, _, jb = _sample_input(tau + 0.5 * h, t, x, v, u, j)
            xc, vc, uc, _, _, _, _ = _sample_input(tau + h, t, x, v, u, jb)
        ok, yn, zn, ey, ez, k1y, k1z, k2y, k2z, w0, w1, bound = _step_between(
            h, y, z, xa, va, ua, xb, vb, ub, xc, vc, uc, dx, dv,
            many and not (ua == ub == uc == u_c), c, levels, rows, extrap, p)
        h_kink = _kink_step(h, w0, w1, h_floor)
        if h_kink > 0.0:
            h = h_kink
            continue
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
            i_end = i_out
            while i_end < n and t[i_end] <= end + 1e-9 * dt_local:    # round-off tolerance
                i_end += 1
            while i_out < i_end:         # runs of one field level (one run for one level)
                run_end = i_end
                if many:
                    if u[i_out] != u_c:
                        u_c = u[i_out]
                        c = coefficients_at(u_c, levels, rows, extrap, p)
                    run_end = i_out + 1
                    while run_end < i_end and u[run_end] == u_c:
                        run_end += 1
                _write_extension(i_out, run_end, t, x, v, tau, h, y, z, k1y, k1z, k2y, k2z, c,
                                 force, ys, zs)
                i_out = run_end
            tau = t[i_out - 1] if t[i_out - 1] > end else end
            y = yn
            z = _clip(zn, bound)
        h = _next_h(h, err, h_floor)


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


# ------------------------------------------------------------ a dead band in the mount (play)
#
# The rod drives the piston through a mount with a total gap of 2·g2. In contact on side s
# (±1) the piston sits at x − s·g2 and moves with the rod, and the force can only push
# (s·F ≥ 0). In the open gap no force passes: the piston is massless, so it moves just so that
# the damper's own force is zero (its Bouc-Wen and gas forces relax through the oil) until the
# rod takes it up at the other end. Events are located inside the sample interval (the force's
# zero crossing, the gap closing), so the force is a smooth function of the gap.

FREE_SUBSTEPS_MAX = 400


@njit(cache=True, nogil=True)
def _piston_rates(f_mount, xd, y, z, c):
    """(ẋd, ẏ, ż) of a massless piston pushed by the force `f_mount`: the Spencer force is
    affine in the piston's velocity, F = a + b·ẋd, and equals it."""
    a = c[_FC1] * (c[_AY] * z + c[_KY] * (xd - y)) + c[_FK1] * (xd - c[_FX0])
    xd_dot = (f_mount - a) / (c[_FC1] * c[_CY])
    ydot, zdot = _rates(xd, xd_dot, y, z, c)
    return xd_dot, ydot, zdot


@njit(cache=True, nogil=True)
def free_span(span, xd, y, z, c):
    """Advance the free piston (xd, y, z) by `span` seconds: classical RK4 with as many
    substeps as the z equation's rate needs for stability (capped), z kept in its bound."""
    zn1, _ = _powers(abs(z), c[_NN])
    w0 = abs(-(c[_AY] * z + c[_KY] * (xd - y)) / c[_CY])
    rate = (c[_AA] * c[_AY] + c[_KY]) / c[_CY] + c[_NN] * (abs(c[_GAM]) + abs(c[_BET])) * (
        w0 * zn1 + abs(z) * zn1 * c[_AY] / c[_CY])
    m = int(min(max(math.ceil(span * rate / 2.0), 1.0), FREE_SUBSTEPS_MAX))
    h = span / m
    hh = 0.5 * h
    bound = c[_BOUND]
    for _ in range(m):          # in the open gap no force passes: the piston's force is 0
        a1, b1, c1 = _piston_rates(0.0, xd, y, z, c)
        a2, b2, c2 = _piston_rates(0.0, xd + hh * a1, y + hh * b1, _clip(z + hh * c1, bound), c)
        a3, b3, c3 = _piston_rates(0.0, xd + hh * a2, y + hh * b2, _clip(z + hh * c2, bound), c)
        a4, b4, c4 = _piston_rates(0.0, xd + h * a3, y + h * b3, _clip(z + h * c3, bound), c)
        xd += h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        y += h / 6.0 * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
        z = _clip(z + h / 6.0 * (c1 + 2.0 * c2 + 2.0 * c3 + c4), bound)
    return xd, y, z


EVENT_ITERATIONS = 3          # regula falsi steps that place an event inside an interval


@njit(cache=True, nogil=True)
def _inputs_at(theta, span, x0, x1, v0, v1, u0, u1):
    """(x, ẋ, u) at fraction theta of an interval, ẋ and u linear. The rod's position is cubic
    in x and ẋ at its ends: the contact events sit near reversals, where the chord misses a
    sine by A·ω²·Δt²/8."""
    t2 = theta * theta
    t3 = t2 * theta
    return ((2.0 * t3 - 3.0 * t2 + 1.0) * x0 + (t3 - 2.0 * t2 + theta) * span * v0
            + (3.0 * t2 - 2.0 * t3) * x1 + (t3 - t2) * span * v1,
            v0 + theta * (v1 - v0), u0 + theta * (u1 - u0))


@njit(cache=True, nogil=True)
def advance_with_play(t0, t1, x0, x1, v0, v1, u0, u1, levels, rows, extrap, y, z, h, rtol,
                      z_scale, p, c, varying, g2, xd, side, f0):
    """`advance_c` over one sample interval through a mount with play of half-width g2:
    `xd` the piston's position, `side` the contact (±1, 0 while the gap is open), `f0` the
    force at t0. Returns (y, z, h, xd, side, force at t1)."""
    span = t1 - t0
    c_end = coefficients_at(u1, levels, rows, extrap, p) if varying else c
    ta, xa, va, ua = t0, x0, v0, u0
    if side != 0:
        yn, zn, hn = advance_c(t0, t1, x0 - side * g2, x1 - side * g2, v0, v1, u0, u1, levels,
                               rows, extrap, y, z, h, rtol, z_scale, p, c, varying)
        f1 = force_c(x1 - side * g2, v1, yn, zn, c_end)
        if side * f1 >= 0.0:
            return yn, zn, hn, x1 - side * g2, side, f1
        # the contact opens where the force through it reaches zero
        lo, f_lo, hi, f_hi = 0.0, side * f0, 1.0, side * f1
        theta = 0.0
        y_e, z_e, h_e = y, z, h
        if f_lo > 0.0:
            for _ in range(EVENT_ITERATIONS):
                theta = lo + (hi - lo) * f_lo / (f_lo - f_hi)
                tm = t0 + theta * span
                xm, vm, um = _inputs_at(theta, span, x0, x1, v0, v1, u0, u1)
                y_e, z_e, h_e = advance_c(t0, tm, x0 - side * g2, xm - side * g2, v0, vm, u0, um,
                                          levels, rows, extrap, y, z, h, rtol, z_scale, p, c,
                                          varying)
                fm = side * force_c(xm - side * g2, vm, y_e, z_e,
                                    coefficients_at(um, levels, rows, extrap, p) if varying else c)
                if fm > 0.0:
                    lo, f_lo = theta, fm
                else:
                    hi, f_hi = theta, fm
        ta = t0 + theta * span
        xa, va, ua = _inputs_at(theta, span, x0, x1, v0, v1, u0, u1)
        y, z, h = y_e, z_e, h_e
        xd = xa - side * g2
        side = 0
    xn, yn, zn = free_span(t1 - ta, xd, y, z, c)
    e1 = x1 - xn
    if abs(e1) < g2:
        return yn, zn, h, xn, 0, 0.0
    # the rod takes the piston up where x − xd reaches ±g2
    s = 1 if e1 > 0.0 else -1
    lo, g_lo, hi, g_hi = 0.0, s * (xa - xd) - g2, 1.0, s * e1 - g2
    theta = 0.0
    xd_e, y_e, z_e = xd, y, z
    rest = t1 - ta
    if g_lo < 0.0:
        for _ in range(EVENT_ITERATIONS):
            theta = lo + (hi - lo) * g_lo / (g_lo - g_hi)
            xd_e, y_e, z_e = free_span(theta * rest, xd, y, z, c)
            gm = s * (_inputs_at(theta, rest, xa, x1, va, v1, ua, u1)[0] - xd_e) - g2
            if gm < 0.0:
                lo, g_lo = theta, gm
            else:
                hi, g_hi = theta, gm
    tb = ta + theta * rest
    xb, vb, ub = _inputs_at(theta, rest, xa, x1, va, v1, ua, u1)
    y, z = y_e, z_e
    if t1 - tb > 1e-9 * span:
        y, z, h = advance_c(tb, t1, xb - s * g2, x1 - s * g2, vb, v1, ub, u1, levels, rows,
                            extrap, y, z, h, rtol, z_scale, p, c, varying)
    return y, z, h, x1 - s * g2, s, force_c(x1 - s * g2, v1, y, z, c_end)


# A compliant contact: beyond the gap the mount is a spring of compliance `cm` (m/N), and the
# massless piston moves so that the damper's force equals the mount's (`_piston_rates`). One
# stiff ODE in (xd, y, z) for both the open gap (mount force zero) and contact, integrated by
# the same ode23s pair with a 3×3 Jacobian taken by differences.

@njit(cache=True, nogil=True)
def _mount_force(e, g2, cm):
    if e > g2:
        return (e - g2) / cm
    if e < -g2:
        return (e + g2) / cm
    return 0.0


@njit(cache=True, nogil=True)
def _mount_rates(x, xd, y, z, c, g2, cm):
    """(ẋd, ẏ, ż) behind a compliant mount with play."""
    return _piston_rates(_mount_force(x - xd, g2, cm), xd, y, z, c)


@njit(cache=True, nogil=True, inline="always")
def _solve3(a11, a12, a13, a21, a22, a23, a31, a32, a33, r1, r2, r3):
    """Cramer's rule for a 3×3 system; returns (ok, s1, s2, s3)."""
    c11 = a22 * a33 - a23 * a32
    c12 = a23 * a31 - a21 * a33
    c13 = a21 * a32 - a22 * a31
    det = a11 * c11 + a12 * c12 + a13 * c13
    if not (abs(det) > 1e-300) or not math.isfinite(det):
        return False, 0.0, 0.0, 0.0
    inv = 1.0 / det
    s1 = (r1 * c11 + a12 * (a23 * r3 - r2 * a33) + a13 * (r2 * a32 - a22 * r3)) * inv
    s2 = (a11 * (r2 * a33 - a23 * r3) + r1 * c12 + a13 * (a21 * r3 - r2 * a31)) * inv
    s3 = (a11 * (a22 * r3 - r2 * a32) + a12 * (r2 * a31 - a21 * r3) + r1 * c13) * inv
    return True, s1, s2, s3


@njit(cache=True, nogil=True, inline="always")
def _rod_at(theta, span, x0, x1, v0, v1):
    """(x, ẋ) at fraction theta of an interval: the chord bent by the curvature v1 − v0 gives
    (a stiff mount passes the chord's miss, A·ω²·Δt²/8, as k times that in force). Only the
    change of v enters, not v itself: rounded time stamps leave it right, as the chord."""
    bend = 0.5 * (v1 - v0) * span
    return (x0 + theta * (x1 - x0) - theta * (1.0 - theta) * bend,
            ((x1 - x0) - (1.0 - 2.0 * theta) * bend) / span)


@njit(cache=True, nogil=True)
def advance_mount(t0, t1, x0, x1, v0, v1, xd, y, z, h, rtol, z_scale, c, g2, cm):
    """Advance (xd, y, z) from t0 to t1 behind a compliant mount (`_rod_at`: the rod's
    position with its curvature); returns (xd, y, z, h, mount force at t1). Adaptive ode23s
    substeps."""
    span = t1 - t0
    if h <= 0.0 or h > span:
        h = span
    h_floor = span / MAX_SUBSTEPS
    atol_x = rtol * 1e-3
    atol_z = rtol * z_scale
    bound = c[_BOUND]
    tau = t0
    guard = 0
    while tau < t1 and guard < 50 * MAX_SUBSTEPS:
        guard += 1
        last = tau + h >= t1 - 1e-12 * span
        if last:
            h = t1 - tau
        xa, dxdt = _rod_at((tau - t0) / span, span, x0, x1, v0, v1)
        xm, _ = _rod_at((tau + 0.5 * h - t0) / span, span, x0, x1, v0, v1)
        xe, _ = _rod_at((tau + h - t0) / span, span, x0, x1, v0, v1)
        f0a, f0b, f0c = _mount_rates(xa, xd, y, z, c, g2, cm)
        # the Jacobian in (xd, y, z) and ∂f/∂t (through the rod) by differences
        dx_ = 1e-7 * max(abs(xd), 1e-6)
        dy_ = 1e-7 * max(abs(y), 1e-6)
        dz_ = 1e-7 * max(abs(z), atol_z * 1e3, 1e-12)
        r1a, r1b, r1c = _mount_rates(xa, xd + dx_, y, z, c, g2, cm)
        r2a, r2b, r2c = _mount_rates(xa, xd, y + dy_, z, c, g2, cm)
        r3a, r3b, r3c = _mount_rates(xa, xd, y, z + dz_, c, g2, cm)
        rta, rtb, rtc = _mount_rates(xa + dx_, xd, y, z, c, g2, cm)
        hd = h * _D
        ta_, tb_, tc_ = ((rta - f0a) / dx_ * dxdt, (rtb - f0b) / dx_ * dxdt,
                         (rtc - f0c) / dx_ * dxdt)
        w11, w12, w13 = 1.0 - hd * (r1a - f0a) / dx_, -hd * (r2a - f0a) / dy_, -hd * (r3a - f0a) / dz_
        w21, w22, w23 = -hd * (r1b - f0b) / dx_, 1.0 - hd * (r2b - f0b) / dy_, -hd * (r3b - f0b) / dz_
        w31, w32, w33 = -hd * (r1c - f0c) / dx_, -hd * (r2c - f0c) / dy_, 1.0 - hd * (r3c - f0c) / dz_
        err = np.inf
        nx, ny, nz = xd, y, z
        ok, k1a, k1b, k1c = _solve3(w11, w12, w13, w21, w22, w23, w31, w32, w33,
                                    f0a + hd * ta_, f0b + hd * tb_, f0c + hd * tc_)
        if ok:
            f1a, f1b, f1c = _mount_rates(xm, xd + 0.5 * h * k1a, y + 0.5 * h * k1b,
                                         _clip(z + 0.5 * h * k1c, bound), c, g2, cm)
            ok, s1, s2, s3 = _solve3(w11, w12, w13, w21, w22, w23, w31, w32, w33,
                                     f1a - k1a, f1b - k1b, f1c - k1c)
            k2a, k2b, k2c = s1 + k1a, s2 + k1b, s3 + k1c
            nx, ny, nz = xd + h * k2a, y + h * k2b, z + h * k2c
            f2a, f2b, f2c = _mount_rates(xe, nx, ny, _clip(nz, bound), c, g2, cm)
            ok3, k3a, k3b, k3c = _solve3(
                w11, w12, w13, w21, w22, w23, w31, w32, w33,
                f2a - _E32 * (k2a - f1a) - 2.0 * (k1a - f0a) + hd * ta_,
                f2b - _E32 * (k2b - f1b) - 2.0 * (k1b - f0b) + hd * tb_,
                f2c - _E32 * (k2c - f1c) - 2.0 * (k1c - f0c) + hd * tc_)
            if ok and ok3:
                err = max(abs(h / 6.0 * (k1a - 2.0 * k2a + k3a)) / (atol_x + rtol * max(abs(xd), abs(nx))),
                          abs(h / 6.0 * (k1b - 2.0 * k2b + k3b)) / (atol_x + rtol * max(abs(y), abs(ny))),
                          abs(h / 6.0 * (k1c - 2.0 * k2c + k3c)) / (atol_z + rtol * max(abs(z), abs(nz))))
        if not math.isfinite(err):
            h *= 0.25
            if h < span * 1e-9:
                break
            continue
        if err <= 1.0 or h <= h_floor:
            tau = t1 if last else tau + h
            xd, y, z = nx, ny, _clip(nz, bound)
        h = _next_h(h, err, h_floor)
    return xd, y, z, h, _mount_force(x1 - xd, g2, cm)
