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

A fitted damper's effects (fits.model.effects) run in the same loop, composed as
`fits.model.damper.DamperModel` composes them: command lags → Spencer with its parameters scaled
(heat, flow direction) behind an optional mount with play → + inertia, friction, gas → output
asymmetry, all of it behind a series compliance. Their parameters come as one float vector
(indices below, parsed by control.py); all zero, the damper without effects.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from fits.model.damper import MOUNT_RTOL_FACTOR
from fits.model.effects import GasSpring
from fits.spencer import jit_cache
from fits.spencer import kernel as spencer_kernel
from fits.spencer.kernel import (
    N_PARAMS,
    advance,
    advance_mount,
    advance_with_play,
    coefficients_at,
    derivatives,
    interpolate_into,
    z_scale_of,
)

jit_cache.drop_if_changed(__file__, spencer_kernel)    # the kernels here inline `advance`

# Controller codes (see control.py for the laws in words).
CONSTANT, SKYHOOK_ONOFF, SKYHOOK, GROUNDHOOK_ONOFF, GROUNDHOOK, HYBRID = range(6)
# Controller parameter vector: [current, i_min, i_max, c_sky, c_ground, hybrid_alpha]
N_CTRL = 6

_XS, _XU, _VS, _VU = 5, 6, 12, 13
_ALPHA, _C0, _C1, _K0, _K1, _X0, _BETA, _GAMMA, _A, _N = range(10)

# The effect vector (SI units; a zero magnitude turns its term off). control.effect_vector
# fills it from a fit file's effects.
(LAG_TAU_S, LAG_SECOND_TAU_S, LAG_THIRD_TAU_S,                 # current_lag
 INERTIA_KG,                                                   # fluid_inertia
 FRICTION_N, BREAKAWAY_N, STRIBECK_M_S, FRICTION_SMOOTHING_M_S,  # coulomb_friction
 GAS_STIFFNESS_N_M, GAS_LENGTH_M, GAS_INDEX,                   # gas_spring (κ the law's own)
 OUTPUT_ASYMMETRY,                                             # asymmetric_damping
 VALVE_VISCOUS, VALVE_YIELD, VALVE_SMOOTHING_M_S,              # valve_asymmetry
 FADE_PER_J, YIELD_FADE_PER_J, COOLING_TIME_S,                 # thermal_fade
 PLAY_HALF_GAP_M, PLAY_COMPLIANCE_M_N,                         # free_play
 SERIES_COMPLIANCE_M_N,                                        # series_compliance
 ) = range(21)
N_EFFECT_PARAMS = 21
#: the command's lag chain: current_lag's three stages, then Spencer's η
LAG_STAGES = 4

#: The fitting library's laws take x > 0 as compression (fits.model.effects: GasSpring,
#: ValveAsymmetry), the link's x_rel = xs − xu extension; so the library's stroke is
#: FIT_SIGN·x_rel and the link force FIT_SIGN·(library force). Spencer, inertia and friction
#: are odd and do not see it; the gas spring, valve and output asymmetry and the preload do.
FIT_SIGN = -1.0
_GAS_MIN_RATIO = GasSpring.MIN_RATIO          # the library's own figures: the same laws
_MOUNT_RTOL_FACTOR = MOUNT_RTOL_FACTOR


@njit(cache=True, nogil=True)
def step_linear(phi, g0, g1, x, u0, u1, out):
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
def _command(mode, ctrl, vs, vu, xr, vd, y, z, levels, rows, extrap, p, f_fixed):
    """Coil command for the next substep from the state at its start; the controller's force
    model takes the damper's own stroke (xr, vd): behind a series compliance or a mount with
    play that is not the link's relative motion. `f_fixed`: the effects' force that no current
    changes (`_current_free_force`), which the MR part need not supply."""
    i_min = ctrl[1]
    i_max = ctrl[2]
    if mode == CONSTANT:
        return min(max(ctrl[0], i_min), i_max)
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
    interpolate_into(i_min, levels, rows, extrap, p)
    f_lo = _damper_force(xr, vd, y, z, p)
    interpolate_into(i_max, levels, rows, extrap, p)
    f_hi = _damper_force(xr, vd, y, z, p)
    span = f_hi - f_lo
    if span == 0.0:
        return i_min
    w = (desired - f_fixed - f_lo) / span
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
            store_outputs(states, acc, k_out, x, a_c, b_c, q[k], qd[k], 0.0)
            k_out += 1
        if k == n_steps:
            break
        u0[0] = q[k]
        u0[1] = qd[k]
        u1[0] = q[k + 1]
        u1[1] = qd[k + 1]
        step_linear(phi, g0, g1, x, u0, u1, xn)
        x[:] = xn
    return states, acc


@njit(cache=True, nogil=True)
def store_outputs(states, acc, k, x, a_c, b_c, q, qd, f):
    for i in range(14):
        states[k, i] = x[i]
    for i in range(7):
        r = 7 + i
        s = b_c[r, 0] * q + b_c[r, 1] * qd + b_c[r, 2] * f
        for j in range(14):
            s += a_c[r, j] * x[j]
        acc[k, i] = s


# ------------------------------------------------------------------------- a fitted damper's effects


@njit(cache=True, nogil=True)
def _lag_transition(rates, n, dt):
    """exp(M·dt) of the lag chain ẋ_i = r_i·(x_{i−1} − x_i), x_{−1} the command: with the
    command held over a substep the stages' deviations from it evolve by this matrix exactly.
    Scaling and squaring of a Taylor series (equal rates need no special case); plain loops,
    which compile in a fraction of the time numpy's array expressions take."""
    norm = 0.0
    for i in range(n):
        norm = max(norm, 2.0 * rates[i] * dt)
    squarings = 0
    while norm > 0.5:
        norm *= 0.5
        squarings += 1
    scale = dt * 0.5 ** squarings
    m = np.zeros((LAG_STAGES, LAG_STAGES))
    for i in range(n):
        m[i, i] = -rates[i] * scale
        if i > 0:
            m[i, i - 1] = rates[i] * scale
    out = np.zeros((LAG_STAGES, LAG_STAGES))
    term = np.zeros((LAG_STAGES, LAG_STAGES))
    for i in range(LAG_STAGES):
        out[i, i] = 1.0
        term[i, i] = 1.0
    for k in range(1, 18):
        term = _matmul(term, m)
        for i in range(LAG_STAGES):
            for j in range(LAG_STAGES):
                term[i, j] /= k
                out[i, j] += term[i, j]
    for _ in range(squarings):
        out = _matmul(out, out)
    return out


@njit(cache=True, nogil=True)
def _matmul(a, b):
    n = a.shape[0]
    out = np.zeros((n, n))
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for k in range(n):
                acc += a[i, k] * b[k, j]
            out[i, j] = acc
    return out


@njit(cache=True, nogil=True)
def _friction(v, fx):
    """coulomb_friction of the stroke velocity and its slope: [F_c + F_b·exp(−(v/v_s)²)]·tanh(v/ε)
    (odd, so the same in the link's frame)."""
    eps = fx[FRICTION_SMOOTHING_M_S]
    th = math.tanh(v / eps)
    level = fx[FRICTION_N]
    dlevel = 0.0
    if fx[BREAKAWAY_N] != 0.0:
        vs = fx[STRIBECK_M_S]
        bump = fx[BREAKAWAY_N] * math.exp(-(v / vs) ** 2)
        level += bump
        dlevel = -2.0 * v / (vs * vs) * bump
    return level * th, dlevel * th + level * (1.0 - th * th) / eps


@njit(cache=True, nogil=True)
def _current_free_force(x, v, fx):
    """The friction and gas-spring force at stroke x and velocity v: no coil current changes
    it. (Fluid inertia's needs the substep's acceleration, not known when the command is set.)"""
    f = 0.0
    if fx[FRICTION_N] != 0.0 or fx[BREAKAWAY_N] != 0.0:
        f += _friction(v, fx)[0]
    if fx[GAS_STIFFNESS_N_M] != 0.0:
        f += _gas(x, fx)[0]
    return f


@njit(cache=True, nogil=True)
def _gas(x, fx):
    """gas_spring in the link's frame and its stiffness: F = k·L/κ·[(1 − s/L)^(−κ) − 1] of the
    library's stroke s = FIT_SIGN·x, zero at the vehicle's static ride height (taken as the
    fit's zero stroke; the static gas force is part of the static equilibrium)."""
    k = fx[GAS_STIFFNESS_N_M]
    length = fx[GAS_LENGTH_M]
    kappa = fx[GAS_INDEX]
    ratio = 1.0 - FIT_SIGN * x / length
    if ratio <= _GAS_MIN_RATIO:
        return FIT_SIGN * k * length / kappa * (_GAS_MIN_RATIO ** (-kappa) - 1.0), 0.0
    return FIT_SIGN * k * length / kappa * (ratio ** (-kappa) - 1.0), k * ratio ** (-kappa - 1.0)


@njit(cache=True, nogil=True)
def _play_rest(k1, x0, g2, cm):
    """(contact side, piston − stroke, mount force) of a mount with play at rest, x0 already in
    the link's frame: the preload −k1·x0 presses the piston against one end (and compresses a
    compliant contact), unless it cannot hold it there; then the gap is open and the piston
    sits where the gas force vanishes."""
    preload = -k1 * x0
    if abs(preload) <= k1 * g2:
        return 0, x0, 0.0
    side = 1 if preload > 0.0 else -1
    force = k1 * (-side * g2 - x0) / (1.0 + k1 * cm)
    return side, -side * g2 - cm * force, force


@njit(cache=True, nogil=True)
def _stroke_slopes(x, v, y, z, p, dt):
    """(∂F/∂x, ∂F/∂v) of the Spencer force at a substep's end to the end stroke, through
    (y, z) as well: a trapezoidal linearisation over the substep from its unperturbed start.
    Behind a series compliance the end stroke moves with the end force by C, far more than
    the link's own motion does, and z's pre-yield stiffness (≈ α·A) then dominates the slope;
    c_eff, k_eff alone leave the iteration diverging."""
    s = p[_C0] + p[_C1]
    ay = p[_ALPHA] / s
    cy = p[_C0] / s
    ky = p[_K0] / s
    w = v - (ay * z + cy * v + ky * (x - y))
    az = abs(z)
    n = p[_N]
    zn1 = az ** (n - 1.0)
    sw = 1.0 if w > 0.0 else (-1.0 if w < 0.0 else 0.0)
    sz = 1.0 if z > 0.0 else (-1.0 if z < 0.0 else 0.0)
    dz_dw = -p[_GAMMA] * sw * z * zn1 - p[_BETA] * az * zn1 + p[_A]
    dz_dz = -n * zn1 * (p[_GAMMA] * abs(w) + p[_BETA] * w * sz)
    half = 0.5 * dt
    q = half * max(dz_dw, 0.0) / (1.0 + half * max(-dz_dz, 0.0))
    den = 1.0 + ky * half + ay * q
    return p[_C1] * ky / den + p[_K1], p[_C1] * (ay * q + cy) / den


@njit(cache=True, nogil=True)
def _scale_rows(rows, scaled, f_alpha, f_c0, f_c1):
    for r in range(rows.shape[0]):
        scaled[r, _ALPHA] = rows[r, _ALPHA] * f_alpha
        scaled[r, _C0] = rows[r, _C0] * f_c0
        scaled[r, _C1] = rows[r, _C1] * f_c1


@njit(cache=True, nogil=True)
def simulate_mr(phi, g0, g1, a_c, b_c, x0, q, qd, sub, dt, levels, rows, extrap, eta,
                        mode, ctrl, n_iter, rtol, fx):
    """Vehicle with the Spencer MR damper in the suspension link, a semi-active controller
    and the fitted effects of `fx` (the indices above; all zero: the plain damper, whose
    terms are then skipped).

    Over a substep the end force f⁺ is still the unknown of the Newton iteration; what depends
    on it enters its slope: inertia (the relative acceleration is affine in f⁺), friction's and
    the gas spring's slopes, the series compliance (the damper strokes x_rel − C·f, its velocity
    v_rel − C·(f⁺ − f)/dt), the output asymmetry's factor; an open gap passes no force and has
    no slope (the iteration is then a substitution). The parameter scaling is held over the
    substep: heat from the power at its start (as the library, explicit), flow direction from
    the velocity at its middle with the end extrapolated from the force guess.

    Returns (states (n_out,14), accelerations (n_out,7), force, command, field, y, z, heat)
    with the per-output arrays of length n_out; heat is what the damper stores (J)."""
    n_steps = q.shape[0] - 1
    n_out = n_steps // sub + 1
    states = np.empty((n_out, 14))
    acc = np.empty((n_out, 7))
    force_o = np.empty(n_out)
    cmd_o = np.empty(n_out)
    field_o = np.empty(n_out)
    y_o = np.empty(n_out)
    z_o = np.empty(n_out)
    heat_o = np.empty(n_out)
    p = np.empty(N_PARAMS)
    z_scale = z_scale_of(rows)
    lag = math.exp(-eta * dt) if math.isfinite(eta) else 0.0

    series = fx[SERIES_COMPLIANCE_M_N]
    g2 = fx[PLAY_HALF_GAP_M]
    play = g2 > 0.0
    cm = fx[PLAY_COMPLIANCE_M_N] if play else 0.0
    mass = fx[INERTIA_KG]
    friction = fx[FRICTION_N] != 0.0 or fx[BREAKAWAY_N] != 0.0
    gas = fx[GAS_STIFFNESS_N_M] != 0.0
    r_out = fx[OUTPUT_ASYMMETRY]
    a_c0 = fx[VALVE_VISCOUS]
    a_alpha = fx[VALVE_YIELD]
    valve = a_c0 != 0.0 or a_alpha != 0.0
    fade_c = fx[FADE_PER_J]
    fade_alpha = fx[YIELD_FADE_PER_J]
    fade = fade_c != 0.0 or fade_alpha != 0.0
    cooling = math.exp(-dt / fx[COOLING_TIME_S]) if fade else 1.0
    # the command's lag stages, then Spencer's η: one chain, integrated exactly
    rates = np.zeros(LAG_STAGES)
    n_lag = 0
    for tau in (fx[LAG_TAU_S], fx[LAG_SECOND_TAU_S], fx[LAG_THIRD_TAU_S]):
        if tau > 0.0:
            rates[n_lag] = 1.0 / tau
            n_lag += 1
    chain = n_lag > 0
    if chain and math.isfinite(eta):
        rates[n_lag] = eta
        n_lag += 1
    lag_phi = _lag_transition(rates, n_lag, dt)
    stages = np.zeros(LAG_STAGES)
    stages_new = np.zeros(LAG_STAGES)

    scaled = rows.copy()
    if play:          # the play kernels see the absolute force: the preload in the link's frame
        for r in range(rows.shape[0]):
            scaled[r, _X0] = FIT_SIGN * rows[r, _X0]
    x = x0.copy()
    base = np.empty(14)
    u0 = np.zeros(3)
    u1 = np.zeros(3)
    xd = x[_XS] - x[_XU]     # the damper's own stroke and velocity (behind the series compliance)
    vd = x[_VS] - x[_VU]
    y = xd                   # damper at rest before the record
    z = 0.0
    h = 0.0
    cmd = _command(mode, ctrl, x[_VS], x[_VU], xd, vd, y, z, levels, scaled, extrap, p,
                   _current_free_force(xd, vd, fx))
    u = cmd                  # field settled at the first command
    for i in range(n_lag):
        stages[i] = cmd
    interpolate_into(u, levels, scaled, extrap, p)
    side = 0
    xp = xd                  # the piston behind the mount with play
    f_abs = 0.0              # the force through it (absolute)
    if play:
        side, offset, f_abs = _play_rest(p[_K1], p[_X0], g2, cm)
        xp = xd + offset
        y = xp
        f = 0.0
    else:
        f = _damper_force(xd, vd, y, z, p)
    f_prev = f
    heat = 0.0
    power = 0.0
    # Sensitivity of the end-of-step relative motion (and the damper's stroke) to the end force.
    bx = g1[_XS, 2] - g1[_XU, 2]
    bv = g1[_VS, 2] - g1[_VU, 2]
    bx_d = bx
    bv_d = bv
    if series > 0.0:
        bx_d = bx - series
        bv_d = bv - series / dt
    # and of the end relative acceleration (inertia): aa + ba·f⁺
    ba = b_c[_VS, 2] - b_c[_VU, 2]
    for j in range(14):
        ba += (a_c[_VS, j] - a_c[_VU, j]) * g1[j, 2]
    k_out = 0
    for k in range(n_steps + 1):
        if k % sub == 0:
            store_outputs(states, acc, k_out, x, a_c, b_c, q[k], qd[k], f)
            force_o[k_out] = f
            cmd_o[k_out] = cmd
            field_o[k_out] = u
            y_o[k_out] = y
            z_o[k_out] = z
            heat_o[k_out] = heat
            k_out += 1
        if k == n_steps:
            break
        u0[0] = q[k]
        u0[1] = qd[k]
        u0[2] = f
        u1[0] = q[k + 1]
        u1[1] = qd[k + 1]
        u1[2] = 0.0
        step_linear(phi, g0, g1, x, u0, u1, base)
        ax = base[_XS] - base[_XU]
        av = base[_VS] - base[_VU]
        aa = 0.0
        if mass != 0.0:
            aa = (b_c[_VS, 0] - b_c[_VU, 0]) * q[k + 1] + (b_c[_VS, 1] - b_c[_VU, 1]) * qd[k + 1]
            for j in range(14):
                aa += (a_c[_VS, j] - a_c[_VU, j]) * base[j]
        f_new = 2.0 * f - f_prev   # linear extrapolation as the first guess
        if fade or valve:
            if fade:
                heat = heat * cooling + power * dt
            f_alpha = 1.0
            f_c0 = 1.0
            f_c1 = 1.0
            if fade:
                f_c0 = math.exp(-fade_c * heat)
                f_c1 = f_c0
                f_alpha = math.exp(-fade_alpha * heat)
            if valve:
                vd_end = av + bv * f_new
                if series > 0.0:
                    vd_end -= series * (f_new - f) / dt
                flow = math.tanh(FIT_SIGN * 0.5 * (vd + vd_end) / fx[VALVE_SMOOTHING_M_S])
                f_c0 *= 1.0 - a_c0 * flow
                f_alpha *= 1.0 - a_alpha * flow
            _scale_rows(rows, scaled, f_alpha, f_c0, f_c1)
        xp_at = xp if play else xd
        cmd = _command(mode, ctrl, x[_VS], x[_VU], xp_at, vd, y, z, levels, scaled, extrap, p,
                       _current_free_force(xd, vd, fx))
        if chain:
            for i in range(n_lag):
                acc_i = 0.0
                for j in range(n_lag):
                    acc_i += lag_phi[i, j] * (stages[j] - cmd)
                stages_new[i] = cmd + acc_i
            for i in range(n_lag):
                stages[i] = stages_new[i]
            u_next = stages[n_lag - 1]
        else:
            u_next = cmd + (u - cmd) * lag
        varying = levels.shape[0] > 1 and u_next != u
        xd0 = xd
        vd0 = vd
        y_new = y
        z_new = z
        h_new = h
        xp_new = xp
        side_new = side
        fa_new = f_abs
        f_sp = 0.0
        for _ in range(n_iter):
            xd1 = ax + bx * f_new
            vd1 = av + bv * f_new
            if series > 0.0:
                xd1 -= series * f_new
                vd1 -= series * (f_new - f) / dt
            contact = True
            if play:
                c_start = coefficients_at(u, levels, scaled, extrap, p)
                if cm > 0.0:
                    xp_new, y_new, z_new, h_new, fa_new = advance_mount(
                        0.0, dt, xd0, xd1, vd0, vd1, xp, y, z, h, _MOUNT_RTOL_FACTOR * rtol, z_scale,
                        c_start, g2, cm)
                    contact = abs(xd1 - xp_new) > g2
                else:
                    y_new, z_new, h_new, xp_new, side_new, fa_new = advance_with_play(
                        0.0, dt, xd0, xd1, vd0, vd1, u, u_next, levels, scaled, extrap, y, z, h,
                        rtol, z_scale, p, c_start, varying, g2, xp, side, f_abs)
                    contact = side_new != 0
            else:
                y_new, z_new, h_new = advance(0.0, dt, xd0, xd1, vd0, vd1, u, u_next, levels,
                                              scaled, extrap, y, z, h, rtol, z_scale, p)
            interpolate_into(u_next, levels, scaled, extrap, p)
            s = p[_C0] + p[_C1]
            c_eff = p[_C0] * p[_C1] / s
            k_eff = p[_C1] * p[_K0] / s + p[_K1]
            if play:
                rest = _play_rest(p[_K1], p[_X0], g2, cm)[2]
                f_sp = fa_new
                g = fa_new - rest
                if series > 0.0:
                    k_eff, c_eff = _stroke_slopes(xp_new, vd1, y_new, z_new, p, dt)
                if not contact:
                    slope = 1.0
                elif cm > 0.0:    # the contact's spring in series with the damper's stiffness
                    k_sp = k_eff + c_eff * bv_d / bx_d
                    slope = 1.0 - k_sp / (1.0 + cm * k_sp) * bx_d
                else:
                    slope = 1.0 - c_eff * bv_d - k_eff * bx_d
            else:
                rest = -FIT_SIGN * p[_K1] * p[_X0]
                g = _damper_force(xd1, vd1, y_new, z_new, p)
                f_sp = g + rest
                if series > 0.0:
                    k_eff, c_eff = _stroke_slopes(xd1, vd1, y_new, z_new, p, dt)
                slope = 1.0 - c_eff * bv_d - k_eff * bx_d
            if mass != 0.0:
                g += mass * (aa + ba * f_new)
                slope -= mass * ba
            if friction:
                f_fr, d_fr = _friction(vd1, fx)
                g += f_fr
                slope -= d_fr * bv_d
            if gas:
                f_gas, k_gas = _gas(xd1, fx)
                g += f_gas
                slope -= k_gas * bx_d
            if r_out != 0.0:  # F + r·|F| of the library's (absolute) force, about the rest force
                total = g + rest
                gain = 1.0 + FIT_SIGN * r_out * (1.0 if total > 0.0 else -1.0)
                g = total + FIT_SIGN * r_out * abs(total) - (rest + FIT_SIGN * r_out * abs(rest))
                slope = 1.0 - gain * (1.0 - slope)
            f_new = f_new - (f_new - g) / slope
        for i in range(14):
            x[i] = base[i] + g1[i, 2] * f_new
        xd = x[_XS] - x[_XU]
        vd = x[_VS] - x[_VU]
        if series > 0.0:
            xd -= series * f_new
            vd -= series * (f_new - f) / dt
        y = y_new
        z = z_new
        h = h_new
        xp = xp_new
        side = side_new
        f_abs = fa_new
        power = f_sp * vd      # the Spencer force's power heats the damper (as the library)
        u = u_next
        f_prev = f
        f = f_new
    return states, acc, force_o, cmd_o, field_o, y_o, z_o, heat_o
