"""Friction at low speed: half the difference between the rebound and compression forces.

On each low-speed step (a `friction` test, else a `gas` test, else any untagged step whose
peak velocity is below `low_speed_m_s`; QC/T 545: 20 mm stroke, below 5 mm/s) the friction is
F_f = (F_up − F_down)/2 from the forces at peak velocity (the mid-stroke windows) of the
evaluated cycles, where the gas force, even in position, cancels. That is the lab's figure,
and it holds the viscous force at that speed too. With two or more distinct speeds, the
straight line through (speed, F_f) gives the friction at zero speed (`friction_zero_speed_N`,
the viscous share c·v taken out; `viscous_Ns_m` its slope).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fits.characterise.curves import Plain, Point

DISTINCT_SPEEDS = 0.05      # speeds further apart than this (relative) give the zero-speed line


@dataclass
class FrictionPoint(Plain):
    segment: int
    current_A: float
    speed_m_s: float
    friction_N: float
    amplitude_m: float


@dataclass
class Friction:
    points: list[FrictionPoint] = field(default_factory=list)
    friction_N: float = float("nan")             # at the lowest speed (the lab figure)
    friction_max_N: float = float("nan")         # the largest over the low-speed steps
    friction_zero_speed_N: float | None = None   # extrapolated to zero speed
    viscous_Ns_m: float | None = None
    speed_m_s: float = float("nan")              # the lowest speed

    def to_dict(self) -> dict:
        return {**self.__dict__, "points": [p.to_dict() for p in self.points]}


def friction_points(points: list[Point], low_speed_m_s: float) -> list[Point]:
    for tag in ("friction", "gas"):
        tagged = [p for p in points if p.test == tag]
        if tagged:
            return tagged
    return [p for p in points if not p.test and p.speed_m_s < low_speed_m_s]


def friction_of(points: list[Point], low_speed_m_s: float) -> Friction | None:
    chosen = friction_points(points, low_speed_m_s)
    by_seg: dict[int, dict[str, Point]] = {}
    for p in chosen:
        by_seg.setdefault(p.segment, {})["up" if p.velocity_m_s > 0 else "down"] = p
    out = Friction()
    for seg, pair in sorted(by_seg.items()):
        if len(pair) < 2:
            continue
        up, down = pair["up"], pair["down"]
        out.points.append(FrictionPoint(seg, up.current_A, 0.5 * (up.speed_m_s + down.speed_m_s),
                                        0.5 * (up.force_N - down.force_N), up.amplitude_m))
    if not out.points:
        return None
    speeds = np.array([p.speed_m_s for p in out.points])
    forces = np.array([p.friction_N for p in out.points])
    slowest = int(np.argmin(speeds))
    out.friction_N = float(forces[slowest])
    out.speed_m_s = float(speeds[slowest])
    out.friction_max_N = float(forces.max())
    if speeds.max() > speeds.min() * (1.0 + DISTINCT_SPEEDS):
        slope, intercept = np.polyfit(speeds, forces, 1)
        out.friction_zero_speed_N, out.viscous_Ns_m = float(intercept), float(slope)
    return out
