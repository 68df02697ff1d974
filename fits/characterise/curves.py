"""Characteristic points: the force at peak velocity on each half-stroke of each step, and
the peak-force-against-peak-velocity curves they make, per current, rebound and compression
apart.

For every evaluated cycle (`cycles.evaluated`) and each half-stroke, the window's mean velocity
is the cycle's peak velocity and the window's mean force its force at peak velocity; the
step's point is the mean over its evaluated cycles. The point also keeps the largest force of
the half-stroke (`peak_force_N`: what a dynamometer's "max force" shows), the per-cycle values
(for the fluctuation δ and the temperature trend), the step's conditions and, where a
temperature channel exists, the mean temperature of its windows.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fits.characterise import cycles as cyc
from fits.characterise.data import Step
from fits.characterise.settings import Settings


@dataclass
class CycleValues:
    """Per evaluated cycle of one half-stroke: the window means."""

    time_s: np.ndarray
    velocity_m_s: np.ndarray
    force_N: np.ndarray
    peak_force_N: np.ndarray
    temperature_C: np.ndarray | None


@dataclass
class Point:
    segment: int
    label: str
    test: str
    current_A: float
    frequency_Hz: float            # from the cycles' periods
    amplitude_m: float             # half the cycles' mean stroke
    direction: str                 # "rebound" or "compression"
    velocity_m_s: float            # signed mean window velocity (the peak velocity)
    force_N: float                 # signed mean window force, as recorded
    peak_force_N: float            # signed force of largest magnitude on the half-stroke
    n_cycles: int
    cycles: CycleValues
    temperature_C: float | None = None
    force_net_N: float | None = None     # force_N less the gas force at the window (if any)
    approach: str = ""             # "up"/"down": the current came from below/above
    start_s: float = 0.0

    @property
    def speed_m_s(self) -> float:
        return abs(self.velocity_m_s)

    @property
    def net_N(self) -> float:
        return self.force_N if self.force_net_N is None else self.force_net_N

    def to_dict(self) -> dict:
        d = {k: getattr(self, k) for k in (
            "segment", "label", "test", "current_A", "frequency_Hz", "amplitude_m", "direction",
            "velocity_m_s", "force_N", "force_net_N", "peak_force_N", "n_cycles",
            "temperature_C", "approach", "start_s")}
        d["speed_m_s"] = self.speed_m_s
        return d


@dataclass
class StepCycles:
    """What the rule picked in one step: its cycles and the evaluated ones."""

    step: Step
    cycles: cyc.Cycles
    evaluated: range
    windows: list[tuple[cyc.Window, cyc.Window, float, float]] = field(default_factory=list)


def warmup_for(step: Step, settings: Settings, evaluation: dict) -> int:
    if settings.warmup_cycles is not None:
        return int(settings.warmup_cycles)
    if step.warmup_cycles is not None:
        return int(step.warmup_cycles)
    return int(evaluation.get("warmup_cycles", 0))


def max_cycles_for(settings: Settings, evaluation: dict) -> int | None:
    if settings.max_cycles is not None:
        return int(settings.max_cycles)
    m = evaluation.get("max_cycles")
    return None if m is None else int(m)


def window_fraction_for(settings: Settings, evaluation: dict, explicit: bool) -> float:
    """The settings' fraction when given explicitly, else the protocol's, else the default."""
    if explicit or "window_fraction" not in evaluation:
        return settings.window_fraction
    return float(evaluation["window_fraction"])


def pick_cycles(step: Step, settings: Settings, evaluation: dict,
                window_fraction: float) -> StepCycles:
    c = cyc.cut(step.time_s, step.displacement_m, step.frequency_Hz)
    ev = cyc.evaluated(c, warmup_for(step, settings, evaluation),
                       max_cycles_for(settings, evaluation))
    sc = StepCycles(step, c, ev)
    for k in ev:
        sc.windows.append(cyc.windows(step.displacement_m, step.velocity_m_s, c, k,
                                      window_fraction))
    return sc


def _half_peak(f: np.ndarray, v: np.ndarray, sl: slice, sign: int) -> float:
    moving = np.sign(v[sl]) == sign
    part = f[sl][moving]
    if part.size == 0:
        return float("nan")
    return float(part[int(np.argmax(np.abs(part)))])


def points_of(sc: StepCycles, settings: Settings) -> list[Point]:
    """The step's two characteristic points (fewer when a half-stroke has no window)."""
    s = sc.step
    if not sc.windows:
        return []
    t, v, f, temp = s.time_s, s.velocity_m_s, s.force_N, s.temperature_C
    periods = np.array([sc.cycles.period_s(k) for k in sc.evaluated])
    strokes = np.array([w[2] for w in sc.windows])
    out = []
    for which, sign in ((0, 1), (1, -1)):
        rows = [w[which].rows for w in sc.windows]
        ok = [k for k, r in enumerate(rows) if r.size]
        if not ok:
            continue
        per = CycleValues(
            time_s=np.array([t[rows[k]].mean() for k in ok]),
            velocity_m_s=np.array([v[rows[k]].mean() for k in ok]),
            force_N=np.array([f[rows[k]].mean() for k in ok]),
            peak_force_N=np.array([_half_peak(f, v, sc.cycles.rows(kk), sign)
                                   for kk in (sc.evaluated[k] for k in ok)]),
            temperature_C=None if temp is None else np.array([temp[rows[k]].mean()
                                                              for k in ok]))
        pf = per.peak_force_N[np.isfinite(per.peak_force_N)]
        out.append(Point(
            segment=s.segment, label=s.label, test=s.test, current_A=s.current_A,
            frequency_Hz=float(1.0 / periods.mean()), amplitude_m=float(0.5 * strokes.mean()),
            direction=settings.direction(sign), velocity_m_s=float(per.velocity_m_s.mean()),
            force_N=float(per.force_N.mean()),
            peak_force_N=float(pf[np.argmax(np.abs(pf))]) if pf.size else float("nan"),
            n_cycles=len(ok), cycles=per,
            temperature_C=None if per.temperature_C is None else float(per.temperature_C.mean()),
            start_s=float(t[0])))
    return out


def same_condition(a: Point, b: Point, tol: float) -> bool:
    """Same stroke and frequency within `tol` (relative)."""
    return (abs(a.amplitude_m / b.amplitude_m - 1.0) <= tol
            and abs(a.frequency_Hz / b.frequency_Hz - 1.0) <= tol)


def levels(points: list[Point], tol: float) -> list[float]:
    """Distinct current levels (merged within tol), ascending."""
    out: list[float] = []
    for c in sorted(p.current_A for p in points):
        if not out or c - out[-1] > tol:
            out.append(c)
    return out


@dataclass
class Curve:
    """Peak force against peak velocity at one current, one direction (ascending speed)."""

    current_A: float
    direction: str
    speed_m_s: np.ndarray
    velocity_m_s: np.ndarray
    force_N: np.ndarray            # as recorded (signed)
    force_net_N: np.ndarray        # gas subtracted (= force_N without a gas curve)
    peak_force_N: np.ndarray
    segments: list[int]

    def to_dict(self) -> dict:
        return {"current_A": self.current_A, "direction": self.direction,
                "speed_m_s": self.speed_m_s.tolist(), "velocity_m_s": self.velocity_m_s.tolist(),
                "force_N": self.force_N.tolist(), "force_net_N": self.force_net_N.tolist(),
                "peak_force_N": self.peak_force_N.tolist(), "segments": list(self.segments)}


def curves(points: list[Point], tol_A: float, tests=("", "characteristic")) -> list[Curve]:
    """The F–v curves of the characteristic steps: per current level and direction. Points of
    steps run at the same peak velocity (several strokes) stay separate points on the curve."""
    chosen = [p for p in points if p.test in tests]
    lv = levels(chosen, tol_A)
    out = []
    for level in lv:
        for direction in ("rebound", "compression"):
            ps = sorted((p for p in chosen if p.direction == direction
                         and abs(p.current_A - level) <= tol_A), key=lambda p: p.speed_m_s)
            if not ps:
                continue
            out.append(Curve(level, direction, np.array([p.speed_m_s for p in ps]),
                             np.array([p.velocity_m_s for p in ps]),
                             np.array([p.force_N for p in ps]),
                             np.array([p.net_N for p in ps]),
                             np.array([p.peak_force_N for p in ps]), [p.segment for p in ps]))
    return out
