"""The one vocabulary of fitted numbers, shared by the fit (`fits.estimation.problem`) and the
diagnosis's refits (`fits.diagnosis.ranking`).

A `FreeParam` is one number the optimiser moves: its name (the model's flat name: `c0`,
`alpha_lo`, `free_play__gap_m`, `state__dy0`), SI bounds and unit, and the coordinate q the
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

__all__ = ["SEP", "FreeParam", "block_state_params", "positive", "to_lmfit", "values_of"]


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
        """The name a user reads: `free_play.gap_m`, `state.dy0`, `c0`."""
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


def block_state_params(block: int, x_scale_m: float) -> list[FreeParam]:
    """A block's initial state as the fit fits it (a block: a run of samples over which the
    damper's state carries): y(0) − y_rest in m (scaled by the stroke's half-amplitude) and
    z(0) in units of the saturated z_s at the block's first current; both start at rest (0).
    The diagnosis fits the same state with the k0 spring's force in place of y(0) − y_rest
    (`fits.diagnosis.ranking.spring_force_state_params`). A record that starts mid-stroke
    leaves y off by up to k0 times its offset, decaying over the slow mode's seconds."""
    return [FreeParam(f"state{SEP}dy{block}", -20.0 * x_scale_m, 20.0 * x_scale_m, False,
                      x_scale_m, "m"),
            FreeParam(f"state{SEP}z{block}", -1.2, 1.2, False, 1.0, "z_s")]


def to_lmfit(free: Sequence[FreeParam], values: Mapping[str, float]) -> lmfit.Parameters:
    """lmfit Parameters in the coordinates q, at `values` (SI, by name; clipped to the bounds)."""
    pars = lmfit.Parameters()
    for p in free:
        lo, hi = p.q_bounds
        pars.add(p.name, value=p.to_q(float(values[p.name])), min=lo, max=hi)
    return pars


def values_of(free: Sequence[FreeParam], pars) -> dict[str, float]:
    """SI values by name from lmfit Parameters (or a plain {name: q} mapping)."""
    out = {}
    for p in free:
        q = pars[p.name]
        out[p.name] = p.from_q(float(q.value if hasattr(q, "value") else q))
    return out
