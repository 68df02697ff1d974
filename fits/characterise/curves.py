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

from dataclasses import dataclass

import numpy as np

from fits.characterise import cycles as cyc
from fits.characterise.data import Step
from fits.characterise.settings import Settings


def plain(result, skip=()) -> dict:
    """A result's fields as plain data (arrays as lists), in field order, less `skip`."""
    return {k: v.tolist() if isinstance(v, np.ndarray) else v
            for k, v in result.__dict__.items() if k not in skip}


class Plain:
    """A result whose `to_dict` is its fields (`plain`)."""

    to_dict = plain


@dataclass
class CycleValues:
    """Per evaluated cycle of one half-stroke: the window means (for the fluctuation δ and the
    temperature trend)."""

    force_N: np.ndarray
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
        return {k: getattr(self, k) for k in (
            "segment", "label", "test", "current_A", "frequency_Hz", "amplitude_m", "direction",
            "velocity_m_s", "force_N", "force_net_N", "peak_force_N", "n_cycles",
            "temperature_C", "approach", "start_s", "speed_m_s")}


@dataclass
class StepCycles:
    """What the rule picked in one step: its cycles and the evaluated ones."""

    step: Step
    cycles: cyc.Cycles
    evaluated: range
    windows: list[tuple[np.ndarray, np.ndarray, float, float]]     # cycles.windows of each

    @property
    def evaluated_rows(self) -> slice:
        """The rows from the first evaluated cycle to the end of the last."""
        return slice(self.cycles.rows(self.evaluated[0]).start,
                     self.cycles.rows(self.evaluated[-1]).stop)

    def window_rows(self, which: int) -> np.ndarray:
        """The rows of every up (`which` 0) or down (1) window, in cycle order."""
        return np.concatenate([w[which] for w in self.windows] + [np.zeros(0, dtype=np.int64)])


def warmup_for(step: Step, settings: Settings, evaluation: dict) -> int:
    if settings.warmup_cycles is not None:
        return int(settings.warmup_cycles)
    if step.warmup_cycles is not None:
        return int(step.warmup_cycles)
    return int(evaluation.get("warmup_cycles", 0))


def pick_cycles(step: Step, settings: Settings, evaluation: dict,
                window_fraction: float) -> StepCycles:
    c = cyc.cut(step.time_s, step.displacement_m, step.frequency_Hz)
    ev = cyc.evaluated(c, warmup_for(step, settings, evaluation),
                       settings.max_cycles if settings.max_cycles is not None
                       else evaluation.get("max_cycles"))
    return StepCycles(step, c, ev, [cyc.windows(step.displacement_m, step.velocity_m_s, c, k,
                                                window_fraction) for k in ev])


def _largest(values: np.ndarray) -> float:
    """The value of the largest magnitude, signed (nan when there is none)."""
    return float(values[int(np.argmax(np.abs(values)))]) if values.size else float("nan")


def points_of(sc: StepCycles, settings: Settings) -> list[Point]:
    """The two characteristic points of a step with evaluated cycles (fewer when a
    half-stroke has no window)."""
    s = sc.step
    v, f, temp = s.velocity_m_s, s.force_N, s.temperature_C
    periods = np.array([sc.cycles.period_s(k) for k in sc.evaluated])
    strokes = np.array([w[2] for w in sc.windows])
    out = []
    for which, sign in ((0, 1), (1, -1)):
        ok = [k for k, w in enumerate(sc.windows) if w[which].size]
        if not ok:
            continue
        rows = [sc.windows[k][which] for k in ok]
        peaks = np.array([_largest(f[c][np.sign(v[c]) == sign])
                          for c in (sc.cycles.rows(sc.evaluated[k]) for k in ok)])
        per = CycleValues(np.array([f[r].mean() for r in rows]),
                          None if temp is None else np.array([temp[r].mean() for r in rows]))
        out.append(Point(
            segment=s.segment, label=s.label, test=s.test, current_A=s.current_A,
            frequency_Hz=float(1.0 / periods.mean()), amplitude_m=float(0.5 * strokes.mean()),
            direction=settings.direction(sign),
            velocity_m_s=float(np.mean([v[r].mean() for r in rows])),
            force_N=float(per.force_N.mean()), peak_force_N=_largest(peaks[np.isfinite(peaks)]),
            n_cycles=len(ok), cycles=per,
            temperature_C=None if per.temperature_C is None else float(per.temperature_C.mean()),
            start_s=float(s.time_s[0])))
    return out


def same_condition(a: Point, b: Point, tol: float) -> bool:
    """Same stroke and frequency within `tol` (relative)."""
    return (abs(a.amplitude_m / b.amplitude_m - 1.0) <= tol
            and abs(a.frequency_Hz / b.frequency_Hz - 1.0) <= tol)


def by_condition(points: list[Point], tol: float):
    """(direction, points) of each stroke condition and direction that has points: a point
    joins the first condition (in order of stroke and frequency) whose first point it matches
    (`same_condition`); rebound before compression."""
    groups: list[list[Point]] = []
    for p in sorted(points, key=lambda q: (q.amplitude_m, q.frequency_Hz)):
        for g in groups:
            if same_condition(g[0], p, tol):
                g.append(p)
                break
        else:
            groups.append([p])
    for g in groups:
        for direction in ("rebound", "compression"):
            ps = [p for p in g if p.direction == direction]
            if ps:
                yield direction, ps


def levels(points: list[Point], tol: float) -> list[float]:
    """Distinct current levels (merged within tol), ascending."""
    out: list[float] = []
    for c in sorted(p.current_A for p in points):
        if not out or c - out[-1] > tol:
            out.append(c)
    return out


@dataclass
class Curve(Plain):
    """Peak force against peak velocity at one current, one direction (ascending speed)."""

    current_A: float
    direction: str
    speed_m_s: np.ndarray
    velocity_m_s: np.ndarray
    force_N: np.ndarray            # as recorded (signed)
    force_net_N: np.ndarray        # gas subtracted (= force_N without a gas curve)
    peak_force_N: np.ndarray
    segments: list[int]


def curves(points: list[Point], tol_A: float) -> list[Curve]:
    """The F–v curves of the characteristic steps: per current level and direction. Points of
    steps run at the same peak velocity (several strokes) stay separate points on the curve."""
    chosen = [p for p in points if p.test in ("", "characteristic")]
    out = []
    for level in levels(chosen, tol_A):
        for direction in ("rebound", "compression"):
            ps = sorted((p for p in chosen if p.direction == direction
                         and abs(p.current_A - level) <= tol_A), key=lambda p: p.speed_m_s)
            if not ps:
                continue
            columns = ("speed_m_s", "velocity_m_s", "force_N", "net_N", "peak_force_N")
            out.append(Curve(level, direction, *(np.array([getattr(p, k) for p in ps])
                                                 for k in columns), [p.segment for p in ps]))
    return out
