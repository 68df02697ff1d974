"""MR figures: the dynamic range against velocity, the current-step response and the
up-current against down-current hysteresis.

**Dynamic range** D = |F(I_max)| / |F(I_min)| at each stroke condition and direction, from the
characteristic points (gas force subtracted when measured): how far the field moves the force.
Where a current was measured more than once, the points reached with the current stepping up
are taken (the remanence of a down-sweep is the hysteresis's business), averaged.

**Step response.** Where the coil current steps between two consecutive steps of the same
stroke, recorded without a break (a `current_step` protocol), the force after the step is
compared, at the same phase of the stroke, with the steady forces of the two levels: with T
the stroke's period (from the displacement's crossings over both steps),

    F_old(t) = F(t − m·T)  (a whole number of periods back, in the steady cycle before the step)
    F_new(t) = F(t + n·T)  (forward, in the last full cycle of the new level)
    p(t)     = (F(t) − F_old(t)) / (F_new(t) − F_old(t))

so p goes from 0 to 1 whatever the velocity does. Near the reversals F_new − F_old is small
and the force turns over within a few samples, so p is not defined there: samples where the
swing is below 30 % of its largest value, or the speed below 30 % of its peak, are left out
(an estimate that had to wait across such a gap says so in `note`). A response is `reliable`
only when the speed stayed above half its peak from t10 to t90: a step timed shortly before a
reversal is not (its force changes for two reasons at once), and says so; the
`lab-current-step` protocol times its steps at mid-stroke, at peak velocity. Times: t10 of the
current is where the measured current has made 10 % of its step (interpolated between
samples); t90 of the force the first time p reaches 0.9 and stays there for the next two
defined samples (interpolated). The response time is t90(force) − t10(current); the overshoot
is the largest p − 1 over the quarter period after t90, in %.

**Hysteresis.** At the same stroke, the force at a current reached from below (the current
stepped up to it) and from above (stepped down), per direction: the difference
|F_down| − |F_up| and its share of the force range |F(I_max)| − |F(I_min)| at that stroke.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from fits.characterise import cycles as cyc
from fits.characterise.curves import Plain, Point, by_condition, plain, same_condition
from fits.characterise.data import record_channels
from sessions import schema

VALID_SWING = 0.30
VALID_SPEED = 0.30
RELIABLE_SPEED = 0.50
STAY_SAMPLES = 2


# --------------------------------------------------------------------------- dynamic range
@dataclass
class DynamicRange(Plain):
    frequency_Hz: float
    amplitude_m: float
    speed_m_s: float
    direction: str
    current_low_A: float
    current_high_A: float
    force_low_N: float
    force_high_N: float
    ratio: float


def dynamic_range(points: list[Point], stroke_tol: float, level_tol_A: float
                  ) -> list[DynamicRange]:
    out = []
    chosen = [p for p in points if p.test in ("", "characteristic")]
    for direction, ps in by_condition(chosen, stroke_tol):
        i_lo, i_hi = min(p.current_A for p in ps), max(p.current_A for p in ps)
        if i_hi - i_lo <= level_tol_A:          # (one point, or one current)
            continue
        lo, hi = (_level_force(ps, i, level_tol_A) for i in (i_lo, i_hi))
        if lo[0] == 0:
            continue
        out.append(DynamicRange(float(np.mean([p.frequency_Hz for p in ps])),
                                float(np.mean([p.amplitude_m for p in ps])),
                                0.5 * (lo[1] + hi[1]), direction, i_lo, i_hi, lo[0], hi[0],
                                abs(hi[0]) / abs(lo[0])))
    return sorted(out, key=lambda d: (d.direction, d.speed_m_s))


def _level_force(points: list[Point], current_A: float, tol_A: float) -> tuple[float, float]:
    """(mean net force, mean speed) of the points at a current, up-approached ones first."""
    at = [p for p in points if abs(p.current_A - current_A) <= tol_A]
    ups = [p for p in at if p.approach != "down"] or at
    return float(np.mean([p.net_N for p in ups])), float(np.mean([p.speed_m_s for p in ups]))


# --------------------------------------------------------------------------- step response
@dataclass
class StepResponse:
    segment_from: int
    segment_to: int
    current_from_A: float         # the steps' levels (the fraction uses the measured medians)
    current_to_A: float
    frequency_Hz: float
    amplitude_m: float
    t10_current_s: float
    t10_force_s: float
    t90_force_s: float
    response_time_s: float        # t90 force − t10 current
    rise_time_s: float            # t90 force − t10 force
    overshoot_pct: float
    note: str
    reliable: bool
    time_ms: np.ndarray           # from t10 of the current, for plots
    fraction: np.ndarray          # p(t), NaN where not defined
    current_fraction: np.ndarray

    @property
    def direction(self) -> str:
        return "up" if self.current_to_A > self.current_from_A else "down"

    def to_dict(self) -> dict:
        return {**plain(self, skip=("time_ms", "fraction", "current_fraction")),
                "direction": self.direction}


def _first_lasting(t, p, valid, level) -> tuple[float, bool]:
    """(first time p reaches `level` and stays for STAY_SAMPLES more defined samples,
    whether defined samples were missing before it)."""
    idx = np.flatnonzero(valid)
    pv = p[idx]
    above = pv >= level
    for j in np.flatnonzero(above):
        if above[j:j + 1 + STAY_SAMPLES].all() and j + STAY_SAMPLES < len(idx):
            i = idx[j]
            gap = bool(np.any(~valid[:i]))
            if j > 0 and idx[j - 1] == i - 1 and pv[j] != pv[j - 1]:
                w = (level - pv[j - 1]) / (pv[j] - pv[j - 1])
                return float(t[i - 1] + w * (t[i] - t[i - 1])), gap
            return float(t[i]), gap
    return float("nan"), False


def _response(t, x, v, f, cur, a0, b0, b1, i_from, i_to, f_hz, amp, seg_a, seg_b, labels
              ) -> StepResponse | None:
    """The response to the step at row b0 (segments [a0, b0) and [b0, b1); a0 is the first
    steady row of the old level, after its settle)."""
    # the period from the crossings of the steady stroke around the step only (the old
    # level's settle may hold a change of frequency)
    lo_p = max(a0, int(np.searchsorted(t, t[b0] - 2.0 / f_hz)))
    times, _, _ = cyc.crossings(t[lo_p:b1], x[lo_p:b1])
    if len(times) < 3:
        return None
    period = float(np.polyfit(np.arange(len(times)), times, 1)[0])
    if not abs(period * f_hz - 1.0) < 0.05:
        return None
    step = i_to - i_from
    # t10 of the measured current, searched from half a period before the boundary
    lo = max(a0, int(np.searchsorted(t, t[b0] - 0.5 * period)))
    hi = min(b1, int(np.searchsorted(t, t[b0] + period)))
    near, i10 = cur[lo:hi], i_from + 0.1 * step
    t10 = cyc.first_passage(t[lo:hi], near, i10, near >= i10 if step > 0 else near <= i10)
    if not math.isfinite(t10):
        return None
    after = t[b1 - 1] - t10
    if t10 - t[a0] < 1.1 * period or after < 1.6 * period:
        return None
    span = min(after - 1.1 * period, 2.0 * period)
    rows = np.flatnonzero((t >= t10) & (t <= t10 + span))
    tt = t[rows]
    m = np.ceil((tt - t10) / period + 0.05)
    n = np.floor((t[b1 - 1] - 0.02 * period - tt) / period)
    f_old = np.interp(tt - m * period, t, f)
    f_new = np.interp(tt + n * period, t, f)
    swing = f_new - f_old
    speed = np.abs(v[rows])
    peak = float(np.percentile(speed, 99.0))
    valid = (np.abs(swing) >= VALID_SWING * np.max(np.abs(swing))) & (speed >= VALID_SPEED * peak)
    p = np.where(valid, (f[rows] - f_old) / np.where(swing == 0, 1.0, swing), np.nan)
    t90, gap = _first_lasting(tt, p, valid, 0.9)
    t10f, _ = _first_lasting(tt, p, valid, 0.1)
    note, over = "", float("nan")
    reliable = math.isfinite(t90)
    if reliable:
        during = (tt >= t10) & (tt <= t90)
        if during.any() and float(speed[during].min()) < RELIABLE_SPEED * peak:
            reliable = False
            note = (f"not reliable: the stroke neared a reversal before t90 (x = "
                    f"{1e3 * float(np.interp(t10, t, x)):.1f} mm at the step); time current "
                    "steps at mid-stroke")
        after90 = valid & (tt >= t90) & (tt <= t90 + 0.25 * period)
        if after90.any():
            over = max(0.0, float(np.nanmax(p[after90]) - 1.0) * 100.0)
    if gap and not note:
        note = ("the force's swing was too small to measure at the step (near a reversal); "
                "t90 may be late by up to the gap")
    cf = (cur[rows] - i_from) / step
    return StepResponse(seg_a, seg_b, labels[0], labels[1], f_hz, amp, t10, t10f, t90, t90 - t10,
                        t90 - t10f, over, note, reliable, (tt - t10) * 1e3, p, cf)


def _separate_records(meta_a: dict, meta_b: dict) -> bool:
    """Two segments imported from different files (or with a run-in flagged between them) are
    not one unbroken record, whatever their time stamps say."""
    if meta_a.get("file") != meta_b.get("file"):
        return True
    return any(tr.get("kind") == "run_in" for tr in meta_b.get("transients") or [])


def step_responses(samples: pd.DataFrame, points: list[Point], stroke_tol: float,
                   step_min_A: float, segments_meta: list[dict] | None = None
                   ) -> list[StepResponse]:
    """Every current step between consecutive, unbroken steps of the same stroke."""
    meta = {int(s.get("segment", k)): s for k, s in enumerate(segments_meta or [])}
    t, x, v, f, cur = record_channels(samples)
    seg = samples[schema.SEGMENT].to_numpy()
    if len(t) < 4:
        return []
    dt = float(np.median(np.diff(t)))
    change = np.flatnonzero(np.diff(seg) != 0) + 1
    starts = np.concatenate(([0], change))
    stops = np.concatenate((change, [len(seg)]))
    by_seg = {p.segment: p for p in reversed(points)}      # each segment's first point
    out = []
    for j in range(1, len(starts)):
        a0, b0, b1 = int(starts[j - 1]), int(starts[j]), int(stops[j])
        pa, pb = by_seg.get(int(seg[a0])), by_seg.get(int(seg[b0]))
        if pa is None or pb is None or not same_condition(pa, pb, stroke_tol):
            continue
        a0 = max(a0, int(np.searchsorted(t, pa.start_s)))     # after the old level's settle
        if t[b0] - t[b0 - 1] > 1.5 * dt or _separate_records(meta.get(int(seg[a0]), {}),
                                                             meta.get(int(seg[b0]), {})):
            continue                          # a break in the record
        i_from = float(np.median(cur[max(a0, b0 - int(round(1.0 / (pa.frequency_Hz * dt)))):b0]))
        i_to = float(np.median(cur[max(b0, b1 - int(round(1.0 / (pb.frequency_Hz * dt)))):b1]))
        if abs(i_to - i_from) < step_min_A:
            continue
        r = _response(t, x, v, f, cur, a0, b0, b1, i_from, i_to,
                      0.5 * (pa.frequency_Hz + pb.frequency_Hz),
                      0.5 * (pa.amplitude_m + pb.amplitude_m), int(seg[a0]), int(seg[b0]),
                      (pa.current_A, pb.current_A))
        if r is not None:
            out.append(r)
    return out


# ------------------------------------------------------------------------------ hysteresis
@dataclass
class Hysteresis(Plain):
    frequency_Hz: float
    amplitude_m: float
    direction: str
    current_A: float
    force_up_N: float              # reached with the current stepping up to it
    force_down_N: float            # ... stepping down to it
    difference_N: float            # |F_down| − |F_up|
    share_of_range_pct: float


def mark_approach(points: list[Point], tol_A: float) -> None:
    """Set each point's `approach`: "up" when its step's current is above the previous step's
    (or the first), "down" when below; steps at the previous current keep the earlier mark."""
    prev, mark, marks = None, "up", {}
    for _t, segment, current in sorted({(p.start_s, p.segment, p.current_A) for p in points}):
        if prev is not None and current > prev + tol_A:
            mark = "up"
        elif prev is not None and current < prev - tol_A:
            mark = "down"
        marks[segment] = mark
        prev = current
    for p in points:
        p.approach = marks.get(p.segment, "")


def hysteresis(points: list[Point], stroke_tol: float, tol_A: float, *,
               continuous: bool = True) -> list[Hysteresis]:
    """Up- against down-current forces of the `hysteresis` steps; in a `continuous` record
    (acquired, not files imported side by side, whose order says nothing of the coil's
    history) of untagged and characteristic steps too."""
    tests = ("hysteresis", "", "characteristic") if continuous else ("hysteresis",)
    chosen = [p for p in points if p.test in tests]
    out = []
    for direction, ps in by_condition(chosen, stroke_tol):
        lo = min(ps, key=lambda p: p.current_A)
        hi = max(ps, key=lambda p: p.current_A)
        span = abs(hi.net_N) - abs(lo.net_N)
        done = []
        for p in ps:
            if p.approach != "up" or any(abs(p.current_A - c) <= tol_A for c in done):
                continue
            at = [q for q in ps if abs(q.current_A - p.current_A) <= tol_A]
            downs = [abs(q.net_N) for q in at if q.approach == "down"]
            if not downs:
                continue
            fu = float(np.mean([abs(q.net_N) for q in at if q.approach == "up"]))
            fd = float(np.mean(downs))
            done.append(p.current_A)
            out.append(Hysteresis(p.frequency_Hz, p.amplitude_m, direction, p.current_A,
                                  fu, fd, fd - fu,
                                  100.0 * (fd - fu) / span if span else float("nan")))
    return sorted(out, key=lambda h: (h.direction, h.current_A))
