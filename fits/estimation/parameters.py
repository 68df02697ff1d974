"""The one vocabulary of fitted numbers, shared by the fit (`fits.estimation.problem`) and the
diagnosis's refits (`fits.diagnosis.refit`).

A `FreeParam` is one number the optimiser moves: its name (the model's flat name: `c0`,
`alpha_lo`, `free_play__gap_m`, `state__z0`), SI bounds and unit, and the coordinate q the
optimiser sees: ln(value) for positive numbers spanning decades, value / scale otherwise, so
that one finite-difference step suits every parameter. lmfit Parameters are built from and
read back through it (`to_lmfit`, `values_of`), and a standard error in q becomes one in SI
(`stderr_si`).
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import lmfit

from fits.model import SEP
from fits.spencer.parameters import SpencerLevel, steady_z

__all__ = ["KNEE", "SEP", "YIELD", "Z_S", "FreeParam", "block_state_params", "knee_of",
           "positive", "q_value", "spencer_from_knee", "state_offset", "to_lmfit", "values_of"]


@dataclass(frozen=True)
class FreeParam:
    name: str
    lower: float                 # SI bounds
    upper: float
    log: bool                    # q = ln(value); else q = value / scale
    scale: float = 1.0
    unit: str = ""
    #: the coordinate's bounds when given exactly (a log parameter around its start: the
    #: optimiser's bounded transform is then the same to the last bit on every platform)
    q_range: tuple[float, float] | None = None

    @property
    def label(self) -> str:
        """The name a user reads: `free_play.gap_m`, `state.z0`, `c0`."""
        return self.name.replace(SEP, ".")

    @property
    def is_state(self) -> bool:
        """A block's initial state, not a property of the damper."""
        return self.name.startswith(f"state{SEP}")

    def to_q(self, value: float) -> float:
        """The coordinate of `value`, clipped to the bounds (a log parameter's value that is not
        positive and finite maps to q = 0, clipped)."""
        if self.log:
            lo, hi = self.q_bounds
            q = math.log(value) if math.isfinite(value) and value > 0 else 0.0
            return min(max(q, lo), hi)
        return min(max(value, self.lower), self.upper) / self.scale

    def from_q(self, q: float) -> float:
        return math.exp(min(q, 700.0)) if self.log else q * self.scale

    @property
    def q_bounds(self) -> tuple[float, float]:
        if self.q_range is not None:
            return self.q_range
        if self.log:
            return math.log(self.lower), math.log(self.upper)
        return self.lower / self.scale, self.upper / self.scale

    def stderr_si(self, value: float, stderr_q: float) -> float:
        """δ(e^q) ≈ e^q·δq for a log parameter, δq·scale for a linear one."""
        return value * stderr_q if self.log else stderr_q * self.scale


def positive(name: str, value: float, *, span: float = 14.0, lower: float | None = None,
             upper: float | None = None, unit: str = "") -> FreeParam:
    """A log parameter: q within ±span of ln(value) (a start that is not positive and finite
    centres on q = 0) unless bounds are given."""
    if lower is not None and upper is not None:
        return FreeParam(name, lower, upper, True, unit=unit)
    q = math.log(value) if math.isfinite(value) and value > 0 else 0.0
    return FreeParam(name, math.exp(q - span), math.exp(q + span), True, unit=unit,
                     q_range=(q - span, q + span))


#: the Bouc-Wen part's coordinates, shared by the fit and the diagnosis: the yield force α·z_s,
#: the saturated z_s (a yield displacement at A = 1) and the knee's shape β/γ. In α, β, γ the
#: poorly identified knee shape is a curved valley, where local fits stop wherever their budget
#: runs out; here it is one axis. A name may carry a suffix: `yield_N_L0` goes with `z_s_L0`,
#: `yield_N_a` (the law's intercept) with `z_s`.
YIELD, Z_S, KNEE = "yield_N", "z_s", "beta_over_gamma"


def knee_of(beta: float, gamma: float, A: float = 1.0, n: float = 2.0) -> tuple[float, float]:
    """(z_s, β/γ) of a Bouc-Wen part: z_s = (A/(β + γ))^(1/n)."""
    return (A / max(beta + gamma, 1e-300)) ** (1.0 / n), beta / max(gamma, 1e-300)


def spencer_from_knee(values: Mapping[str, float], fixed: Mapping[str, float] | None = None
                      ) -> dict[str, float]:
    """`values` with the knee coordinates replaced by α, β, γ: α = Y/z_s, β + γ = A/z_s^n,
    β/γ = r, with A and n (suffixed as z_s) from `fixed`, else 1 and 2."""
    fixed = fixed or {}
    out = {k: v for k, v in values.items() if not k.startswith((YIELD, Z_S, KNEE))}
    for key, z_s in values.items():
        if key.startswith(Z_S):
            end = key[len(Z_S):]
            total = fixed.get("A" + end, 1.0) / z_s ** fixed.get("n" + end, 2.0)
            r = values[KNEE + end]
            out["beta" + end], out["gamma" + end] = total * r / (1.0 + r), total / (1.0 + r)
    for key, y in values.items():
        if key.startswith(YIELD):
            end = key[len(YIELD):]
            out["alpha" + end] = y / values[Z_S + end if Z_S + end in values else Z_S]
    return out


def block_state_params(block: int, force_scale_N: float) -> list[FreeParam]:
    """A block's initial state, as the fit and the diagnosis both fit it (a block: a run of
    samples over which the damper's state carries): the force in Spencer's k0 spring,
    k0·(y(0) − y_rest), within ± the force range, and z(0) in units of the saturated z_s at
    the block's first current; both start at rest (0). `state_offset` turns them into the
    model's start. In force the state keeps its meaning while the optimiser moves k0: a base
    that misses an effect may bend k0 towards zero (the simulated rig with its fluid inertia
    missing: 4.7 kN/m to 20 N/m with y(0) 0.17 m off rest), and a refit that restores k0 from
    there would first have to undo a state held in metres (fluid inertia 10.3 N held out
    instead of 2.5 N)."""
    f = force_scale_N
    return [FreeParam(f"state{SEP}k0_force{block}", -f, f, False, 0.01 * f, "N"),
            FreeParam(f"state{SEP}z{block}", -1.2, 1.2, False, 1.0, "z_s")]


def state_offset(level: SpencerLevel, k0_force_N: float, z_fraction: float
                 ) -> tuple[float, float]:
    """A block state in `block_state_params`' units as the model's start at `level` (the
    block's first current): (y(0) − y_rest in m, z(0))."""
    return k0_force_N / max(level.k0, 1e-12), z_fraction * steady_z(level)


def to_lmfit(free: Sequence[FreeParam], values: Mapping[str, float]) -> lmfit.Parameters:
    """lmfit Parameters in the coordinates q, at `values` (SI, by name; clipped to the bounds)."""
    pars = lmfit.Parameters()
    for p in free:
        lo, hi = p.q_bounds
        pars.add(p.name, value=p.to_q(float(values[p.name])), min=lo, max=hi)
    return pars


def q_value(pars, name: str) -> float:
    """The coordinate q of `name` in lmfit Parameters (or a plain {name: q} mapping)."""
    q = pars[name]
    return float(q.value if hasattr(q, "value") else q)


def values_of(free: Sequence[FreeParam], pars) -> dict[str, float]:
    """SI values by name from lmfit Parameters (or a plain {name: q} mapping)."""
    return {p.name: p.from_q(q_value(pars, p.name)) for p in free}
