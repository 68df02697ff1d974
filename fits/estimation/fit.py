"""Fit the Spencer model to a session: per current level, or globally across currents.

    result = fit(samples, mode="per_level")          # one parameter set per current level
    result = fit(samples, mode="global")             # α, c0, c1 linear in current, shared rest
    result.levels[0].params, result.metrics, result.validation
    force = result.predict(other_samples)            # score on data it was not fitted to
    result.to_json("fit.json"); FitResult.from_json("fit.json")

How a fit runs: the samples are prepared by fits/estimation/data.py (blocks, each with a fitted
initial state; unscored and held-out samples, the latter scored as `validation`), parameterised by
problem.py and fitted by engine.py; levels are fitted in parallel processes when there are several
and the record is long.
"""
from __future__ import annotations

import math
import os
import sys
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from multiprocessing import get_context

import numpy as np
import pandas as pd

from fits.estimation import data as fd
from fits.estimation import engine, fitfile, metrics
from fits.estimation import starts as ig
from fits.estimation.engine import EngineResult, FitCancelled, fit_initial_state, fit_problem
from fits.estimation.parameters import state_offset
from fits.estimation.problem import BAD_RESIDUAL, Block, Problem, simulate_block
from fits.spencer import parameters as spencer

__all__ = ["fit", "FitResult", "LevelFit", "FitCancelled"]

PARALLEL_MIN_SAMPLES = 30_000
WARMUP_PASSES = 60
#: scored samples a fit uses at most; longer records are fitted on whole steady cycles of each
#: segment (`data.within_budget`). The standard protocol has 90,000.
FIT_SAMPLE_BUDGET = 240_000
COARSE_SAMPLES = 3000      # target size of the decimated copy for the multi-start stage


@dataclass
class LevelFit:
    current_A: float
    params: dict[str, float]                       # SI, keys of spencer.LEVEL_PARAM_NAMES
    stderr: dict[str, float] = field(default_factory=dict)
    correlations: dict[str, dict[str, float]] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    rmse_N: float = float("nan")
    nrmse: float = float("nan")
    r2: float = float("nan")
    validation: dict[str, float] = field(default_factory=dict)
    n_samples: int = 0
    seconds: float = 0.0
    n_evaluations: int = 0                          # model simulations the fit used

    def level(self) -> spencer.SpencerLevel:
        return spencer.SpencerLevel(**{k: self.params[k] for k in spencer.LEVEL_PARAM_NAMES})


@dataclass
class FitResult:
    mode: str
    levels: list[LevelFit]
    effects: dict[str, dict[str, float]] = field(default_factory=dict)
    metrics: dict[str, float] = field(default_factory=dict)
    validation: dict[str, float] = field(default_factory=dict)
    global_params: spencer.SpencerParams | None = None
    global_stderr: dict[str, float] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    session_id: str = ""
    seconds: float = 0.0
    #: {channel: [min, max]} of the scored samples (fitfile.data_range): the model's domain
    data_range: dict[str, list[float]] = field(default_factory=dict)
    #: a per-level table's field lag, 1/s (inf: none); a global fit's is global_params.eta
    eta_1_s: float = math.inf

    #: the fit's own simulation (fitted initial states) per row of the fitted samples, and
    #: which rows it trained on and held out (None for a fit read from a file)
    fitted_force: np.ndarray | None = field(default=None, repr=False)
    train_mask: np.ndarray | None = field(default=None, repr=False)
    validation_mask: np.ndarray | None = field(default=None, repr=False)

    @property
    def scored_mask(self) -> np.ndarray | None:
        """Rows scored in the fit (training) or as validation (held out): not settle, finite."""
        return None if self.train_mask is None else self.train_mask | self.validation_mask

    # ---- the model -----------------------------------------------------------------------------
    def spencer_model(self):
        """SpencerParams (global) or CurrentTable over the fitted levels (ends held)."""
        if self.global_params is not None:
            return self.global_params
        return spencer.CurrentTable.from_levels({lv.current_A: lv.level() for lv in self.levels})

    def damper_model(self):
        """The whole model, `fits.model.damper.DamperModel`: Spencer, the effects, and a
        per-level table's field lag η (a global fit carries its own)."""
        from fits.model.damper import DamperModel
        return DamperModel(self.spencer_model(), effects=self.effects, eta=self._table_eta())

    def _table_eta(self) -> float | None:
        """A per-level table's field lag, 1/s; None for a global fit, which carries its own."""
        return None if self.global_params is not None else self.eta_1_s

    def predict(self, samples: pd.DataFrame, initial_state: str = "fit") -> np.ndarray:
        """Model force (N) over the continuous record of `samples`, one value per row.

        State carries across segments. Each block (a break in the record) starts from a state
        that is either fitted to the block's measured force ("fit": only y(0) and z(0), two
        numbers per block, the model itself is not refitted) or reached by a warm-up over the
        block's first stroke period ("warmup", for records without force). No block starts from
        an arbitrary state. Rows with non-finite inputs get NaN.
        """
        return predict_force(self.spencer_model(), self.effects, samples, initial_state,
                             eta=self._table_eta())

    # ---- files -------------------------------------------------------------------------------
    def to_json(self, path) -> None:
        fitfile.write_fit(self, path)

    @classmethod
    def from_json(cls, path) -> FitResult:
        """The fit a fit file holds (without the fitted data)."""
        data = fitfile.read_dict(path)
        model = fitfile.spencer_of(data, path)
        num = fitfile.number_or_nan
        levels = [LevelFit(current_A=float(lv["current_A"]),
                           params={k: num(v) for k, v in lv.get("params", {}).items()},
                           stderr={k: num(v) for k, v in (lv.get("stderr") or {}).items()},
                           warnings=list(lv.get("warnings") or []),
                           rmse_N=num(lv.get("rmse_N")), nrmse=num(lv.get("nrmse")),
                           r2=num(lv.get("r2")), validation=lv.get("validation") or {})
                  for lv in data.get("levels") or []]
        return cls(mode=data["mode"], levels=levels, effects=data.get("effects") or {},
                   metrics=data.get("metrics") or {}, validation=data.get("validation") or {},
                   global_params=model if data["mode"] == "global" else None,
                   global_stderr=data.get("global_stderr") or {},
                   warnings=list(data.get("warnings") or []),
                   session_id=data.get("session_id") or "",
                   data_range=fitfile.range_of(data, path),
                   eta_1_s=(float(data["eta_1_s"]) if data["mode"] == "per_level"
                            and data.get("eta_1_s") is not None else math.inf))

    def summary(self) -> dict:
        """The CLI's --json object."""
        g = self.global_params
        return {
            "mode": self.mode,
            "rmse_N": self.metrics.get("rmse_N"), "nrmse": self.metrics.get("nrmse"),
            "r2": self.metrics.get("r2"), "metrics": self.metrics,
            "validation": self.validation,
            "levels": [fitfile.level_dict(lv) for lv in self.levels],
            "global": None if g is None else {**g.to_dict(),
                                              "eta": g.eta if math.isfinite(g.eta) else None},
            "effects": self.effects, "warnings": self.warnings, "seconds": self.seconds,
        }


# ---- prediction ----------------------------------------------------------------------------------
def predict_force(model, effects: dict, samples: pd.DataFrame,
                  initial_state: str = "fit", eta: float | None = None) -> np.ndarray:
    if initial_state not in ("fit", "warmup"):
        raise ValueError(f"unknown initial_state {initial_state!r}; use 'fit' or 'warmup'")
    cols = ["time_s", "displacement_m", "velocity_m_s", fd.input_current_column(samples)]
    data = samples[cols].to_numpy(dtype=float)
    has_force = "force_N" in samples and initial_state == "fit"
    force = samples["force_N"].to_numpy(dtype=float) if has_force else np.zeros(len(samples))
    out = np.full(len(samples), np.nan)
    ok = np.flatnonzero(np.all(np.isfinite(data), axis=1))
    if len(ok) < 2:
        return out
    seg = samples["segment"].to_numpy()[ok] if "segment" in samples else np.zeros(len(ok))
    rec = fd.conditioned(fd.Record(*(np.ascontiguousarray(data[ok, k]) for k in (0, 1, 2)),
                                   np.ascontiguousarray(force[ok]),
                                   np.ascontiguousarray(data[ok, 3]), seg))
    for a, b in fd.blocks_of(rec, np.arange(rec.n)):
        blk = _block(rec, np.arange(a, b))
        state0 = _warm_state(model, blk)
        if has_force and np.all(np.isfinite(blk.f)):
            state0 = _fit_state(model, effects, blk, state0, eta)
        out[ok[a:b]] = simulate_block(model, effects, blk, state0, 1e-6, eta)
    return out


def _fit_state(model, effects, blk: Block, warm: tuple[float, float],
               eta: float | None) -> tuple[float, float]:
    """y(0), z(0) fitted to the block's force with the model held fixed (from warm and rest)."""
    f_scale = max(float(np.ptp(blk.f)), 1e-9)
    level = model.at(float(blk.i[0]))

    def unpack(force, z):
        dy, z = state_offset(level, force, z)
        return float(blk.x[0]) + dy, z

    def resid(force, z):
        e = (simulate_block(model, effects, blk, unpack(force, z), 1e-5, eta) - blk.f) / f_scale
        e[~np.isfinite(e)] = BAD_RESIDUAL
        return e

    warm_state = (level.k0 * (warm[0] - blk.x[0]), warm[1] / spencer.steady_z(level))
    state = fit_initial_state(resid, [warm_state, (0.0, 0.0)], f_scale)
    return warm if state is None else unpack(*state)


def _warm_state(model, blk: Block) -> tuple[float, float]:
    """Initial state of a block: the state after repeated passes over its first stroke period.

    For periodic motion the state one period after the start equals the state at the start
    (steady state), so running the first period from rest until the state repeats and shifting
    y by the displacement drift gives a consistent start. Non-periodic blocks use their first
    10 %. A pass that fails (or diverges) ends at rest at its last displacement.
    """
    period = fd.period_of(blk.t, blk.v)
    j = int(np.searchsorted(blk.t, blk.t[0] + period)) if period else len(blk.t) // 10
    w = slice(0, min(max(j, 2), len(blk.t) - 1) + 1)
    t, x, v, i = blk.t[w], blk.x[w], blk.v[w], blk.i[w]
    state = (float(x[0]), 0.0)
    tol = 1e-6 * max(float(np.ptp(blk.x)), 1e-9)
    for _ in range(WARMUP_PASSES):      # the slow y mode needs several periods to settle
        try:
            y, z, _ = spencer.simulate(t, x, v, i, model, state0=state, field0=float(i[0]),
                                       rtol=1e-6).final_state
        except ValueError:
            y = z = math.nan
        if not (math.isfinite(y) and math.isfinite(z)):
            y, z = float(x[-1]), 0.0
        new = (y - float(x[-1] - x[0]), z)
        done = abs(new[0] - state[0]) < tol
        state = new
        if done:
            break
    return state


def _block(rec, ii: np.ndarray, train: np.ndarray | None = None,
           valid: np.ndarray | None = None) -> Block:
    """The samples `ii` of `rec` (a `data.Record`) as a Block; all trained unless `train`."""
    return Block(rec.t[ii], rec.x[ii], rec.v[ii], rec.i[ii], rec.f[ii],
                 np.ones(len(ii), bool) if train is None else train, ii, valid)


# ---- the fit ------------------------------------------------------------------------------------
def fit(samples: pd.DataFrame, *, mode: str = "per_level", effects: Sequence[str] = (),
        metadata: dict | None = None, holdout: str | None = "last_cycles",
        holdout_fraction: float = fd.HOLDOUT_FRACTION, start: dict | None = None,
        progress: Callable[[float, str], None] | None = None,
        should_stop: Callable[[], bool] | None = None, parallel: bool | None = None,
        session_id: str = "",
        sample_budget: int = FIT_SAMPLE_BUDGET, quick: bool = False) -> FitResult:
    """Fit the Spencer model (and optional physical `effects`) to a session's samples.

    mode "per_level": one SpencerLevel per current level; "global": one SpencerParams with α, c0,
    c1 linear in current (η fitted when the current varies within a segment). `start` is an SI
    dict used as an extra first start. `progress(fraction, message)` is called along the way;
    `should_stop()` returning True raises FitCancelled. Raises ValueError on unusable input.
    A record with more than `sample_budget` scored samples is fitted on whole steady cycles
    of each segment, and a warning says so. `quick` (global mode): a start for another
    refit (the diagnosis's) — the best local fit is neither converged on the decimated copy
    nor polished on all samples beyond one step, about 40 % of the time.
    """
    if mode not in ("per_level", "global"):
        raise ValueError(f"unknown fit mode {mode!r}; use 'per_level' or 'global'")
    if holdout not in ("last_cycles", None):
        raise ValueError(f"unknown holdout {holdout!r}; use 'last_cycles' or None")
    if not 0.0 <= holdout_fraction < 0.9:
        raise ValueError("holdout_fraction must be in [0, 0.9)")
    t0 = time.perf_counter()
    say = progress or (lambda f, m: None)
    say(0.0, "preparing")        # before the passes over the whole record (seconds on a long one)
    rec = fd.record_from_samples(samples, metadata)
    frac = holdout_fraction if holdout else 0.0
    effect_objs = _effect_objects(effects)
    warns: list[str] = []
    if not session_id and metadata:
        session_id = str(metadata.get("session_id", metadata.get("id", "")))
    if mode == "per_level" and fd.current_varies(rec):
        warns.append("the current varies within a segment: the global mode (with field lag η) "
                     "fits such sessions properly")
    unscored = fd.unscored_mask(rec, metadata, score_step_transients=mode == "global")
    chosen, budget_note = fd.within_budget(rec, unscored, sample_budget)
    if budget_note:
        rec, unscored = rec.take(chosen), unscored[chosen]
        warns.append(budget_note)
        say(0.02, budget_note)
    if mode == "per_level":
        result = _fit_per_level(rec, frac, effect_objs, start, say, should_stop, parallel,
                                unscored)
    else:
        result = _fit_global(rec, frac, effect_objs, start, say, should_stop, unscored, quick)
    # the fitted simulation and its masks, aligned with the rows of `samples`
    n_rows = len(samples)
    for name in ("fitted_force", "train_mask", "validation_mask"):
        full = np.full(n_rows, np.nan) if name == "fitted_force" else np.zeros(n_rows, bool)
        full[rec.rows] = getattr(result, name)
        setattr(result, name, full)
    result.warnings = warns + result.warnings
    result.session_id = session_id
    used = ~unscored
    result.data_range = fitfile.data_range(displacement_m=rec.x[used], velocity_m_s=rec.v[used],
                                           current_A=rec.i[used], force_N=rec.f[used])
    result.seconds = time.perf_counter() - t0
    say(1.0, "done")
    return result


def _effect_objects(names: Sequence[str]) -> dict:
    if not names:
        return {}
    from fits.model.effects import EFFECTS
    unknown = [n for n in names if n not in EFFECTS]
    if unknown:
        raise ValueError(f"unknown effect(s) {', '.join(unknown)}; choose from "
                         f"{', '.join(sorted(EFFECTS))}")
    return {n: EFFECTS[n] for n in names}


def _level_problem(rec: fd.Record, idx: np.ndarray, frac: float, mode: str,
                   effects: dict, unscored: np.ndarray, fit_eta: bool = False) -> Problem:
    blocks = fd.blocks_of(rec, idx)
    scored = ~unscored[idx]
    valid = fd.held_out_mask(rec, idx, blocks, frac, scored)
    train = scored & ~valid
    blks = [_block(rec, idx[a:b], train[a:b].copy(), valid[a:b].copy()) for a, b in blocks]
    f_tr = np.concatenate([bk.f[bk.train] for bk in blks])
    x_all = np.concatenate([bk.x for bk in blks])
    scale_f = max(float(np.ptp(f_tr)), 1e-6)
    scale_x = max(0.5 * float(np.ptp(x_all)), 1e-6)
    cur = rec.i[idx]
    return Problem(blks, mode, scale_f, scale_x, float(np.percentile(cur, 1)),
                   float(np.percentile(cur, 99)), fit_eta, effects)


def _starts_for(problem: Problem, extra: dict | None) -> list[dict]:
    x = np.concatenate([b.x[b.train] for b in problem.blocks])
    v = np.concatenate([b.v[b.train] for b in problem.blocks])
    f = np.concatenate([b.f[b.train] for b in problem.blocks])
    feat = ig.loop_features(x, v, f)
    period = fd.period_of(problem.blocks[0].t, problem.blocks[0].v)
    starts = ig.candidate_starts(feat, period)
    if extra:
        starts.insert(0, {**starts[0], **extra})
    return starts


def _decimation(problem: Problem) -> int:
    t = np.concatenate([b.t for b in problem.blocks])
    v = np.concatenate([b.v for b in problem.blocks])
    return fd.decimation_step(t, v, max_samples=COARSE_SAMPLES)


def _run_level(problem: Problem, extra: dict | None, progress=None, should_stop=None):
    return fit_problem(problem, _starts_for(problem, extra), decimate=_decimation(problem),
                       progress=progress, should_stop=should_stop)


_LEVEL_PROGRESS = None       # a worker process's view of the parent's shared progress array


def _init_level_worker(shared) -> None:
    global _LEVEL_PROGRESS
    _LEVEL_PROGRESS = shared


def _level_job(problem: Problem, extra: dict | None, slot: int):
    """Top-level for worker processes: writes its progress into slot `slot` of the shared
    array, which the parent reads to move the bar while the levels fit."""
    def report(fraction, _message):
        if _LEVEL_PROGRESS is not None:
            _LEVEL_PROGRESS[slot] = fraction
    return _run_level(problem, extra, report)


def _fit_per_level(rec, frac, effects, start, say, should_stop, parallel, unscored) -> FitResult:
    levels = fd.group_levels(rec)
    problems = [_level_problem(rec, lv.index, frac, "per_level", effects, unscored)
                for lv in levels]
    use_pool = parallel if parallel is not None else (
        len(problems) > 1 and rec.n >= PARALLEL_MIN_SAMPLES and (os.cpu_count() or 1) > 1)
    engines: list[EngineResult | None] = [None] * len(problems)
    if use_pool:
        try:
            engines = _fit_levels_in_pool(problems, start, say, should_stop)
        except BrokenProcessPool:
            # e.g. a caller script without a __main__ guard under "spawn": fit serially
            use_pool = False
    if not use_pool:
        for k, p in enumerate(problems):
            def sub(fr, msg, k=k):
                say((k + fr) / len(problems), f"level {k + 1}/{len(problems)}: {msg}")
            engines[k] = _run_level(p, start, sub, should_stop)
    return _assemble(rec, levels, problems, engines)


def _pool_context():
    """fork when this process runs no other threads (fast: no re-import), else spawn (safe
    beside Qt and other threaded callers)."""
    fork = sys.platform.startswith("linux") and threading.active_count() == 1
    return get_context("fork" if fork else "spawn")


def _fit_levels_in_pool(problems, start, say, should_stop) -> list[EngineResult]:
    workers = min(len(problems), 2, os.cpu_count() or 1)
    context = _pool_context()
    shared = context.Array("d", len(problems), lock=False)
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=context,
                               initializer=_init_level_worker, initargs=(shared,))
    try:
        # longest first (stiffer high-current levels cost more): balances the two workers
        order = sorted(range(len(problems)), key=lambda k: -problems[k].i_hi)
        by_k = {k: pool.submit(_level_job, problems[k], start, k) for k in order}
        futures = [by_k[k] for k in range(len(problems))]
        done = 0
        while done < len(futures):
            done = sum(f.done() for f in futures)
            if should_stop is not None and should_stop():
                for proc in list((getattr(pool, "_processes", None) or {}).values()):
                    proc.terminate()
                raise FitCancelled("fit cancelled")
            moved = sum(1.0 if f.done() else min(1.0, shared[k]) for k, f in enumerate(futures))
            say(0.05 + 0.9 * moved / len(futures), f"{done} of {len(futures)} levels fitted")
            time.sleep(0.05)
        return [f.result() for f in futures]
    finally:
        pool.shutdown(wait=False, cancel_futures=True)


def _assemble(rec, levels, problems, engines) -> FitResult:
    pred = np.full(rec.n, np.nan)
    train = np.zeros(rec.n, bool)
    valid = np.zeros(rec.n, bool)
    out_levels = []
    n_par = 0
    fx: dict = {}
    for lv, prob, eng in zip(levels, problems, engines):
        for blk, fo in zip(prob.blocks, prob.simulate(eng.params, rtol=1e-6)):
            pred[blk.index] = fo
            train[blk.index] = blk.train
            valid[blk.index] = blk.valid
        idx = np.concatenate([b.index for b in prob.blocks])
        n_vary = sum(1 for q in eng.params.values() if q.vary)
        n_par += n_vary
        m_tr, m_va = _scores(rec.f[idx], pred[idx], n_vary, train[idx], valid[idx])
        params = ({k: float(eng.si[k]) for k in spencer.LEVEL_PARAM_NAMES}
                  if prob.mode == "per_level" else {})
        warns = list(eng.warnings)
        if params and params["k1"] < 0:
            warns.append("k1 < 0: the fit trades static stiffness against k0 (unphysical below "
                          "the tested frequencies)")
        out_levels.append(LevelFit(lv.current_A, params, eng.stderr, eng.correlations, warns,
                                   m_tr["rmse_N"], m_tr["nrmse"], m_tr["r2"], m_va,
                                   int(len(idx)), eng.seconds, int(eng.nfev)))
        fx = prob.effect_values(eng.params)
    result = FitResult(problems[0].mode, out_levels, effects=fx)
    result.metrics, result.validation = _scores(rec.f, pred, n_par, train, valid)
    result.fitted_force, result.train_mask, result.validation_mask = pred, train, valid
    return result


def _scores(measured, predicted, n_params: int, train, valid) -> tuple[dict, dict]:
    """The scores on the training samples and on the held-out ones (none: {})."""
    held_out = metrics.score(measured, predicted, n_params, valid) if valid.any() else {}
    return metrics.score(measured, predicted, n_params, train), held_out


def _fit_global(rec, frac, effects, start, say, should_stop, unscored, quick: bool) -> FitResult:
    idx = np.arange(rec.n)
    prob = _level_problem(rec, idx, frac, "global", effects, unscored, fd.current_varies(rec))
    levels = fd.group_levels(rec)
    starts: list[dict] = []
    if not prob.fit_eta and len(levels) > 1:
        # per-level coarse fits give the current law's ends and the shared parameters
        say(0.02, "coarse per-level fits for the global start")
        moved = [0.0] * len(levels)

        def coarse_fit(k: int) -> dict:
            def report(fr, message):
                moved[k] = fr
                say(0.02 + 0.3 * sum(moved) / len(levels),
                    f"coarse level {k + 1}/{len(levels)}: {message}")
            sub = _level_problem(rec, levels[k].index, frac, "per_level", {}, unscored)
            return fit_problem(sub, _starts_for(sub, None)[:6], n_local=1,
                               decimate=max(2, _decimation(sub)), should_stop=should_stop,
                               polish_nfev=1, progress=report).si
        # two levels side by side (the compiled kernel releases the GIL); BLAS limited around
        # both, so that one level's exit cannot lift the other's limit
        with ThreadPoolExecutor(2) as pool, engine.single_thread_blas():
            level_si = list(pool.map(coarse_fit, range(len(levels))))
        lo, hi = level_si[0], level_si[-1]
        shared = {k: float(np.exp(np.mean([np.log(abs(s[k]) + 1e-300) for s in level_si])))
                  for k in ("k0", "beta", "gamma")}
        for pick in (lo, hi):        # the law's ends, the rest from the lowest or highest level
            g = {name: pick[name] for name in ("k0", "beta", "gamma", "k1", "x0")}
            for name in ("alpha", "c0", "c1"):
                g[f"{name}_lo"], g[f"{name}_hi"] = lo[name], hi[name]
            starts.append(g)
        starts.append({**starts[0], **shared})
    starts += _starts_for(prob, None)
    if start:
        starts.insert(0, {**starts[0], **start})
    # quick (a start for the diagnosis, which refits it on every training sample): the best
    # start's local fit alone, no convergence stage, no retries of the other starts when the
    # fit is poor (a start with effects missing always is), no standard errors
    eng = fit_problem(prob, starts, n_local=1 if quick else 2, decimate=_decimation(prob),
                      progress=lambda fr, msg: say(0.35 + 0.6 * fr, msg),
                      should_stop=should_stop, refine=not quick,
                      polish_nfev=1 if quick else None, stderr=not quick,
                      retry_poor=not quick)
    result = _assemble(rec, [fd.LevelData(float(np.median(rec.i)), [], idx)], [prob], [eng])
    result.global_params = glob = prob.spencer_object(eng.si)
    result.global_stderr = dict(eng.stderr)
    # per-level view of the global law: metrics on each level's samples
    result.levels = []
    pred, train, valid = result.fitted_force, result.train_mask, result.validation_mask
    n_vary = sum(1 for q in eng.params.values() if q.vary)
    for lv in levels:
        i = lv.index
        m_tr, m_va = _scores(rec.f[i], pred[i], n_vary, train[i], valid[i])
        result.levels.append(LevelFit(lv.current_A, glob.at(lv.current_A).to_dict(), {}, {}, [],
                                      m_tr["rmse_N"], m_tr["nrmse"], m_tr["r2"], m_va, int(len(i))))
    result.warnings = list(eng.warnings)
    return result
