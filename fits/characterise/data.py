"""A session's steps as the characterisation sees them: the scored rows of each segment with
its test conditions.

Rows left out of scoring everywhere in the workbench (a step's settle, an imported record's
flagged run-in and stop: `sessions.store.unscored_intervals`) are left out here too. The
velocity is the recorded one, unless its channel saturated (a flat top at the range of the
converter): then it is derived from the displacement without phase lag, and the step says so.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from sessions import schema
from sessions.signals import derivative
from sessions.store import interval_mask, unscored_intervals

#: a velocity channel is saturated when this share of its samples sit at its extreme value
#: and some sit there for `FLAT_TOP` samples in a row (a quantised peak repeats once or twice)
SATURATED_SHARE = 0.01
FLAT_TOP = 4
MIN_ROWS = 20
CURRENT_AGREE_A = 0.02


@dataclass
class Step:
    """One segment's scored rows and conditions (SI)."""

    segment: int
    current_A: float                 # the segment's current (measured median if they disagree)
    frequency_Hz: float | None       # from the segment metadata (protocol or file name)
    test: str                        # the protocol's test tag ("" when none)
    warmup_cycles: int | None        # the step's own warm-up cycles, None when not given
    time_s: np.ndarray
    displacement_m: np.ndarray
    velocity_m_s: np.ndarray
    force_N: np.ndarray
    temperature_C: np.ndarray | None
    label: str = ""                  # the file it came from, or "step k"
    notes: list[str] = field(default_factory=list)


def _saturated(v: np.ndarray) -> bool:
    peak = float(np.max(np.abs(v))) if len(v) else 0.0
    if peak <= 0:
        return False
    at = np.abs(v) >= peak * (1.0 - 1e-9)
    if float(np.mean(at)) <= SATURATED_SHARE:
        return False
    runs = np.convolve(at.astype(np.int32), np.ones(FLAT_TOP, dtype=np.int32), "valid")
    return bool(np.any(runs == FLAT_TOP))


def _number(seg: dict, key: str) -> float | None:
    v = seg.get(key)
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else None


def record_channels(samples: pd.DataFrame) -> list[np.ndarray]:
    """The time, displacement, velocity, force and current columns, as float arrays."""
    return [samples[c].to_numpy(dtype=float) for c in (schema.TIME, schema.DISPLACEMENT,
                                                       schema.VELOCITY, schema.FORCE,
                                                       schema.CURRENT)]


def steps_of(samples: pd.DataFrame, metadata: dict[str, Any] | None,
             skipped: list[str]) -> list[Step]:
    """The scored rows of every sine segment, in segment order (segments with too few rows or
    a random stroke are left out; why goes to `skipped`)."""
    metadata = metadata or {}
    channels = record_channels(samples)
    temperature = (samples[schema.TEMPERATURE].to_numpy(dtype=float)
                   if schema.TEMPERATURE in samples.columns else None)
    keep = ~interval_mask(channels[0], unscored_intervals(metadata))
    seg_col = samples[schema.SEGMENT].to_numpy()
    meta_by_seg = {int(s.get("segment", k)): s for k, s in enumerate(metadata.get("segments")
                                                                       or [])}
    out = []
    for k in np.unique(seg_col):
        rows = np.flatnonzero((seg_col == k) & keep)
        if len(rows) < MIN_ROWS:
            continue
        seg = meta_by_seg.get(int(k), {})
        label = str(seg.get("file") or f"step {int(k) + 1}")
        if seg.get("excitation") == "random":
            skipped.append(f"{label}: a random stroke, not a sine: no cycles to evaluate")
            continue
        t, x, v, f, cur = (c[rows] for c in channels)
        source = "measured"
        if _saturated(v):
            try:
                v = derivative(t, x)
                source = "derived from the displacement (the velocity channel saturated)"
            except ValueError:
                source = "measured (saturated; not uniformly sampled, so not derived)"
        warm = _number(seg, "warmup_cycles")
        measured = float(np.median(cur))
        named = _number(seg, "current_A")
        # the segment's own current (protocol or file name) when the monitor agrees with it
        level = named if named is not None and abs(named - measured) <= max(
            CURRENT_AGREE_A, 0.05 * abs(named)) else measured
        out.append(Step(
            segment=int(k), current_A=level, frequency_Hz=_number(seg, "frequency_Hz"),
            test=str(seg.get("test") or ""), warmup_cycles=None if warm is None else int(warm),
            time_s=t, displacement_m=x, velocity_m_s=v, force_N=f, label=label,
            temperature_C=None if temperature is None else temperature[rows],
            notes=[] if source == "measured" else [f"{label}: velocity {source}"]))
    return out
