"""Results against temperature, where the session has a temperature channel.

Every characteristic point carries the mean temperature of its windows. Over a warm-up (or
any run whose temperature moves by at least `MIN_SPAN_K`), the force at peak velocity of each
evaluated cycle is fitted against that cycle's temperature, per current, stroke and direction,
steps of the same condition pooled: the slope in N/K and, relative to the fitted force at the
coolest temperature, the thermal fade in %/K (negative: the force falls as the damper warms).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fits.characterise.curves import Point, by_condition, levels, plain

MIN_SPAN_K = 1.0


@dataclass
class ThermalTrend:
    current_A: float
    frequency_Hz: float
    amplitude_m: float
    direction: str
    temperature_C: np.ndarray        # per cycle
    force_N: np.ndarray              # |F| at peak velocity per cycle
    slope_N_K: float
    fade_pct_per_K: float
    t_min_C: float
    t_max_C: float
    segments: list[int]

    def to_dict(self) -> dict:
        return plain(self, skip=("temperature_C", "force_N"))


def thermal_trends(points: list[Point], stroke_tol: float, tol_A: float) -> list[ThermalTrend]:
    with_t = [p for p in points if p.cycles.temperature_C is not None]
    chosen = [p for p in with_t if p.test == "thermal"] or with_t
    out = []
    for direction, ps in by_condition(chosen, stroke_tol):
        for lv in levels(ps, tol_A):
            same = [p for p in ps if abs(p.current_A - lv) <= tol_A]
            temp = np.concatenate([p.cycles.temperature_C for p in same])
            force = np.abs(np.concatenate([p.cycles.force_N for p in same]))
            if temp.size < 3 or np.ptp(temp) < MIN_SPAN_K:
                continue
            slope, intercept = np.polyfit(temp, force, 1)
            cool = intercept + slope * temp.min()
            out.append(ThermalTrend(lv, same[0].frequency_Hz, same[0].amplitude_m, direction,
                                    temp, force, float(slope),
                                    float(100.0 * slope / cool) if cool else float("nan"),
                                    float(temp.min()), float(temp.max()),
                                    sorted({p.segment for p in same})))
    return out
