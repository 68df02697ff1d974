"""Gas force, measured quasi-statically and subtracted (the raw force is always kept).

At a low stroke speed the damping and friction forces change sign with the velocity while the
gas force depends on position only, so at each position the mean of the compression-stroke and
rebound-stroke forces is the gas force there, and half their difference is the friction (plus
what is left of the viscous force). The evaluated cycles of the low-speed steps (a `gas` test,
else a `friction` test, else any step below `low_speed_m_s`) are binned by position
(`gas_bins` equal bins over the central 90 % of the stroke), each stroke's force averaged per
bin.

Signs. `mean_force_N` is the recorded force's mean (the workbench's sign: tension positive by
default); `gas_force_N` = that with the sign turned so that a gas pushing the rod out is
positive (what labs quote): gas_force = −mean_force when compression is negative velocity.
Subtraction takes the mean-force curve, interpolated in position (continued linearly with
the fitted stiffness beyond the measured positions), from the recorded force.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fits.characterise.curves import StepCycles

STROKE_SHARE = 0.90


@dataclass
class GasCurve:
    position_m: np.ndarray        # bin centres
    mean_force_N: np.ndarray      # (F_up + F_down)/2: the gas force in the recorded sign
    half_difference_N: np.ndarray  # (F_up − F_down)/2: friction (and viscous) along the stroke
    mid_position_m: float
    mean_force_mid_N: float       # at mid-stroke
    stiffness_N_m: float          # slope of the mean force against position (least squares)
    push_out_sign: int            # +1 or −1: gas_force = push_out_sign × mean force
    segments: list[int]
    speed_m_s: float              # the fastest peak velocity among the steps used

    @property
    def gas_force_mid_N(self) -> float:
        """The gas force at mid-stroke, positive pushing the rod out."""
        return self.push_out_sign * self.mean_force_mid_N

    @property
    def gas_force_N(self) -> np.ndarray:
        return self.push_out_sign * self.mean_force_N

    def mean_force_at(self, position_m) -> np.ndarray:
        """The mean-force curve at any position (linear beyond the ends, with the fitted
        stiffness)."""
        p = np.asarray(position_m, dtype=float)
        out = np.interp(p, self.position_m, self.mean_force_N)
        lo, hi = self.position_m[0], self.position_m[-1]
        out = np.where(p < lo, self.mean_force_N[0] + self.stiffness_N_m * (p - lo), out)
        return np.where(p > hi, self.mean_force_N[-1] + self.stiffness_N_m * (p - hi), out)

    def to_dict(self) -> dict:
        return {"position_m": self.position_m.tolist(), "mean_force_N": self.mean_force_N.tolist(),
                "gas_force_N": self.gas_force_N.tolist(),
                "half_difference_N": self.half_difference_N.tolist(),
                "mid_position_m": self.mid_position_m, "gas_force_mid_N": self.gas_force_mid_N,
                "mean_force_mid_N": self.mean_force_mid_N, "stiffness_N_m": self.stiffness_N_m,
                "segments": list(self.segments), "speed_m_s": self.speed_m_s}


def gas_steps(picked: list[StepCycles], low_speed_m_s: float) -> list[StepCycles]:
    """The steps the gas force is measured on: `gas` tests, else `friction` tests, else any
    untagged step slower than `low_speed_m_s`."""
    with_cycles = [sc for sc in picked if len(sc.evaluated)]
    for tag in ("gas", "friction"):
        tagged = [sc for sc in with_cycles if sc.step.test == tag]
        if tagged:
            return tagged
    return [sc for sc in with_cycles if not sc.step.test and _speed(sc) < low_speed_m_s]


def _speed(sc: StepCycles) -> float:
    v, rows = sc.step.velocity_m_s, sc.window_rows(0)
    return float(np.abs(v[rows]).mean()) if rows.size else float(np.max(np.abs(v)))


def gas_curve(steps: list[StepCycles], bins: int, push_out_sign: int) -> GasCurve | None:
    """The binned gas force of the given low-speed steps (None when they cover no bin on
    both strokes)."""
    if not steps:
        return None
    x, f, v = (np.concatenate([getattr(sc.step, name)[sc.evaluated_rows] for sc in steps])
               for name in ("displacement_m", "force_N", "velocity_m_s"))
    lo, hi = np.percentile(x, [0.5, 99.5])
    mid, half = 0.5 * (lo + hi), 0.5 * STROKE_SHARE * (hi - lo)
    edges = np.linspace(mid - half, mid + half, bins + 1)
    which = np.digitize(x, edges) - 1

    def means(moving):          # per bin: the mean force of its samples moving that way (≥ 2)
        return np.array([f[m].mean() if (m := (which == k) & moving).sum() >= 2 else np.nan
                         for k in range(bins)])

    up, down = means(v > 0), means(v < 0)
    ok = np.isfinite(up) & np.isfinite(down)
    if ok.sum() < 2:
        return None
    centres = 0.5 * (edges[1:] + edges[:-1])[ok]
    mean = 0.5 * (up[ok] + down[ok])
    slope, intercept = np.polyfit(centres - mid, mean, 1)
    return GasCurve(centres, mean, 0.5 * (up[ok] - down[ok]), float(mid),
                    float(np.interp(mid, centres, mean)), float(slope), int(push_out_sign),
                    [sc.step.segment for sc in steps], max(_speed(sc) for sc in steps))
