"""The session a diagnosis works on, prepared once by the estimation's rules
(`fits.estimation.data`), and the model simulated over its blocks, each from its initial state
(`fits.estimation.parameters.block_state_params`)."""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import pandas as pd

from fits.estimation import data as fd
from fits.estimation.parameters import state_offset
from fits.estimation.problem import SIMULATION_FAILURES
from fits.model.damper import DamperModel
from fits.model.reuse import MAX_BYTES, SpencerRuns
from sessions.signals import derivative, smooth_signal_noise

MIN_TRAIN_SAMPLES = 200             # scored training samples: ~10× the model's parameters
MIN_VALID_SAMPLES = 20              # held-out samples the candidates are judged on


@dataclass
class DiagnosisData:
    """A session's recorded channels with its blocks, unscored samples, held-out cycles and
    model input (`fits.estimation.data`)."""

    time_s: np.ndarray
    displacement_m: np.ndarray
    velocity_m_s: np.ndarray
    current_A: np.ndarray            # the model input (fits.estimation.data.input_current_column)
    acceleration_m_s2: np.ndarray
    force_N: np.ndarray
    segment: np.ndarray
    blocks: list[tuple[int, int]]
    scored: np.ndarray               # bool: used at all
    train: np.ndarray                # bool: scored and fitted
    valid: np.ndarray                # bool: scored and held out
    #: each block's memo of Spencer runs (`fits.model.reuse`): the arrays above never change
    _runs: dict[int, SpencerRuns] = field(default_factory=dict, init=False, repr=False,
                                          compare=False)
    _steps_scored: bool | None = field(default=None, init=False, repr=False, compare=False)

    def current_steps_scored(self) -> bool:
        """True when scored samples follow, within 0.1 s, a current step inside a block (a
        lag behind the command can show). Worked out once: the diagnosis asks often."""
        if self._steps_scored is None:
            t = self.time_s
            steps = np.flatnonzero(np.abs(np.diff(self.current_A)) > 0.05) + 1
            self._steps_scored = bool(any(
                any(lo < k < hi for lo, hi in self.blocks)
                and np.any(self.scored & (t >= t[k]) & (t < t[k] + 0.1)) for k in steps))
        return self._steps_scored

    def spencer_runs(self, block: int) -> SpencerRuns:
        """Block `block`'s memo, its share of the bytes by its length."""
        runs = self._runs.get(block)
        if runs is None:          # setdefault: two refit threads may ask first at once
            lo, hi = self.blocks[block]
            runs = self._runs.setdefault(block, SpencerRuns(
                max_bytes=int(MAX_BYTES * (hi - lo) / max(len(self.time_s), 1))))
        return runs

    @property
    def n_train(self) -> int:
        return int(self.train.sum())

    @property
    def force_scale_N(self) -> float:
        """The training force's range: the scale of the blocks' initial spring forces."""
        return max(float(np.ptp(self.force_N[self.train])), 1e-6)

    @cached_property
    def force_noise_N(self) -> float:
        """The load cell's white-noise σ over the blocks (`sessions.signals.smooth_signal_noise`):
        a model whose held-out error is this leaves nothing but noise to explain. Worked out
        once: the arrays never change."""
        return smooth_signal_noise(*(self.force_N[lo:hi] for lo, hi in self.blocks))

    def train_rows(self) -> list[slice]:
        """Where each block's training samples sit in the training residual (blocks in
        order)."""
        ends = np.cumsum([int(self.train[lo:hi].sum()) for lo, hi in self.blocks])
        return [slice(int(e - n), int(e)) for e, n in zip(ends, np.diff(ends, prepend=0))]

    @classmethod
    def from_samples(cls, samples: pd.DataFrame, *, metadata: dict | None = None,
                     holdout_fraction: float = fd.HOLDOUT_FRACTION,
                     score_steps: bool = True) -> DiagnosisData:
        """`score_steps`: score the transients an import flags after a current step inside one
        recording (the current's rise and the first partial cycle): the model carries its
        state across the step, and a field or current lag shows nowhere else. Off for a
        per-level base, which has no field lag."""
        rec = fd.record_from_samples(samples, metadata)
        all_idx = np.arange(rec.n)
        blocks = fd.blocks_of(rec, all_idx)
        a = np.zeros_like(rec.v)
        in_a_block = np.zeros(rec.n, dtype=bool)     # a lone sample between breaks is in none
        for lo, hi in blocks:
            a[lo:hi] = derivative(rec.t[lo:hi], rec.v[lo:hi], order=1, window_s=0.03) \
                if hi - lo > 8 else 0.0
            in_a_block[lo:hi] = True
        scored = in_a_block & ~fd.unscored_mask(rec, metadata,
                                                score_step_transients=score_steps, blocks=blocks)
        valid = fd.held_out_mask(rec, all_idx, blocks, holdout_fraction, scored)
        return cls(rec.t, rec.x, rec.v, rec.i, a, rec.f, rec.seg, blocks, scored,
                   scored & ~valid, valid)


def check_diagnosable(samples: pd.DataFrame, metadata: dict | None = None,
                      holdout_fraction: float = fd.HOLDOUT_FRACTION) -> DiagnosisData:
    """The prepared data, or ValueError (one sentence) when the record is too short to
    diagnose: checked in milliseconds, before any fit."""
    n = len(samples)
    if n < MIN_TRAIN_SAMPLES + MIN_VALID_SAMPLES:
        raise ValueError(f"only {n} samples; a diagnosis needs at least "
                         f"{MIN_TRAIN_SAMPLES + MIN_VALID_SAMPLES} (several stroke cycles)")
    data = DiagnosisData.from_samples(samples, metadata=metadata,
                                      holdout_fraction=holdout_fraction)
    n_valid = int(data.valid.sum())
    if data.n_train < MIN_TRAIN_SAMPLES or n_valid < MIN_VALID_SAMPLES:
        raise ValueError(f"too short to diagnose: of {n} samples {data.n_train} are for "
                         f"training and {n_valid} held out (settle intervals and flagged "
                         f"transients are not scored); at least "
                         f"{MIN_TRAIN_SAMPLES} and {MIN_VALID_SAMPLES} are needed")
    return data


def simulate_force(model: DamperModel, data: DiagnosisData,
                   states: np.ndarray | None = None) -> np.ndarray:
    """Model force over every continuous block, each from its initial state (`states[b]` =
    (`state_free_params`: k0·(y(0) − y_rest) in N, z(0)/z_s; None: at rest)."""
    out = np.zeros_like(data.force_N)
    for b, (lo, hi) in enumerate(data.blocks):
        out[lo:hi] = block_force(model, data, b, None if states is None else states[b])
    return out


def block_force(model: DamperModel, data: DiagnosisData, block: int,
                state: Sequence[float] | None = None, head: int | None = None) -> np.ndarray:
    """Model force over one block (its first `head` samples); a simulation that fails
    (parameters where the integrator divides by zero or overflows) scores as zero force, as a
    diverged one does."""
    out = block_output(model, data, block, state, head)
    if out is None:
        lo, hi = data.blocks[block]
        return np.zeros(min(hi - lo, head or hi - lo))
    return np.where(np.isfinite(out.force_N), out.force_N, 0.0)


def block_output(model: DamperModel, data: DiagnosisData, block: int,
                 state: Sequence[float] | None = None, head: int | None = None):
    """The model's output over one block (its first `head` samples: without the block's memo
    of whole runs) from `state` (None: at rest), or None when the simulation fails."""
    lo, hi = data.blocks[block]
    whole = head is None or head >= hi - lo
    sl = slice(lo, hi if whole else lo + head)
    initial = (0.0, 0.0) if state is None else state_offset(
        model.spencer.at(float(data.current_A[lo])), float(state[0]), float(state[1]))
    try:
        out, _ = model.simulate(data.time_s[sl], data.displacement_m[sl],
                                data.velocity_m_s[sl], data.current_A[sl],
                                acceleration_m_s2=data.acceleration_m_s2[sl],
                                initial_state=initial, components=False,
                                reuse=data.spencer_runs(block) if whole else None)
    except SIMULATION_FAILURES:
        return None
    return out
