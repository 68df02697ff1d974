"""Loop-quality checks: empty stroke (free play, aeration) and the waveform fluctuation δ.

**Empty stroke** s_e. After each reversal a healthy damper's force swings over to the new
stroke's side at once. Take the loop's centre level F0 = (F_r + F_c)/2 and half swing
A = (F_r − F_c)/2 from the two forces at peak velocity of the cycle; s_e is the displacement
travelled from the reversal until the force has passed F0 ∓ b·A towards the new stroke's
side (b = `empty_stroke_band`, 0.1 by default). For a linear damper F = c·v on a sine that
is X·(1 − √(1 − b²)) = 0.5 % of X; free play of a gap g or an air pocket adds about g: the
piston does not move, so the force does not change, until the gap is taken up. Reported per
reversal end (top, bottom) as the mean and the largest over the evaluated cycles, in metres and
as a fraction of the stroke, and flagged above `empty_stroke_max` of the stroke (2 % unless a
spec sets the limit; QC/T 491 leaves the allowed empty stroke to the parties).

**Waveform fluctuation** δ (%). The workbench's definition, per characteristic point: the
spread of the force at peak velocity over the evaluated cycles relative to its mean,
δ = (max_k F_k − min_k F_k) / |mean_k F_k| × 100, for rebound and compression apart; a step's
δ is the larger of the two. A steady, repeatable loop has δ near its noise; a damper that
foams, heats or leaks drifts from cycle to cycle. QC/T 491-2018 limits a "fluctuation rate δ"
of the indicator curve to 5 % by its formula (1), which was not available to check this
definition against.

**Fullness** E / (stroke × (F_r − F_c)): the share of its bounding rectangle the loop fills
(π/4 for an ellipse, near 1 for a yield-stress damper); an empty stroke lowers it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fits.characterise.curves import Point, StepCycles
from fits.characterise.cycles import first_passage
from fits.characterise.settings import Settings


@dataclass
class Quality:
    segment: int
    label: str
    current_A: float
    empty_stroke_top_m: float        # mean over cycles, after the top reversal
    empty_stroke_bottom_m: float
    empty_stroke_max_m: float        # the largest single value, either end
    stroke_m: float
    fluctuation_pct: float           # δ: the larger of rebound and compression
    fluctuation_rebound_pct: float
    fluctuation_compression_pct: float
    fullness: float
    empty_stroke_flag: bool
    fluctuation_flag: bool

    @property
    def empty_stroke_fraction(self) -> float:
        return self.empty_stroke_max_m / self.stroke_m if self.stroke_m > 0 else float("nan")

    def to_dict(self) -> dict:
        return {**self.__dict__, "empty_stroke_fraction": self.empty_stroke_fraction}


def fluctuation_pct(force_per_cycle_N: np.ndarray) -> float:
    """δ = (max − min) / |mean| × 100 of the per-cycle forces at peak velocity."""
    f = np.asarray(force_per_cycle_N, dtype=float)
    f = f[np.isfinite(f)]
    if f.size < 2 or f.mean() == 0:
        return float("nan")
    return float((f.max() - f.min()) / abs(f.mean()) * 100.0)


def _travel(x: np.ndarray, f: np.ndarray, start: int, stop: int, level: float,
            downward: bool) -> float:
    """Displacement from row `start` until f first passes `level` (below it when moving
    down, above it when moving up), interpolated between samples; nan if it never does."""
    seg = f[start:stop]
    reached = first_passage(x[start:stop], seg, level, seg < level if downward else seg > level)
    return float(abs(reached - x[start]))


def empty_stroke(sc: StepCycles, band: float) -> tuple[np.ndarray, np.ndarray]:
    """Per evaluated cycle: the empty stroke after the top and after the bottom reversal (m).
    The force must pass its level by mid-stroke of the new half-stroke (the next window's
    centre); a cycle whose force never does counts as nan."""
    s = sc.step
    x, f = s.displacement_m, s.force_N
    tops, bottoms = [], []
    for (up, down, _stroke, _mid), k in zip(sc.windows, sc.evaluated):
        if not (up.size and down.size):
            continue
        f_up, f_down = float(f[up].mean()), float(f[down].mean())
        centre, swing = 0.5 * (f_up + f_down), 0.5 * (f_up - f_down)
        if swing == 0:
            continue
        # the top reversal lies between the up and the down window, the bottom between the
        # down window and the next up window (or, when the cycle starts on the down stroke,
        # the up window follows the bottom within the cycle)
        mid_up, mid_down = int(up[len(up) // 2]), int(down[len(down) // 2])
        period = max(2, sc.cycles.rows(k).stop - sc.cycles.rows(k).start)
        top_first = mid_up < mid_down
        first, second = (mid_up, mid_down) if top_first else (mid_down, mid_up)
        for start, stop, top in ((first, second + 1, top_first),
                                 (second, min(len(x), second + period // 2 + 1), not top_first)):
            i = start + int((np.argmax if top else np.argmin)(x[start:stop]))
            if top:
                tops.append(_travel(x, f, i, stop, centre - band * swing, downward=swing > 0))
            else:
                bottoms.append(_travel(x, f, i, stop, centre + band * swing, downward=swing < 0))
    return np.array(tops), np.array(bottoms)


def quality_of(sc: StepCycles, points: list[Point], settings: Settings,
               fullness: float) -> Quality:
    """The loop quality of a step with evaluated cycles."""
    tops, bottoms = empty_stroke(sc, settings.empty_stroke_band)
    stroke = float(np.mean([w[2] for w in sc.windows]))
    flucts = {p.direction: fluctuation_pct(p.cycles.force_N) for p in points}
    reb, comp = flucts.get("rebound", float("nan")), flucts.get("compression", float("nan"))
    both = [d for d in (reb, comp) if np.isfinite(d)]
    delta = max(both) if both else float("nan")
    allv = np.concatenate((tops, bottoms))
    allv = allv[np.isfinite(allv)]
    worst = float(allv.max()) if allv.size else float("nan")
    top, bottom = (float(np.nanmean(e)) if np.isfinite(e).any() else float("nan")
                   for e in (tops, bottoms))
    return Quality(sc.step.segment, sc.step.label, sc.step.current_A, top, bottom,
                   worst, stroke, delta, reb, comp, fullness,
                   bool(np.isfinite(worst) and worst > settings.empty_stroke_max * stroke),
                   bool(np.isfinite(delta) and delta > settings.fluctuation_max_pct))


def fullness(energy_J: float, stroke_m: float, f_up_N: float, f_down_N: float) -> float:
    span = stroke_m * (f_up_N - f_down_N)
    return float(energy_J / span) if span else float("nan")
