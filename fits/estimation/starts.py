"""Data-driven starting values for a Spencer fit of one constant-current level.

The Spencer force–velocity loop has two slopes: a steep pre-yield one near the velocity reversals
(≈ c1, the series damper that rolls the force off at low speed) and a shallow post-yield one
(≈ c0·c1/(c0+c1)); the gap between the two post-yield branches at v = 0 is twice the yield force
Fy ≈ α·z_s·c1/(c0+c1), with z_s = (A/(β+γ))^(1/n) the saturated Bouc-Wen state. The force–
displacement regression gives the stiffness k1 and the offset. What the loop does not fix well is
the yield displacement δ (how quickly z saturates after a reversal) and the split of β and γ, so
`candidate_starts` spreads those over a small grid for the multi-start stage.

The Bouc-Wen scale redundancy (z → s·z, α → α/s, A → s·A, β,γ → β,γ/s^(n−1)) leaves the force
unchanged, so A is held at `A_FIXED` and only α, β, γ are fitted.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: A is not identifiable on its own (scale redundancy); fixing it makes z a length in metres.
A_FIXED = 1.0
N_FIXED = 2.0


@dataclass(frozen=True)
class LoopFeatures:
    """What a force–velocity loop says about the damper, in SI units."""

    offset_N: float          # force at x = 0, v = 0 of the regression
    stiffness_N_m: float     # slope of force on displacement
    c_post_Ns_m: float       # post-yield slope of force on velocity
    c_pre_Ns_m: float        # pre-yield slope near reversals
    yield_N: float           # half the gap between the post-yield branches at v = 0
    amplitude_m: float       # half the stroke
    v_peak_m_s: float        # robust peak |velocity|


def loop_features(x: np.ndarray, v: np.ndarray, force: np.ndarray) -> LoopFeatures:
    x, v, f = (np.asarray(a, float) for a in (x, v, force))
    ok = np.isfinite(x) & np.isfinite(v) & np.isfinite(f)
    x, v, f = x[ok], v[ok], f[ok]
    amp = max(0.5 * float(np.percentile(x, 99.5) - np.percentile(x, 0.5)), 1e-6)
    vpk = max(float(np.percentile(np.abs(v), 99)), 1e-6)
    ptp = max(float(np.ptp(f)), 1e-6)
    x_mid = 0.5 * float(np.percentile(x, 99.5) + np.percentile(x, 0.5))
    # Post-yield regression: F ≈ f0 + k·(x − x_mid) + c·v + Fy·sign(v) away from reversals.
    fast = np.abs(v) > 0.35 * vpk
    if fast.sum() < 8:
        fast = np.abs(v) > np.median(np.abs(v))
    design = np.column_stack([np.ones(fast.sum()), x[fast] - x_mid, v[fast], np.sign(v[fast])])
    try:
        coef, *_ = np.linalg.lstsq(design, f[fast], rcond=None)
        f0, k, c_post, fy = (float(c) for c in coef)
    except np.linalg.LinAlgError:
        f0, k, c_post, fy = float(np.median(f)), 0.0, 0.1 * ptp / vpk, 0.25 * ptp
    c_post = max(c_post, 0.01 * ptp / vpk)
    fy = max(fy, 0.02 * ptp)
    k = max(k, 1e-4 * ptp / amp)
    # Pre-yield slope: where the force crosses between the branches near v = 0.
    rest = f - f0 - k * (x - x_mid) - c_post * v
    slow = (np.abs(rest) < 0.6 * fy) & (np.abs(v) < 0.35 * vpk)
    c_pre = 0.0
    if slow.sum() > 8:
        vv = v[slow]
        c_pre = float(np.sum(vv * rest[slow]) / max(np.sum(vv * vv), 1e-30))
    c_pre = max(c_pre, 3.0 * c_post)
    return LoopFeatures(offset_N=f0 - k * x_mid, stiffness_N_m=k, c_post_Ns_m=c_post,
                        c_pre_Ns_m=c_pre, yield_N=fy, amplitude_m=amp, v_peak_m_s=vpk)


def spencer_from_features(feat: LoopFeatures, *, yield_fraction: float = 0.05,
                          beta_share: float = 0.6, tau_periods: float = 1.0,
                          period_s: float | None = None) -> dict[str, float]:
    """One Spencer start (SI dict) from loop features.

    `yield_fraction` sets the yield displacement δ = z_s/A as a fraction of the amplitude,
    `beta_share` the split β/(β+γ), `tau_periods` the y relaxation time (c0+c1)/k0 in periods.
    """
    c1 = feat.c_pre_Ns_m
    c_post = feat.c_post_Ns_m
    c0 = c_post * c1 / (c1 - c_post) if c1 > 1.2 * c_post else 1.2 * c_post
    delta = max(yield_fraction * feat.amplitude_m, 1e-7)
    z_s = A_FIXED * delta
    bg = A_FIXED / z_s ** N_FIXED
    alpha = feat.yield_N * (c0 + c1) / (c1 * z_s)
    if period_s is None:
        period_s = 2 * np.pi * feat.amplitude_m / feat.v_peak_m_s
    k0 = (c0 + c1) / max(tau_periods * period_s, 1e-6)
    k1 = feat.stiffness_N_m
    return {"alpha": alpha, "c0": c0, "c1": c1, "k0": k0, "k1": k1,
            "x0": -feat.offset_N / k1, "beta": beta_share * bg, "gamma": (1 - beta_share) * bg,
            "A": A_FIXED, "n": N_FIXED}


def candidate_starts(feat: LoopFeatures, period_s: float | None = None) -> list[dict[str, float]]:
    """A small grid of starts over what the loop leaves open (δ, β/γ split, y relaxation).

    Measured on the real files: the yield displacement δ decides which local optimum a fit
    reaches (a too-small δ can win the one-simulation ranking yet end 0.8 points of NRMSE worse),
    so each start carries `_group` = its δ and the engine fits the best start of every group.
    """
    starts = []
    for group, yf in enumerate((0.02, 0.06, 0.15)):
        for share in (0.5, 0.85):
            for tau in (0.3, 3.0):
                s = spencer_from_features(feat, yield_fraction=yf, beta_share=share,
                                          tau_periods=tau, period_s=period_s)
                s["_group"] = group
                starts.append(s)
    return starts
