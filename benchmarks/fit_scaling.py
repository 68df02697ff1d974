"""How fit preparation, the fit and `cycle_starts` grow with the record: 0.1, 1 and 10 M samples.

    python -m benchmarks fit_scaling            # 0.1, 1 and 10 M samples (several minutes)
    python -m benchmarks.fit_scaling 0.1 1      # chosen sizes, in millions of samples

The record: the simulated rig's damper (fits.spencer.parameters.sim_rig_damper) at 0 A then 1 A (two
levels, two segments), 2 Hz ± 10 mm sampled at 1 kHz, 2 N force noise.

- cycle_starts: `fits.estimation.data.cycle_starts` on the whole velocity; the baseline is the old
  algorithm (kept here as `cycle_starts_quadratic`), which searched the rest of the record
  afresh for every cycle, at 0.1 and 1 M only (10 M would take hours).
- preparation: what `fits.estimation.fit.fit` does before its optimiser starts (record, conditioning,
  settle mask, levels, blocks, held-out cycles, starts, decimation), once with the new
  `cycle_starts` and, at 0.1 and 1 M, with the old one.
- fit: the whole `fits.estimation.fit.fit(parallel=False)` with a reduced budget (one local start, no
  coarse refinement, a full-data polish of one evaluation per free parameter, no covariance
  Jacobian when the polish stops on its budget), because the
  full-data stages dominate and each is a simulation of every sample; it prints the number of
  model evaluations and the time of one simulation of the whole record as the fit runs it
  (every step ending on a sample, rtol 1e-5), the unit the full-data stages are made of.
"""
from __future__ import annotations

import sys
import time
from contextlib import contextmanager

import numpy as np
import pandas as pd

SIZES_M = (0.1, 1.0, 10.0)
BASELINE_MAX_M = 1.0
RATE_HZ = 1000.0


def cycle_starts_quadratic(v: np.ndarray, hysteresis: float = 0.1) -> np.ndarray:
    """The old `cycle_starts` (quadratic: each cycle searched the rest of the record)."""
    v = np.asarray(v, dtype=float)
    h = hysteresis * float(np.percentile(np.abs(v), 99)) if v.size else 0.0
    if v.size < 3 or h <= 0:
        return np.zeros(0, dtype=np.int64)
    starts = []
    k, n = 0, v.size
    while k < n:
        low = np.flatnonzero(v[k:] < -h)
        if low.size == 0:
            break
        k_low = k + int(low[0])
        high = np.flatnonzero(v[k_low:] > h)
        if high.size == 0:
            break
        k_high = k_low + int(high[0])
        neg = np.flatnonzero(v[k_low:k_high] < 0.0)
        starts.append(k_low + int(neg[-1]) + 1)
        k = k_high
    return np.asarray(starts, dtype=np.int64)


def session(n: int, seed: int = 0) -> pd.DataFrame:
    """Two consecutive segments (0 A, 1 A) of a 2 Hz ± 10 mm stroke, `n` samples in all."""
    from fits.spencer import parameters as spencer

    rng = np.random.default_rng(seed)
    t = np.arange(n) / RATE_HZ
    x = 0.01 * np.sin(2 * np.pi * 2.0 * t)
    v = 0.01 * 2 * np.pi * 2.0 * np.cos(2 * np.pi * 2.0 * t)
    seg = (np.arange(n) >= n // 2).astype(np.int32)
    cur = seg.astype(float)
    force = spencer.simulate(t, x, v, cur, spencer.sim_rig_damper(),
                             **spencer.SIMULATION_MODE).force_N
    return pd.DataFrame({"time_s": t, "displacement_m": x + rng.normal(0, 2e-6, n),
                         "velocity_m_s": v + rng.normal(0, 2e-4, n),
                         "force_N": force + rng.normal(0, 2.0, n), "current_A": cur,
                         "segment": seg})


def prepare(samples: pd.DataFrame) -> list:
    """The steps of `fits.estimation.fit.fit` (per level) before the optimiser: its preparation."""
    from fits.estimation import data as fd
    from fits.estimation import fit as F

    rec = fd.record_from_samples(samples)
    fd.current_varies(rec)
    unscored = fd.unscored_mask(rec, {})
    problems = []
    for lv in fd.group_levels(rec):
        prob = F._level_problem(rec, lv.index, 0.2, "per_level", {}, unscored)
        F._starts_for(prob, None)
        F._decimation(prob)
        problems.append(prob)
    return problems


@contextmanager
def old_cycle_starts():
    from fits.estimation import data as fd

    new = fd.cycle_starts
    fd.cycle_starts = cycle_starts_quadratic
    try:
        yield
    finally:
        fd.cycle_starts = new


@contextmanager
def reduced_budget():
    from fits.estimation import engine as E

    saved = E.N_LOCAL, E.REFINE_NFEV, E.POLISH_NFEV, E._jacobian
    E.N_LOCAL, E.REFINE_NFEV, E.POLISH_NFEV = 1, 0, 1
    E._jacobian = lambda problem, res: None          # no standard errors: not timed here
    try:
        yield
    finally:
        E.N_LOCAL, E.REFINE_NFEV, E.POLISH_NFEV, E._jacobian = saved


def one_simulation(samples: pd.DataFrame):
    from fits.spencer import parameters as spencer

    return spencer.simulate(samples["time_s"], samples["displacement_m"],
                            samples["velocity_m_s"], samples["current_A"],
                            spencer.sim_rig_damper(), rtol=1e-5)


def _timed(fn, *args):
    t0 = time.perf_counter()
    out = fn(*args)
    return time.perf_counter() - t0, out


def main(sizes_m=SIZES_M) -> dict:
    from fits.estimation import data as fd
    from fits.estimation.fit import fit

    print(f"record: 2 levels (0 A, 1 A), 2 Hz ± 10 mm at {RATE_HZ:g} Hz; fit budget reduced "
          "(1 local start, no coarse refinement, polish 1 evaluation per free parameter, no "
          "covariance Jacobian)")
    print(f"{'samples':>10} {'cycle_starts':>13} {'old':>9} {'ratio':>7} {'preparation':>12} "
          f"{'old':>9} {'ratio':>7} {'fit':>9} {'evals':>6} {'1 simulation':>12}")
    warm = session(20_000)
    with reduced_budget():
        fit(warm, parallel=False)                 # numba kernels compiled before timing
    rows = {}
    for size in sizes_m:
        n = int(round(size * 1e6))
        df = session(n)
        v = df["velocity_m_s"].to_numpy()
        t_new, starts = _timed(fd.cycle_starts, v)
        t_prep, _ = _timed(prepare, df)
        t_old = t_prep_old = None
        if size <= BASELINE_MAX_M:
            t_old, old = _timed(cycle_starts_quadratic, v)
            assert np.array_equal(old, starts), "the linear cycle_starts differs from the old one"
            with old_cycle_starts():
                t_prep_old, _ = _timed(prepare, df)
        with reduced_budget():
            t_fit, res = _timed(lambda d: fit(d, parallel=False), df)
        evals = sum(lv.n_evaluations for lv in res.levels)
        t_sim, _ = _timed(one_simulation, df)
        rows[size] = {"samples": n, "cycles": int(len(starts)), "cycle_starts_s": t_new,
                      "cycle_starts_old_s": t_old, "prepare_s": t_prep,
                      "prepare_old_s": t_prep_old, "fit_s": t_fit, "evaluations": evals,
                      "simulation_s": t_sim}

        def fmt(x):
            return f"{x:9.3f}" if x is not None else f"{'-':>9}"

        def ratio(a, b):
            return f"{b / a:7.0f}" if b is not None else f"{'-':>7}"
        print(f"{n:>10} {t_new:13.4f} {fmt(t_old)} {ratio(t_new, t_old)} {t_prep:12.3f} "
              f"{fmt(t_prep_old)} {ratio(t_prep, t_prep_old)} {t_fit:9.1f} {evals:6d} "
              f"{t_sim:12.3f}", flush=True)
    print("times in seconds; 'evals' counts model simulations of the fit (coarse ones are of a "
          "~3000-sample decimated copy, so only the full-data ones grow with the record)")
    return rows


if __name__ == "__main__":
    main(tuple(float(a) for a in sys.argv[1:]) or SIZES_M)
