"""Turning a session's sample table into what a fit needs: arrays, levels, blocks, held-out cycles.

A *block* is a run of samples over which the damper's internal state carries: consecutive segments
of a protocol run form one block; a break in the record (a jump in displacement the velocity does
not explain, or a gap in time, as between imported files) starts a new block whose initial state
is fitted. A *level* is the set of segments at one constant current.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from sessions import schema
from sessions.signals import smoothed_in_blocks


@dataclass
class Record:
    t: np.ndarray
    x: np.ndarray
    v: np.ndarray
    f: np.ndarray
    i: np.ndarray            # coil current (or command) per sample, A
    seg: np.ndarray
    rows: np.ndarray | None = None     # row positions in the sample table this came from

    @property
    def n(self) -> int:
        return len(self.t)

    def take(self, idx: np.ndarray) -> Record:
        return Record(self.t[idx], self.x[idx], self.v[idx], self.f[idx], self.i[idx],
                      self.seg[idx], None if self.rows is None else self.rows[idx])


@dataclass
class LevelData:
    current_A: float
    segments: list[int]
    index: np.ndarray                                   # sample indices into the record
    blocks: list[tuple[int, int]] = field(default_factory=list)   # ranges into `index`
    train: np.ndarray | None = None                     # bool over `index`


def record_from_samples(samples: pd.DataFrame) -> Record:
    """Arrays from a schema table; non-finite rows are dropped (never reach the model)."""
    missing = [c for c in schema.REQUIRED_COLUMNS if c not in samples.columns]
    if missing:
        raise ValueError(f"sample table lacks column(s) {', '.join(missing)}")
    cols = [schema.TIME, schema.DISPLACEMENT, schema.VELOCITY, schema.FORCE, schema.CURRENT]
    columns = [samples[c].to_numpy(dtype=float) for c in cols]
    seg = samples[schema.SEGMENT].to_numpy()
    rows = np.arange(len(samples))
    if _finite_and_increasing(columns):
        # Every session the store validated: nothing to drop or sort, so the columns are used
        # as they are (no table-sized copies, no sort of a long record).
        if len(rows) < 20:
            raise ValueError("fewer than 20 finite samples to fit")
        return conditioned(Record(*(np.ascontiguousarray(c) for c in columns),
                                  np.asarray(seg, dtype=np.int64), rows))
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
    return conditioned(Record(*(np.ascontiguousarray(data[:, k]) for k in range(5)),
                              np.asarray(seg, dtype=np.int64), rows))


def _finite_and_increasing(columns: list[np.ndarray], chunk: int = 1 << 20) -> bool:
    """True when every value is finite and the first column (time) strictly increases."""
    n = len(columns[0])
    for a in range(0, n, chunk):
        if not all(np.isfinite(c[a:a + chunk]).all() for c in columns):
            return False
    t = columns[0]
    return all(bool(np.all(np.diff(t[a:a + chunk + 1]) > 0)) for a in range(0, n - 1, chunk))


def conditioned(rec: Record) -> Record:
    """The record with its displacement through a zero-lag smoothing filter
    (`signals.smoothed`), block by block. Raw LVDT noise would make contact decisions (free
    play) flicker at every reversal; the filter passes the stroke itself unchanged."""
    blocks = blocks_of(rec, np.arange(rec.n))
    rec.x = np.ascontiguousarray(smoothed_in_blocks(rec.t, rec.x, blocks))
    return rec


def settle_mask(rec: Record, metadata: dict | None) -> np.ndarray:
    """True for samples that are simulated but never scored: settle intervals and flagged
    transients (`sessions.store.unscored_intervals`, the rule every consumer shares)."""
    from sessions.store import interval_mask, unscored_intervals
    return interval_mask(rec.t, unscored_intervals(metadata))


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
    """Positions (into idx) where a new block starts: time gaps or unexplained position jumps."""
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
    gap = dt > 5.0 * dt_typ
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


def period_of(t: np.ndarray, v: np.ndarray) -> float | None:
    up = cycle_starts(v)
    if len(up) < 2:
        return None
    return float(np.median(np.diff(t[up])))


def holdout_mask(rec: Record, idx: np.ndarray, blocks: list[tuple[int, int]],
                 fraction: float) -> np.ndarray:
    """Train mask over idx: in every segment the last `fraction` of whole cycles is held out.

    With fewer than 3 cycles in a segment, the last `fraction` of its duration is held out.
    """
    train = np.ones(len(idx), dtype=bool)
    if fraction <= 0:
        return train
    for pos in segment_positions(rec.seg[idx]).values():
        if len(pos) < 10:
            continue
        up = cycle_starts(rec.v[idx[pos]])
        n_cyc = len(up) - 1
        if n_cyc >= 3:
            n_hold = max(1, int(round(fraction * n_cyc)))
            cut = up[len(up) - 1 - n_hold]
        else:
            cut = int(round((1 - fraction) * len(pos)))
        train[pos[cut:]] = False
    return train


def group_levels(rec: Record, tol_A: float = 0.05) -> list[LevelData]:
    """Segments grouped by median current (within `tol_A`), in increasing current."""
    where = segment_positions(rec.seg)
    first = {s: int(pos[0]) for s, pos in where.items()}
    seg_ids = sorted(where, key=first.get)           # in order of appearance
    medians = {s: float(np.median(rec.i[where[s]])) for s in seg_ids}
    levels: list[LevelData] = []
    for s in sorted(seg_ids, key=lambda s: medians[s]):
        if levels and abs(medians[s] - levels[-1].current_A) <= tol_A:
            levels[-1].segments.append(s)
        else:
            levels.append(LevelData(medians[s], [s], np.empty(0, dtype=np.int64)))
    for lev in levels:
        lev.index = np.sort(np.concatenate([where[s] for s in lev.segments])).astype(np.int64)
        lev.current_A = float(np.median(rec.i[lev.index]))
    return levels


def current_varies(rec: Record, idx: np.ndarray | None = None, tol_A: float = 0.05) -> bool:
    """True when the current changes within some segment (steps, switching): needs η."""
    seg = rec.seg if idx is None else rec.seg[idx]
    cur = rec.i if idx is None else rec.i[idx]
    for pos in segment_positions(seg).values():
        c = cur[pos]
        if np.percentile(c, 98) - np.percentile(c, 2) > 2 * tol_A:
            return True
    return False


def decimation_step(t: np.ndarray, v: np.ndarray, n_total: int, samples_per_cycle: int = 60,
                    max_samples: int = 3000) -> int:
    """Keep every k-th sample for the cheap multi-start stage: about `max_samples` samples,
    but never fewer than `samples_per_cycle` per stroke cycle of the shortest cycle."""
    up = cycle_starts(v)
    dt = float(np.median(np.diff(t)))
    if len(up) >= 2:
        shortest = float(np.percentile(np.diff(t[up]), 10))
        k_cycle = int(shortest / dt / samples_per_cycle)
    else:
        k_cycle = 1
    k_size = int(np.ceil(n_total / max_samples))
    return max(1, min(k_cycle, k_size))
