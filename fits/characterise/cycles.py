"""Cycle cutting and the evaluation window.

The stroke's period T comes from the displacement's upward crossings of its mid-range (a
crossing counts only once the stroke has left a band of ±25 % of the half-range about the
middle, so noise never makes one): the slope of the crossing times against their count. The
step's cycles are then the whole periods from its first sample, [t0 + k·T, t0 + (k+1)·T), so
a step that records N cycles has N (the last partial one is dropped), whatever the phase it
starts at; the energy of a loop does not depend on where in the period it is cut.

Each cycle has one rebound and one compression half-stroke; its *window* on each is the run of
samples within ±`window_fraction` of the cycle's stroke (max − min of the displacement in the
cycle) around the cycle's mid-position, on that half-stroke's crossing of mid-stroke. That is
where a sine's velocity peaks, and where labs read the damping force.

`evaluated` applies the rule: skip the warm-up cycles, then keep at most the last `max_cycles`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

HYSTERESIS = 0.25


@dataclass(frozen=True)
class Cycles:
    starts: np.ndarray       # first row of each cycle; len K + 1 (the last is one past the end)
    times_s: np.ndarray      # the cycles' start times t0 + k·T; len K + 1
    up_rows: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    down_rows: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    # (rows just after the upward and the downward crossings of mid-stroke)

    @property
    def count(self) -> int:
        return max(0, len(self.starts) - 1)

    def rows(self, k: int) -> slice:
        return slice(int(self.starts[k]), int(self.starts[k + 1]))

    def period_s(self, k: int) -> float:
        return float(self.times_s[k + 1] - self.times_s[k])


def crossings(time_s: np.ndarray, displacement_m: np.ndarray):
    """(upward crossing times, rows just after them, rows just after downward crossings) of
    the displacement, with the hysteresis band."""
    t = np.asarray(time_s, dtype=float)
    x = np.asarray(displacement_m, dtype=float)
    none = (np.zeros(0), np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64))
    if len(x) < 8:
        return none
    p1, p99 = np.percentile(x, [1.0, 99.0])
    centre, half = 0.5 * (p1 + p99), 0.5 * (p99 - p1)
    if not half > 0:
        return none
    h = HYSTERESIS * half
    state = (x > centre + h).astype(np.int8) - (x < centre - h).astype(np.int8)
    runs = np.concatenate(([0], np.flatnonzero(np.diff(state) != 0) + 1))
    run_state = state[runs]
    outside = run_state != 0
    runs, run_state = runs[outside], run_state[outside]
    out = []
    for new, old, test in ((1, -1, (x[:-1] <= centre) & (x[1:] > centre)),
                           (-1, 1, (x[:-1] >= centre) & (x[1:] < centre))):
        entering = runs[1:][(run_state[1:] == new) & (run_state[:-1] == old)]
        passes = np.flatnonzero(test)
        pick = np.searchsorted(passes, entering) - 1
        out.append(passes[pick[pick >= 0]])
    j_up, j_down = out
    frac = (centre - x[j_up]) / (x[j_up + 1] - x[j_up])
    return t[j_up] + frac * (t[j_up + 1] - t[j_up]), j_up + 1, j_down + 1


def first_passage(t: np.ndarray, y: np.ndarray, level: float, passed: np.ndarray) -> float:
    """Where (in t) y first passes `level`, `passed` marking the samples past it; linear
    between samples, nan if it never does."""
    if not passed.any():
        return float("nan")
    j = int(np.argmax(passed))
    if j == 0:
        return float(t[0])
    w = (level - y[j - 1]) / (y[j] - y[j - 1]) if y[j] != y[j - 1] else 1.0
    return float(t[j - 1] + w * (t[j] - t[j - 1]))


def cut(time_s: np.ndarray, displacement_m: np.ndarray,
        frequency_Hz: float | None = None) -> Cycles:
    """The record's whole periods from its first sample (see the module docstring).
    `frequency_Hz` is used when fewer than two crossings give the period."""
    t = np.asarray(time_s, dtype=float)
    times, up, down = crossings(t, displacement_m)
    if len(times) >= 2:
        period = float(np.polyfit(np.arange(len(times)), times, 1)[0])
    else:
        period = 1.0 / float(frequency_Hz) if frequency_Hz else math.nan
    k = 0
    if period > 0 and len(t) >= 2:
        dt = float(np.median(np.diff(t)))
        k = int(math.floor((t[-1] - t[0] + 1.5 * dt) / period))  # a cycle may lack half a sample
    if k < 1:
        return Cycles(np.zeros(0, dtype=np.int64), np.zeros(0))
    bounds = t[0] + period * np.arange(k + 1)
    starts = np.searchsorted(t, bounds - 0.5 * dt).astype(np.int64)
    starts[-1] = min(starts[-1], len(t))
    return Cycles(starts, bounds, up.astype(np.int64), down.astype(np.int64))


def evaluated(cycles: Cycles, warmup_cycles: int = 0, max_cycles: int | None = None) -> range:
    """Indices of the cycles the rule evaluates (may be empty)."""
    first = min(int(warmup_cycles), cycles.count)
    if max_cycles is not None:
        first = max(first, cycles.count - int(max_cycles))
    return range(first, cycles.count)


def _run_around(inside: np.ndarray, i: int, reach: int) -> np.ndarray:
    """Rows of the run of True in `inside` that holds row i (searched within ±reach)."""
    n = len(inside)
    if not 0 <= i < n or not inside[i]:
        return np.zeros(0, dtype=np.int64)
    a, b = max(0, i - reach), min(n, i + reach + 1)
    local = inside[a:b]
    j = i - a
    off = np.flatnonzero(~local[:j])
    left = off[-1] + 1 if off.size else 0
    on = np.flatnonzero(~local[j:])
    right = j + on[0] if on.size else len(local)
    return np.arange(a + left, a + right, dtype=np.int64)


def _crossing_in(rows: np.ndarray, sl: slice) -> int:
    """The crossing row inside the cycle (the one nearest its middle), else -1."""
    inside = rows[(rows >= sl.start) & (rows < sl.stop)]
    if inside.size == 0:
        return -1
    return int(inside[np.argmin(np.abs(inside - 0.5 * (sl.start + sl.stop)))])


def windows(displacement_m: np.ndarray, velocity_m_s: np.ndarray, cycles: Cycles, k: int,
            window_fraction: float) -> tuple[np.ndarray, np.ndarray, float, float]:
    """(up window, down window, stroke, mid-position) of cycle k, each window the rows of the
    samples within ±fraction·stroke of the cycle's mid-position around its upward and its
    downward crossing of mid-stroke, moving that way (searched in the whole record, so a window
    cut by the cycle's edge stays whole; one cut by the record's edge is no window)."""
    sl = cycles.rows(k)
    x, v = displacement_m, velocity_m_s
    lo, hi = float(np.min(x[sl])), float(np.max(x[sl]))
    stroke, mid = hi - lo, 0.5 * (hi + lo)
    reach = max(8, sl.stop - sl.start)
    a, b = max(0, sl.start - reach), min(len(x), sl.stop + reach)
    band = np.abs(x[a:b] - mid) <= window_fraction * stroke
    out = []
    for rows, moving in ((cycles.up_rows, v[a:b] > 0), (cycles.down_rows, v[a:b] < 0)):
        i = _crossing_in(rows, sl)
        if i < 0:
            out.append(np.zeros(0, dtype=np.int64))
            continue
        if i > 0 and abs(x[i - 1] - mid) < abs(x[i] - mid):
            i -= 1
        run = _run_around(band & moving, i - a, reach) + a
        if run.size and (run[0] == 0 or run[-1] == len(x) - 1):
            run = run[:0]           # cut by the record's edge: not a whole window
        out.append(run)
    return out[0], out[1], stroke, mid
