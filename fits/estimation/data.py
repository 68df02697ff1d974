"""A session's sample table prepared for estimation: the one set of rules the fits and the
diagnosis share.

- *Model input*: the commanded current when it was recorded, else the recorded coil current
  (`input_current_column`).
- *Blocks*: runs of samples over which the damper's internal state carries. Consecutive segments
  of a run form one block; a break in the record starts a new one: a gap in time (more than
  GAP_SAMPLES intervals), a jump in displacement the velocity does not explain, or the start of
  another recording (separately imported files, `recording_of_rows`).
- *Unscored samples* (simulated, never scored): settle intervals and flagged transients
  (`sessions.store.unscored_intervals`), and the STEP_GUARD_S before a segment change inside a
  block, where zero-phase filters smear the change back (`unscored_mask`).
- *Held out*: in every segment its last fraction of whole stroke cycles; when segments are short
  steps that follow on inside one recording, every k-th whole segment instead, so the held-out
  data holds step transients too (`held_out_mask`).

A *level* is the set of segments at one constant current.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np
import pandas as pd

from sessions import schema
from sessions.signals import quiet_near_zero, smoothed_in_blocks

#: the longest smoothing of the velocity near zero (`conditioned`)
REVERSAL_WINDOW_S = 0.05
#: the held-out share of every segment's whole cycles (or of its segments), for the fits and
#: the diagnosis alike
HOLDOUT_FRACTION = 0.25


@dataclass
class Record:
    t: np.ndarray
    x: np.ndarray
    v: np.ndarray
    f: np.ndarray
    i: np.ndarray            # the model's current input per sample, A (input_current_column)
    seg: np.ndarray
    rows: np.ndarray | None = None     # row positions in the sample table this came from
    recording: np.ndarray | None = None   # per sample, its recording (None: one recording)

    @property
    def n(self) -> int:
        return len(self.t)

    def take(self, idx: np.ndarray) -> Record:
        return Record(*(None if a is None else a[idx]
                        for a in (getattr(self, f.name) for f in fields(self))))


@dataclass
class LevelData:
    current_A: float
    segments: list[int]
    index: np.ndarray                                   # sample indices into the record


#: a time step longer than this many typical intervals breaks the record (a few dropped
#: samples do not: the state carries over them; rounded time stamps jitter well below it)
GAP_SAMPLES = 5.0
#: samples just before a segment change inside a block are not scored: the stroke (or the
#: current) changes there, and the derived channels (velocity, acceleration, the smoothed
#: stroke) come from zero-phase filters that smear the change back into the old segment
#: (generator B: 85 N of residual 5 ms before a 1 → 4 Hz change; our own filters span ±15 ms)
STEP_GUARD_S = 0.025
#: segments shorter than this (median) that follow on inside one recording are current steps:
#: whole ones are held out
SHORT_SEGMENT_S = 1.5
#: flagged transients that are scored when they start inside a block (after a current step
#: within one recording, not at its start from rest): a field or current lag shows only there
STEP_TRANSIENTS = ("current_step", "run_in")


def record_from_samples(samples: pd.DataFrame, metadata: dict | None = None) -> Record:
    """Arrays from a schema table; non-finite rows are dropped (never reach the model). An
    imported session's segments carry the recording (file) they come from."""
    rec = _record_of(samples)
    if metadata and metadata.get("source") == "import":
        rec.recording = recording_of_rows(rec.seg, metadata)
    return conditioned(rec)


def recording_of_rows(seg: np.ndarray, metadata: dict | None) -> np.ndarray:
    """Per row, the number of the recording (imported file) it comes from: segments split
    from one file follow on from each other, so the damper's state carries across them.
    Without that metadata every segment is its own recording."""
    source = {s["segment"]: s.get("source_path") or s.get("file")
              for s in (metadata or {}).get("segments") or [] if isinstance(s.get("segment"), int)}
    ids = np.unique(seg)
    numbers, number, previous = [], -1, None
    for k in ids:                  # a new recording wherever the next segment's file differs
        key = source.get(int(k)) or ("segment", int(k))
        number += key != previous
        numbers.append(number)
        previous = key
    return np.asarray(numbers)[np.searchsorted(ids, seg)]


def input_current_column(samples: pd.DataFrame) -> str:
    """The column that drives the model: the command when recorded, else the coil current. The
    command is free of the monitor's noise, which a noisy input would pass into the force (and
    a lag effect would win by filtering it: a false "current lag" on a clean rig session); the
    lags from command to field are the model's to fit (η, a current lag)."""
    return schema.COMMAND if schema.COMMAND in samples.columns else schema.CURRENT


def _record_of(samples: pd.DataFrame) -> Record:
    missing = [c for c in schema.REQUIRED_COLUMNS if c not in samples.columns]
    if missing:
        raise ValueError(f"sample table lacks column(s) {', '.join(missing)}")
    cols = [schema.TIME, schema.DISPLACEMENT, schema.VELOCITY, schema.FORCE,
            input_current_column(samples)]
    columns = [samples[c].to_numpy(dtype=float) for c in cols]
    seg = samples[schema.SEGMENT].to_numpy()
    rows = np.arange(len(samples))
    if _finite_and_increasing(columns):
        # Every session the store validated: nothing to drop or sort, so the columns are used
        # as they are (no table-sized copies, no sort of a long record).
        if len(rows) < 20:
            raise ValueError("fewer than 20 finite samples to fit")
        return Record(*(np.ascontiguousarray(c) for c in columns),
                      np.asarray(seg, dtype=np.int64), rows)
    data = np.column_stack(columns)
    del columns
    ok = np.all(np.isfinite(data), axis=1)
    data, seg, rows = data[ok], seg[ok], rows[ok]
    if len(data) < 20:
        raise ValueError("fewer than 20 finite samples to fit")
    order = np.argsort(data[:, 0], kind="stable")
    data, seg, rows = data[order], seg[order], rows[order]
    keep = np.concatenate([[True], np.diff(data[:, 0]) > 0])
    data, seg, rows = data[keep], seg[keep], rows[keep]
    return Record(*(np.ascontiguousarray(data[:, k]) for k in range(5)),
                  np.asarray(seg, dtype=np.int64), rows)


def _finite_and_increasing(columns: list[np.ndarray], chunk: int = 1 << 20) -> bool:
    """True when every value is finite and the first column (time) strictly increases."""
    n, t = len(columns[0]), columns[0]
    finite = all(np.isfinite(c[a:a + chunk]).all() for a in range(0, n, chunk) for c in columns)
    return finite and all(bool(np.all(np.diff(t[a:a + chunk + 1]) > 0))
                          for a in range(0, n - 1, chunk))


def conditioned(rec: Record) -> Record:
    """The record with its displacement through a zero-lag smoothing filter
    (`signals.smoothed`), block by block: raw LVDT noise would make contact decisions (free
    play) flicker at every reversal; the filter passes the stroke itself unchanged. The
    velocity has its noise taken out near zero (`signals.quiet_near_zero`, over at most a
    quarter of the block's shortest cycle): on generator B's seal friction the samples within
    1 mm/s of a reversal, 1 % of the held-out ones, held 44 % of its squared error."""
    blocks = blocks_of(rec, np.arange(rec.n))
    rec.x = np.ascontiguousarray(smoothed_in_blocks(rec.t, rec.x, blocks))
    v = rec.v.copy()
    for lo, hi in blocks:
        if hi - lo > 50:
            quarter = shortest_cycle(rec.t[lo:hi], v[lo:hi], min_cycles=2) / 4.0
            v[lo:hi] = quiet_near_zero(rec.t[lo:hi], v[lo:hi], min(REVERSAL_WINDOW_S, quarter))
    rec.v = np.ascontiguousarray(v)
    return rec


def unscored_mask(rec: Record, metadata: dict | None, *, score_step_transients: bool = False,
                  blocks: list[tuple[int, int]] | None = None) -> np.ndarray:
    """True for samples that are simulated but never scored: settle intervals and flagged
    transients (`sessions.store.unscored_intervals`), and the STEP_GUARD_S before each segment
    change inside a block. `score_step_transients`: score the flagged STEP_TRANSIENTS that
    start inside a block (a model that carries its state and its field lag across a current
    step; not a per-level fit, whose levels have no lag). `blocks`: the record's own
    (`blocks_of` over all its samples), when the caller has them already."""
    from sessions.store import interval_mask, unscored_intervals
    if blocks is None:
        blocks = blocks_of(rec, np.arange(rec.n))
    scored = _inside_a_block(rec.t, blocks) if score_step_transients else None
    out = interval_mask(rec.t, unscored_intervals(metadata, scored))
    for lo, hi in blocks:
        for k in lo + 1 + np.flatnonzero(np.diff(rec.seg[lo:hi]) != 0):
            out[lo + np.searchsorted(rec.t[lo:k], rec.t[k] - STEP_GUARD_S):k] = True
    return out


def _inside_a_block(t: np.ndarray, blocks):
    """A predicate: is this flagged transient a step transient that starts inside a block?"""
    starts = np.array([t[lo] for lo, _ in blocks])
    tol = 2.0 * float(np.median(np.diff(t)))

    def scored(tr) -> bool:
        a = tr.get("start_s")
        return (tr.get("kind") in STEP_TRANSIENTS and a is not None
                and not np.any(np.abs(starts - a) <= tol))
    return scored


def within_budget(rec: Record, unscored: np.ndarray, budget: int) -> tuple[np.ndarray, str]:
    """Positions of the samples a fit uses when the record holds more scored samples than
    `budget`, and one sentence saying which.

    Each segment keeps its last whole steady cycles (scored samples, from a cycle start) up to
    an equal share of the budget: a long endurance or random-road record is fitted on a
    representative sample of every segment instead of stalling on millions of rows. Segments
    under their share are kept whole. Below the budget everything is kept (and the sentence is
    empty).
    """
    scored_total = int((~unscored).sum())
    if scored_total <= budget:
        return np.arange(rec.n), ""
    where = segment_positions(rec.seg)
    share = max(budget // max(len(where), 1), 2000)
    keep = []
    for pos in where.values():
        pos = pos[~unscored[pos]]
        if len(pos) > share:
            tail = pos[-share:]
            up = cycle_starts(rec.v[tail])
            if len(up) >= 2:                    # start at a cycle's start: whole cycles only
                tail = tail[up[0]:]
            pos = tail
        keep.append(pos)
    idx = np.sort(np.concatenate(keep))
    return idx, (f"fitted on {len(idx):,} of {scored_total:,} scored samples (the budget is "
                 f"{budget:,}): the last whole steady cycles of each of {len(where)} segment(s)")


def segment_positions(seg: np.ndarray) -> dict[int, np.ndarray]:
    """Positions of each segment id's samples (increasing), in one sort: O(n log n) however
    many segments (a mask per segment would cost n × segments)."""
    seg = np.asarray(seg)
    if seg.size == 0:
        return {}
    order = np.argsort(seg, kind="stable")
    ids = seg[order]
    cuts = np.flatnonzero(ids[1:] != ids[:-1]) + 1
    starts, stops = np.r_[0, cuts], np.r_[cuts, ids.size]
    return {int(ids[a]): order[a:b] for a, b in zip(starts, stops)}


def break_points(rec: Record, idx: np.ndarray | None = None) -> list[int]:
    """Positions (into idx) where a new block starts: time gaps, unexplained position jumps,
    another recording."""
    if idx is None:
        idx = np.arange(rec.n)
    if len(idx) < 2:
        return [0]
    t, x, v = rec.t[idx], rec.x[idx], rec.v[idx]
    dt = np.diff(t)
    dt_typ = float(np.median(dt))
    dx = np.abs(np.diff(x))
    expected = 0.5 * (np.abs(v[1:]) + np.abs(v[:-1])) * dt
    x_scale = max(float(np.ptp(x)), 1e-9)
    jump = dx > 3.0 * expected + 0.02 * x_scale
    gap = dt > GAP_SAMPLES * dt_typ
    if rec.recording is not None:
        gap |= np.diff(rec.recording[idx]) != 0
    return [0] + [int(k) + 1 for k in np.flatnonzero(jump | gap)]


def blocks_of(rec: Record, idx: np.ndarray) -> list[tuple[int, int]]:
    starts = break_points(rec, idx)
    stops = starts[1:] + [len(idx)]
    return [(a, b) for a, b in zip(starts, stops) if b - a >= 2]


def cycle_starts(v: np.ndarray, hysteresis: float = 0.1) -> np.ndarray:
    """Sample indices where the velocity turns from negative to positive (one per stroke cycle).

    A Schmitt trigger: a cycle is counted when the velocity rises from below −h to above +h
    (h = `hysteresis` × the robust peak |v|), and it starts at the last sign change before
    that, so noise near v = 0 never adds a cycle. Linear time: the trigger's state is the last
    threshold crossed, so each cycle is a "below" crossing followed by an "above" one.
    """
    v = np.asarray(v, dtype=float)
    h = hysteresis * float(np.percentile(np.abs(v), 99)) if v.size else 0.0
    if v.size < 3 or h <= 0:
        return np.zeros(0, dtype=np.int64)
    events = np.flatnonzero((v < -h) | (v > h))
    high = v[events] > h
    rises = events[1:][~high[:-1] & high[1:]]          # first sample above +h after a low
    if rises.size == 0:
        return np.zeros(0, dtype=np.int64)
    # the last sample with v < 0 before each rise (one exists: the low that armed it)
    last_neg = np.maximum.accumulate(np.where(v < 0.0, np.arange(v.size), -1))
    return (last_neg[rises - 1] + 1).astype(np.int64)


def shortest_cycle(t: np.ndarray, v: np.ndarray, min_cycles: int = 1) -> float:
    """The shortest stroke cycle (its 10th percentile, s) of velocity v at times t; inf with
    fewer than `min_cycles` whole cycles."""
    up = cycle_starts(v)
    return float(np.percentile(np.diff(t[up]), 10)) if len(up) > min_cycles else math.inf


def period_of(t: np.ndarray, v: np.ndarray) -> float | None:
    up = cycle_starts(v)
    return float(np.median(np.diff(t[up]))) if len(up) >= 2 else None


def held_out_mask(rec: Record, idx: np.ndarray, blocks: list[tuple[int, int]],
                  fraction: float, scored: np.ndarray | None = None) -> np.ndarray:
    """Held-out samples over idx (the scored ones only): in every segment the last `fraction`
    of its whole cycles, or of its duration with fewer than 3 cycles. When the segments are
    short (median under SHORT_SEGMENT_S, at least 4) and follow on inside a block, whole
    segments instead, every round(1/fraction)-th one, so that held-out data contains the step
    transients too. Separate recordings have no steps between them: each keeps its own last
    cycles."""
    held = np.zeros(len(idx), dtype=bool)
    scored = np.ones(len(idx), dtype=bool) if scored is None else scored
    seg = rec.seg[idx]
    where = {s: pos[scored[pos]] for s, pos in segment_positions(seg).items()}
    where = {s: pos for s, pos in where.items() if pos.size}
    if fraction <= 0 or not where:
        return held
    t = rec.t[idx]
    lengths = [float(t[pos[-1]] - t[pos[0]]) for pos in where.values()]
    follow_on = any(seg[a] != seg[b - 1] for a, b in blocks)
    if follow_on and len(where) >= 4 and np.median(lengths) < SHORT_SEGMENT_S:
        every = max(2, int(round(1.0 / fraction)))
        for k, pos in enumerate(where.values()):          # in increasing segment id
            if k % every == every - 1:
                held[pos] = True
        return held
    for pos in where.values():
        if len(pos) < 10:
            continue
        up = cycle_starts(rec.v[idx[pos]])
        n_cyc = len(up) - 1
        if n_cyc >= 3:
            cut = up[len(up) - 1 - max(1, int(round(fraction * n_cyc)))]
        else:
            cut = int(round((1 - fraction) * len(pos)))
        held[pos[cut:]] = True
    return held


def group_levels(rec: Record, tol_A: float = 0.05) -> list[LevelData]:
    """Segments grouped by median current (within `tol_A`), in increasing current."""
    where = segment_positions(rec.seg)
    medians = {s: float(np.median(rec.i[pos])) for s, pos in where.items()}
    levels: list[LevelData] = []
    for s in sorted(where, key=medians.get):
        if levels and abs(medians[s] - levels[-1].current_A) <= tol_A:
            levels[-1].segments.append(s)
        else:
            levels.append(LevelData(medians[s], [s], np.empty(0, dtype=np.int64)))
    for lev in levels:
        lev.index = np.sort(np.concatenate([where[s] for s in lev.segments])).astype(np.int64)
        lev.current_A = float(np.median(rec.i[lev.index]))
    return levels


def current_varies(rec: Record, tol_A: float = 0.05) -> bool:
    """True when the current changes within some segment (steps, switching): needs η."""
    return any(np.percentile(rec.i[pos], 98) - np.percentile(rec.i[pos], 2) > 2 * tol_A
               for pos in segment_positions(rec.seg).values())


def decimation_step(t: np.ndarray, v: np.ndarray, samples_per_cycle: int = 60,
                    max_samples: int = 3000) -> int:
    """Keep every k-th sample for the cheap multi-start stage: about `max_samples` samples,
    but never fewer than `samples_per_cycle` per stroke cycle of the shortest cycle."""
    shortest = shortest_cycle(t, v)
    dt = float(np.median(np.diff(t)))
    k_cycle = int(shortest / dt / samples_per_cycle) if math.isfinite(shortest) else 1
    k_size = int(np.ceil(len(t) / max_samples))
    return max(1, min(k_cycle, k_size))
