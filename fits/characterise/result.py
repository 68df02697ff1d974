"""The characterisation's result: plain data, `to_dict()` for JSON, `summary_row()` for batches."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from fits.characterise.curves import Curve, Point
from fits.characterise.friction import Friction
from fits.characterise.gas import GasCurve
from fits.characterise.loops import Loop
from fits.characterise.mr import DynamicRange, Hysteresis, StepResponse
from fits.characterise.quality import Quality
from fits.characterise.settings import Settings
from fits.characterise.thermal import ThermalTrend


@dataclass
class CharacterisationResult:
    session_id: str
    source: str                          # the session's folder (or "")
    settings: Settings
    points: list[Point] = field(default_factory=list)
    curves: list[Curve] = field(default_factory=list)
    loops: list[Loop] = field(default_factory=list)
    quality: list[Quality] = field(default_factory=list)
    gas: GasCurve | None = None
    friction: Friction | None = None
    dynamic_range: list[DynamicRange] = field(default_factory=list)
    steps: list[StepResponse] = field(default_factory=list)
    hysteresis: list[Hysteresis] = field(default_factory=list)
    thermal: list[ThermalTrend] = field(default_factory=list)
    has_temperature: bool = False
    spec: Any = None                     # spec.SpecReport when a spec was given
    notes: list[str] = field(default_factory=list)

    @property
    def gas_subtracted(self) -> bool:
        return self.gas is not None and self.settings.subtract_gas

    def to_dict(self) -> dict[str, Any]:
        return {
            "session_id": self.session_id, "source": self.source,
            "settings": self.settings.to_dict(), "gas_subtracted": self.gas_subtracted,
            "has_temperature": self.has_temperature,
            "points": [p.to_dict() for p in self.points],
            "curves": [c.to_dict() for c in self.curves],
            "loops": [lp.to_dict() for lp in self.loops],
            "quality": [q.to_dict() for q in self.quality],
            "gas": None if self.gas is None else self.gas.to_dict(),
            "friction": None if self.friction is None else self.friction.to_dict(),
            "dynamic_range": [d.to_dict() for d in self.dynamic_range],
            "step_response": [s.to_dict() for s in self.steps],
            "hysteresis": [h.to_dict() for h in self.hysteresis],
            "thermal": [t.to_dict() for t in self.thermal],
            "spec": None if self.spec is None else self.spec.to_dict(),
            "notes": list(self.notes),
            "summary": self.summary_row(),
        }

    def summary_row(self) -> dict[str, Any]:
        """One flat row of the key figures (numbers, text or None), for batch tables."""
        def top(values, pick=max):
            return pick(values) if values else None

        row: dict[str, Any] = {"session_id": self.session_id, "source": self.source,
                               "n_points": len(self.points), "n_steps": len(self.loops)}
        for c in self.curves:
            if len(c.speed_m_s):
                row[f"{c.direction}_force_N@{c.current_A:g}A_{c.speed_m_s[-1]:.3g}m_s"] = \
                    float(c.force_net_N[-1])
        if self.loops:
            row["energy_max_J"] = max(lp.energy_J for lp in self.loops)
            row["c_eq_max_Ns_m"] = max(lp.c_eq_Ns_m for lp in self.loops)
        row["fluctuation_max_pct"] = top([q.fluctuation_pct for q in self.quality
                                          if math.isfinite(q.fluctuation_pct)])
        row["empty_stroke_max_m"] = top([q.empty_stroke_max_m for q in self.quality
                                         if math.isfinite(q.empty_stroke_max_m)])
        row["gas_force_N"] = self.gas.gas_force_mid_N if self.gas else None
        row["gas_stiffness_N_m"] = self.gas.stiffness_N_m if self.gas else None
        f = self.friction
        row["friction_N"] = f.friction_N if f else None
        row["friction_zero_speed_N"] = f.friction_zero_speed_N if f else None
        ranges = [d.ratio for d in self.dynamic_range]
        row["dynamic_range_min"], row["dynamic_range_max"] = top(ranges, min), top(ranges)
        ts = [s.response_time_s for s in self.steps
              if s.reliable and math.isfinite(s.response_time_s)]
        row["response_time_max_s"] = top(ts)
        row["response_time_median_s"] = sorted(ts)[len(ts) // 2] if ts else None
        row["overshoot_max_pct"] = top([s.overshoot_pct for s in self.steps
                                        if s.reliable and math.isfinite(s.overshoot_pct)])
        row["hysteresis_max_pct"] = top([abs(h.share_of_range_pct) for h in self.hysteresis
                                         if math.isfinite(h.share_of_range_pct)])
        fades = [t.fade_pct_per_K for t in self.thermal if math.isfinite(t.fade_pct_per_K)]
        row["thermal_fade_pct_per_K"] = (sum(fades) / len(fades)) if fades else None
        temps = [p.temperature_C for p in self.points if p.temperature_C is not None]
        row["temperature_min_C"], row["temperature_max_C"] = top(temps, min), top(temps)
        if self.spec is not None:
            row.update(spec=self.spec.name, verdict=self.spec.verdict,
                       spec_failed=sum(r.verdict == "FAIL" for r in self.spec.rows))
        return {k: None if isinstance(v, float) and math.isnan(v) else v for k, v in row.items()}
