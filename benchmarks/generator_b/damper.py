"""Generator B's damper: Spencer's modified Bouc-Wen model, integrated here from scratch.

    F  = c1·ẏ + k1·(p − x0)
    ẏ  = [α·z + c0·ṗ + k0·(p − y)] / (c0 + c1)
    ż  = −γ·|ṗ − ẏ|·z·|z|^(n−1) − β·(ṗ − ẏ)·|z|^n + A·(ṗ − ẏ)
    α, c0, c1 = a + b·w     (w: the coil's field, in amperes of steady current)

p is the piston's stroke. With a rigid mount it is the rig's stroke; with the compliant mount
of the free-play case it is a state, found from the force balance of a massless piston: the
mount's force k_c·dead(x − p, gap) equals the damper's force, which is affine in ṗ.

Integrator: the two-stage, L-stable SDIRK of order 2 (Alexander, γ = 1 − 1/√2) at a fixed step
(40 kHz by default), each stage solved by a simplified Newton iteration whose 3×3 Jacobian is
taken by forward differences once per step. Inputs (stroke, velocity, field) are linear between
fine-grid points. The temperature of the thermal-fade case is a fourth state, advanced by
explicit Euler (its time constant is minutes). Compiled with numba; the state (p, y, z, T)
carries from chunk to chunk, so one recording is one continuous integration.

The damper's parameters are Spencer et al. 1997's prototype converted to SI (cm → m) and
re-scaled for a coil driven in amperes with a stronger field dependence of the viscous terms,
and another Bouc-Wen loop shape (γ > β): forces of about ±0.3 kN at 0 A, 1 Hz and ±2.7 kN at
1 A, 4 Hz at ±10 mm.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from numba import njit

from benchmarks.generator_b import lti

FINE_RATE_HZ = 40_000.0

# parameter vector of the kernel
(AA, AB, C0A, C0B, C1A, C1B, K0, K1, X0, BETA, GAMMA, ABW, NBW,
 ASYM_C0, ASYM_ALPHA, ASYM_V,
 GAP, KC, EPS_C,
 FADE_C0, FADE_C1, FADE_ALPHA, T_REF, C_TH, R_TH, T_AMB, R_COIL, N_PARAMS) = range(28)

_G = 1.0 - 1.0 / math.sqrt(2.0)


@dataclass(frozen=True)
class SpencerB:
    """The damper of generator B, SI units, coil current in A."""

    alpha_a: float = 9.0e3        # N/m
    alpha_b: float = 1.2e5        # N/(m·A)
    c0a: float = 2.8e3            # N·s/m
    c0b: float = 5.2e3            # N·s/(m·A)
    c1a: float = 3.5e4            # N·s/m
    c1b: float = 5.0e4            # N·s/(m·A)
    k0: float = 3.0e3             # N/m
    k1: float = 600.0             # N/m
    x0: float = 0.05              # m
    beta: float = 2.5e6           # 1/m²
    gamma: float = 4.5e6          # 1/m²
    A: float = 250.0
    n: float = 2.0
    eta: float = 130.0            # coil: field follows the coil current, 1/s
    driver_tau_s: float = 1.2e-3  # current driver's closed-loop response to its command

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class InsideEffects:
    """The effect laws that act inside the integration (zero: neutral)."""

    asym_c0: float = 0.0          # c0 → c0·(1 − a·s(ṗ)): compression (ṗ > 0) weaker
    asym_alpha: float = 0.0       # α → α·(1 − a·s(ṗ))
    asym_v_m_s: float = 0.005     # s(v) = v / sqrt(v² + v_s²)
    gap_m: float = 0.0            # total dead band of the mount
    contact_N_m: float = 0.0      # mount stiffness beyond the gap; 0: rigid mount
    contact_eps_m: float = 2e-6   # rounding of the dead band's corners
    fade_c0_per_K: float = 0.0
    fade_c1_per_K: float = 0.0
    fade_alpha_per_K: float = 0.0
    heat_capacity_J_K: float = 0.0   # 0: no temperature state
    thermal_resistance_K_W: float = 1.0
    ambient_C: float = 25.0
    coil_ohm: float = 3.5


def kernel_params(d: SpencerB, e: InsideEffects | None = None) -> np.ndarray:
    e = e or InsideEffects()
    if e.contact_N_m > 0.0 and (e.asym_c0 or e.asym_alpha):
        raise ValueError("valve asymmetry and a compliant mount are not combined")
    P = np.zeros(N_PARAMS)
    P[[AA, AB, C0A, C0B, C1A, C1B, K0, K1, X0, BETA, GAMMA, ABW, NBW]] = (
        d.alpha_a, d.alpha_b, d.c0a, d.c0b, d.c1a, d.c1b, d.k0, d.k1, d.x0, d.beta, d.gamma,
        d.A, d.n)
    P[[ASYM_C0, ASYM_ALPHA, ASYM_V]] = e.asym_c0, e.asym_alpha, e.asym_v_m_s
    P[[GAP, KC, EPS_C]] = e.gap_m, e.contact_N_m, e.contact_eps_m
    P[[FADE_C0, FADE_C1, FADE_ALPHA, T_REF, C_TH, R_TH, T_AMB, R_COIL]] = (
        e.fade_c0_per_K, e.fade_c1_per_K, e.fade_alpha_per_K, e.ambient_C,
        e.heat_capacity_J_K, e.thermal_resistance_K_W, e.ambient_C, e.coil_ohm)
    return P


@njit(cache=True, nogil=True)
def _rates(P, s, x, v, w, T, out):
    """(ṗ, ẏ, ż) into out; returns the damper force."""
    dT = T - P[T_REF]
    f_a = max(0.2, 1.0 - P[FADE_ALPHA] * dT)
    f_c0 = max(0.2, 1.0 - P[FADE_C0] * dT)
    f_c1 = max(0.2, 1.0 - P[FADE_C1] * dT)
    alpha = (P[AA] + P[AB] * w) * f_a
    c0 = (P[C0A] + P[C0B] * w) * f_c0
    c1 = (P[C1A] + P[C1B] * w) * f_c1
    k0 = P[K0]
    k1 = P[K1]
    x0 = P[X0]
    y = s[1]
    z = s[2]
    if P[KC] > 0.0:
        p = s[0]
        d = x - p
        half = 0.5 * P[GAP]
        eps2 = P[EPS_C] * P[EPS_C]
        a1 = d - half
        a2 = -d - half
        fm = P[KC] * 0.5 * ((a1 + math.sqrt(a1 * a1 + eps2)) - (a2 + math.sqrt(a2 * a2 + eps2)))
        r = c1 / (c0 + c1)
        pd = (fm - r * (alpha * z + k0 * (p - y)) - k1 * (p - x0)) / (c0 * r)
    else:
        p = x
        pd = v
        if P[ASYM_C0] != 0.0 or P[ASYM_ALPHA] != 0.0:
            sg = v / math.sqrt(v * v + P[ASYM_V] * P[ASYM_V])
            c0 = c0 * (1.0 - P[ASYM_C0] * sg)
            alpha = alpha * (1.0 - P[ASYM_ALPHA] * sg)
    yd = (alpha * z + c0 * pd + k0 * (p - y)) / (c0 + c1)
    rel = pd - yd
    az = abs(z)
    n = P[NBW]
    if n == 2.0:
        zn = az * az
        znm1 = az
    else:
        zn = az ** n
        znm1 = az ** (n - 1.0)
    out[0] = pd
    out[1] = yd
    out[2] = -P[GAMMA] * abs(rel) * z * znm1 - P[BETA] * rel * zn + P[ABW] * rel
    return c1 * yd + k1 * (p - x0)


@njit(cache=True, nogil=True)
def _inverse3(M, out):
    a, b, c = M[0, 0], M[0, 1], M[0, 2]
    d, e, f = M[1, 0], M[1, 1], M[1, 2]
    g, h, i = M[2, 0], M[2, 1], M[2, 2]
    A_ = e * i - f * h
    B_ = -(d * i - f * g)
    C_ = d * h - e * g
    det = a * A_ + b * B_ + c * C_
    inv = 1.0 / det
    out[0, 0] = A_ * inv
    out[1, 0] = B_ * inv
    out[2, 0] = C_ * inv
    out[0, 1] = -(b * i - c * h) * inv
    out[1, 1] = (a * i - c * g) * inv
    out[2, 1] = -(a * h - b * g) * inv
    out[0, 2] = (b * f - c * e) * inv
    out[1, 2] = -(a * f - c * d) * inv
    out[2, 2] = (a * e - b * d) * inv


@njit(cache=True, nogil=True)
def _stage(P, base, S, x, v, w, T, hg, Minv, f, dS, compliant):
    """Solve S = base + hg·f(S) by simplified Newton (S holds the predictor on entry)."""
    for _ in range(12):
        _rates(P, S, x, v, w, T, f)
        r0 = S[0] - base[0] - hg * f[0]
        r1 = S[1] - base[1] - hg * f[1]
        r2 = S[2] - base[2] - hg * f[2]
        if not compliant:
            r0 = 0.0
        done = True
        for i in range(3):
            dS[i] = -(Minv[i, 0] * r0 + Minv[i, 1] * r1 + Minv[i, 2] * r2)
        for i in range(3):
            S[i] += dS[i]
            if abs(dS[i]) > 1e-13 + 1e-10 * abs(S[i]):
                done = False
        if done:
            break


@njit(cache=True, nogil=True)
def integrate(P, xs, vs, ws, icoil, state, h, out_idx, out_F, out_p, out_pd, out_z, out_T):
    """Integrate over fine points 0..m (m + 1 inputs), the state (p, y, z, T) given at point
    0 and returned at point m. Outputs at the local points `out_idx` (increasing, < m): the
    force, piston stroke and velocity, z and temperature there. Returns how many were written."""
    m = xs.shape[0] - 1
    compliant = P[KC] > 0.0
    heated = P[C_TH] > 0.0
    s = np.empty(3)
    s[0] = state[0]
    s[1] = state[1]
    s[2] = state[2]
    T = state[3]
    f = np.empty(3)
    f0 = np.empty(3)
    fp = np.empty(3)
    dS = np.empty(3)
    sp = np.empty(3)
    S = np.empty(3)
    base = np.empty(3)
    K1 = np.empty(3)
    J = np.empty((3, 3))
    Mm = np.empty((3, 3))
    Minv = np.empty((3, 3))
    hg = h * _G
    k = 0
    n_out = out_idx.shape[0]
    for j in range(m):
        if not compliant:
            s[0] = xs[j]
        if k < n_out and out_idx[k] == j:
            F = _rates(P, s, xs[j], vs[j], ws[j], T, f)
            out_F[k] = F
            out_p[k] = s[0]
            out_pd[k] = f[0]
            out_z[k] = s[2]
            out_T[k] = T
            k += 1
        x1 = xs[j] + _G * (xs[j + 1] - xs[j])
        v1 = vs[j] + _G * (vs[j + 1] - vs[j])
        w1 = ws[j] + _G * (ws[j + 1] - ws[j])
        _rates(P, s, x1, v1, w1, T, f0)
        for c in range(3):
            for i in range(3):
                sp[i] = s[i]
            dc = 1e-8 * max(abs(s[c]), 1e-3)
            sp[c] += dc
            _rates(P, sp, x1, v1, w1, T, fp)
            for i in range(3):
                J[i, c] = (fp[i] - f0[i]) / dc
        if not compliant:
            for i in range(3):
                J[0, i] = 0.0
                J[i, 0] = 0.0
        for i in range(3):
            for c in range(3):
                Mm[i, c] = (1.0 if i == c else 0.0) - hg * J[i, c]
        _inverse3(Mm, Minv)
        # stage 1 at t + γh
        for i in range(3):
            S[i] = s[i] + hg * f0[i]
        _stage(P, s, S, x1, v1, w1, T, hg, Minv, f, dS, compliant)
        for i in range(3):
            K1[i] = (S[i] - s[i]) / hg
            base[i] = s[i] + h * (1.0 - _G) * K1[i]
            S[i] = base[i] + hg * K1[i]
        # stage 2 at t + h (stiffly accurate: the stage is the new state)
        _stage(P, base, S, xs[j + 1], vs[j + 1], ws[j + 1], T, hg, Minv, f, dS, compliant)
        for i in range(3):
            s[i] = S[i]
        if not compliant:
            s[0] = xs[j + 1]
        if heated:
            F = _rates(P, s, xs[j + 1], vs[j + 1], ws[j + 1], T, f)
            power = F * f[0] + P[R_COIL] * icoil[j + 1] * icoil[j + 1]
            T += h * (power - (T - P[T_AMB]) / P[R_TH]) / P[C_TH]
    state[0] = s[0]
    state[1] = s[1]
    state[2] = s[2]
    state[3] = T
    return k


def rest_state(d: SpencerB, e: InsideEffects | None, x: float = 0.0) -> np.ndarray:
    """(p, y, z, T) of the damper at rest at stroke x: no force in the Spencer springs."""
    e = e or InsideEffects()
    return np.array([x, x, 0.0, e.ambient_C])


def coil_drive(d: SpencerB, h: float, eddy_omega: float = 0.0) -> lti.LinearSystem:
    """Command → driver current → coil field (→ eddy-lagged field): states (i, u[, w, ẇ])."""
    parts = [lti.first_order(d.driver_tau_s, h), lti.first_order(1.0 / d.eta, h)]
    if eddy_omega > 0.0:
        parts.append(lti.second_order(eddy_omega, 1.0, h))
    return lti.cascade(*parts)


class DamperRun:
    """One damper integration over a recording, fed chunk by chunk."""

    def __init__(self, damper: SpencerB, effects: InsideEffects | None, h: float):
        self.P = kernel_params(damper, effects)
        self.state = rest_state(damper, effects)
        self.h = h

    def advance(self, x, v, w, icoil, out_idx):
        """Run over one chunk (m + 1 points); outputs at the local points `out_idx`."""
        n = len(out_idx)
        out = {k: np.empty(n) for k in ("force_N", "piston_m", "piston_m_s", "z_m",
                                          "temperature_C")}
        idx = np.ascontiguousarray(out_idx, dtype=np.int64)
        got = integrate(self.P, np.ascontiguousarray(x, dtype=np.float64),
                        np.ascontiguousarray(v, dtype=np.float64),
                        np.ascontiguousarray(w, dtype=np.float64),
                        np.ascontiguousarray(icoil, dtype=np.float64), self.state, self.h, idx,
                        out["force_N"], out["piston_m"], out["piston_m_s"], out["z_m"],
                        out["temperature_C"])
        if got != n:
            raise RuntimeError(f"damper kernel wrote {got} of {n} outputs")
        if not np.all(np.isfinite(out["force_N"])):
            raise FloatingPointError("damper integration diverged")
        return out
