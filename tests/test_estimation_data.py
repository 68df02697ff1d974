"""The one data preparation the fits and the diagnosis share (fits/estimation/data.py): blocks,
unscored samples, held-out cycles, recordings."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from fits.estimation import data as fd


def stroke_record(seconds: float, segment_s: float, freq_Hz: float = 2.0, rate: float = 1000.0,
                  gap_at_s: float | None = None) -> fd.Record:
    t = np.arange(int(seconds * rate)) / rate
    if gap_at_s is not None:
        t = t + np.where(t >= gap_at_s, 1.0, 0.0)            # a 1 s hole in the record
    w = 2 * np.pi * freq_Hz
    x, v = 0.01 * np.sin(w * t), 0.01 * w * np.cos(w * t)
    seg = (np.arange(t.size) / rate // segment_s).astype(np.int64)
    return fd.Record(t, x, v, np.zeros_like(t), np.zeros_like(t), seg)


def test_long_segments_hold_out_their_last_whole_cycles():
    rec = stroke_record(20.0, 5.0)                           # 4 segments of 10 cycles
    idx = np.arange(rec.n)
    held = fd.held_out_mask(rec, idx, fd.blocks_of(rec, idx), 0.25)
    for s in range(4):
        pos = np.flatnonzero(rec.seg == s)
        first = pos[held[pos]][0]
        assert held[pos].mean() == pytest.approx(0.25, abs=0.06)
        assert held[pos[-1]] and not held[pos[0]]
        assert held[first:pos[-1] + 1].all()                 # one tail, from a cycle start
        assert rec.v[first - 1] < 0 <= rec.v[first]
    assert not fd.held_out_mask(rec, idx, fd.blocks_of(rec, idx), 0.0).any()


def test_short_steps_inside_one_block_hold_out_whole_segments_and_separate_ones_do_not():
    rec = stroke_record(20.0, 1.0)                           # 20 steps of 1 s, one block
    idx = np.arange(rec.n)
    held = fd.held_out_mask(rec, idx, fd.blocks_of(rec, idx), 0.25)
    assert sorted({int(s) for s in rec.seg[held]}) == [3, 7, 11, 15, 19]
    assert all(held[rec.seg == s].all() for s in (3, 7, 11, 15, 19))
    rec.recording = rec.seg.copy()                           # 20 separate files instead
    blocks = fd.blocks_of(rec, idx)
    assert len(blocks) == 20
    held = fd.held_out_mask(rec, idx, blocks, 0.25)
    assert all(0 < held[rec.seg == s].mean() < 0.5 for s in range(20))


def test_only_scored_samples_are_held_out():
    rec = stroke_record(10.0, 5.0)
    idx = np.arange(rec.n)
    scored = rec.t < 4.5                                     # the first segment's tail unscored
    held = fd.held_out_mask(rec, idx, fd.blocks_of(rec, idx), 0.25, scored)
    assert not held[~scored].any() and held[(rec.t > 3.5) & (rec.t < 4.5)].any()


def test_blocks_break_at_time_gaps_and_recordings_but_not_at_a_few_dropped_samples():
    rec = stroke_record(4.0, 2.0, gap_at_s=1.0)
    assert fd.break_points(rec) == [0, 1000]
    keep = np.r_[0:1500, 1503:rec.n]                         # 3 samples lost
    assert fd.break_points(rec.take(keep)) == [0, 1000]


def test_the_samples_just_before_a_segment_change_inside_a_block_are_not_scored():
    rec = stroke_record(3.0, 1.0, gap_at_s=2.0)              # the 2nd change starts a new block
    guard = fd.unscored_mask(rec, None)
    assert guard.sum() == 25                                 # 25 ms at 1 kHz
    t = rec.t
    assert guard[(t >= 0.9755) & (t < 1.0)].all()
    assert not guard[t >= 1.0].any()


def test_an_import_keeps_the_recordings_of_its_files():
    seg = np.repeat(np.arange(6), 1000)
    files = {"segments": [{"segment": k, "file": "a" if k < 3 else "b"} for k in range(6)]}
    assert list(fd.recording_of_rows(seg, files)[::1000]) == [0, 0, 0, 1, 1, 1]
    assert list(fd.recording_of_rows(seg, None)[::1000]) == [0, 1, 2, 3, 4, 5]
    t = np.arange(seg.size) / 1000.0
    samples = pd.DataFrame({"time_s": t, "displacement_m": 0.01 * np.sin(4 * np.pi * t),
                            "velocity_m_s": 0.04 * np.pi * np.cos(4 * np.pi * t),
                            "force_N": np.zeros_like(t), "current_A": np.zeros_like(t),
                            "segment": seg})
    rec = fd.record_from_samples(samples, {"source": "import", **files})
    assert fd.break_points(rec) == [0, 3000]
    assert fd.break_points(fd.record_from_samples(samples, {"source": "rig", **files})) == [0]
