"""The optimiser: multi-start on decimated data, local lmfit `least_squares`, full-data polish.

Stages (each cheap enough that no start needs hand tuning):
1. score every candidate start with one simulation of a decimated copy of the data;
2. fit the best few locally on the decimated copy (loose tolerance, few evaluations);
3. polish the winner on all samples;
4. if the polished fit is still poor, fit the remaining starts (the "global" stage) and keep the
   best.
"""
from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import lmfit
import numpy as np

from fits.estimation.parameters import block_state_params
from fits.estimation.problem import Problem
from sessions.signals import smooth_signal_noise


class FitCancelled(RuntimeError):
    """Raised inside a fit when `should_stop()` returned True."""


@dataclass
class EngineResult:
    params: lmfit.Parameters
    si: dict[str, float]
    stderr: dict[str, float]
    correlations: dict[str, dict[str, float]]
    warnings: list[str] = field(default_factory=list)
    nfev: int = 0
    seconds: float = 0.0


POOR_NRMSE = 0.05       # a polished fit worse than this triggers the extra starts
N_LOCAL = 3             # starts fitted locally on the decimated copy (best of each group first)
LOCAL_NFEV = 12         # evaluation budget per free parameter, coarse local fits
LOCAL_TOL = 1e-4        # coarse fits stop early; the polish refines
POLISH_NFEV = 5         # evaluation budget per free parameter, full-data polish
NOISE_STOP = 1.2        # a local fit within this factor of the force noise skips other groups
REFINE_NFEV = 40        # budget per free parameter to converge the best coarse fit tightly (15
                        # stopped short in a flat β–γ–k0 valley: 2.56 N instead of 2.27 N)


def _minimize(problem: Problem, params: lmfit.Parameters, *, max_nfev: int, rtol: float,
              tol: float, should_stop, on_eval: Callable[[float], None] | None = None
              ) -> lmfit.minimizer.MinimizerResult:
    """least_squares on `problem`. `on_eval(fraction)` hears every 5th evaluation how much
    of the evaluation budget (finite-difference Jacobians included) is spent: a bound, as the
    optimiser usually stops earlier, but it moves with the work."""
    counter = {"n": 0}
    n_var = sum(1 for q in params.values() if q.vary)
    budget = max(1, max_nfev * (n_var + 1))

    def fcn(p):
        counter["n"] += 1
        if counter["n"] % 5 == 0:
            if should_stop is not None and should_stop():
                raise FitCancelled("fit cancelled")
            if on_eval is not None:
                on_eval(min(1.0, counter["n"] / budget))
        return problem.residual(p, rtol=rtol)

    return least_squares(fcn, params, max_nfev=max_nfev, tol=tol)


def least_squares(fcn, params: lmfit.Parameters, *, max_nfev: int, tol: float, jac=None,
                  covariance: bool = True) -> lmfit.minimizer.MinimizerResult:
    """The one local optimiser of the fits and the diagnosis: lmfit's `least_squares` (trust
    region reflective, bounded, scaled by the Jacobian's columns). `jac`: a callable of the
    Parameters (e.g. `fits.estimation.jacobian.SharedJacobian` behind an adapter); default
    forward differences with a relative step larger than the integrator's tolerance, so the
    Jacobian is not solver noise. `covariance`: lmfit's standard errors at the end (a refit
    that needs none skips them)."""
    mini = lmfit.Minimizer(fcn, params, nan_policy="omit", calc_covar=covariance)
    kw = {"jac": jac} if jac is not None else {"diff_step": 3e-4}
    return mini.minimize(method="least_squares", max_nfev=max_nfev, ftol=tol, xtol=tol,
                         gtol=tol, x_scale="jac", **kw)


def fit_initial_state(residual: Callable[[float, float], np.ndarray],
                      starts: Sequence[Sequence[float]],
                      force_scale_N: float, workers=None) -> tuple[float, float] | None:
    """A block's initial state with the model held fixed: the state in `block_state_params`'
    units (the k0 spring's force in N within ± `force_scale_N`, z(0)/z_s) that minimises
    `residual(force, z)`, best of the `starts` (in those units), fitted in their coordinates
    q. Two numbers on one block take a few simulations of it; jointly with the model's, the
    optimiser walks them in small steps (a record cut mid-stroke: 60 iterations to reach
    3.2 N of a 1.0 N floor). `workers`: a map (a thread pool's) for the two difference
    columns, the same numbers in half the time."""
    from scipy.optimize import least_squares as scipy_least_squares
    params = block_state_params(0, force_scale_N)
    lo, hi = np.array([p.q_bounds for p in params]).T
    state = lambda q: tuple(p.from_q(v) for p, v in zip(params, q))
    best, best_cost = None, math.inf
    for start in starts:
        q0 = np.clip([p.to_q(v) for p, v in zip(params, start)], lo, hi)
        try:
            sol = scipy_least_squares(lambda q: residual(*state(q)), q0, bounds=(lo, hi),
                                      diff_step=1e-3, max_nfev=40, workers=workers)
        except ValueError:
            continue
        if sol.cost < best_cost:
            best, best_cost = sol.x, sol.cost
    return None if best is None else state(best)


def single_thread_blas():
    """Limit BLAS to one thread: the optimiser's SVDs of a tall Jacobian are ~30× slower when
    OpenBLAS threads compete on a loaded 2-core machine (measured 0.46 s vs 0.015 s)."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:          # optional: without it the fit is only slower under load
        return contextlib.nullcontext()
    return threadpool_limits(1, user_api="blas")


def fit_problem(problem: Problem, starts: list[dict], **kw) -> EngineResult:
    """Fit one problem from a list of SI starts; returns the best full-data fit."""
    with single_thread_blas():
        return _fit_problem(problem, starts, **kw)


def _fit_problem(problem: Problem, starts: list[dict], *, n_local: int | None = None,
                 progress: Callable[[float, str], None] | None = None,
                 should_stop: Callable[[], bool] | None = None, decimate: int = 1,
                 polish_nfev: int | None = None, refine: bool = True, stderr: bool = True,
                 retry_poor: bool = True) -> EngineResult:
    t_start = time.perf_counter()
    say = progress or (lambda f, m: None)
    n_local = N_LOCAL if n_local is None else n_local      # read here: a benchmark patches it
    coarse = problem.decimated(decimate)
    noise_floor = force_noise(problem) / problem.force_scale

    # 1. rank the starts by one simulation each.
    ranked = []
    for k, s in enumerate(starts):
        p = coarse.make_params(s)
        ranked.append((_mean_square(coarse.residual(p, rtol=1e-4)), k, p))
        if should_stop is not None and should_stop():
            raise FitCancelled("fit cancelled")
        say(0.09 * (k + 1) / len(starts), f"ranking start {k + 1} of {len(starts)}")
    ranked.sort(key=lambda r: r[0])
    ranked = _diversified(ranked, starts)
    n_par = sum(1 for q in ranked[0][2].values() if q.vary)      # the same for every start
    say(0.1, f"ranked {len(starts)} starts")
    # 2. local fits of the best few on the coarse copy.
    tried = []
    nfev = 0
    n_try = max(1, min(n_local, len(ranked)))

    def within(lo: float, hi: float, message: str):
        return lambda fr: say(lo + (hi - lo) * fr, message)

    def local(p, on_eval=None):          # a loose local fit on the coarse copy
        return _minimize(coarse, p, max_nfev=LOCAL_NFEV * (n_par + 1), rtol=1e-4, tol=LOCAL_TOL,
                         should_stop=should_stop, on_eval=on_eval)

    def polish(p, on_eval=None):         # a tight fit on all samples
        return _minimize(problem, p.copy(), max_nfev=polish_nfev or POLISH_NFEV * (n_par + 1),
                         rtol=1e-5, tol=1e-8, should_stop=should_stop, on_eval=on_eval)

    for j, (_, k, p) in enumerate(ranked[:n_local]):
        res = local(p, within(0.1 + 0.5 * j / n_try, 0.1 + 0.5 * (j + 1) / n_try,
                              f"local fit {j + 1} of {n_try}"))
        nfev += res.nfev
        tried.append((_mean_square(res.residual), k, res.params))
        say(0.1 + 0.5 * (j + 1) / n_try, f"local fit {j + 1} of {n_try}")
        if math.sqrt(tried[-1][0]) < NOISE_STOP * noise_floor:
            break          # at the noise level already: other basins cannot be much better
    tried.sort(key=lambda r: r[0])
    # converge the winner on the cheap copy, so the expensive polish only corrects for the
    # decimation (coarse stops at LOCAL_TOL; stderr from an unconverged fit would mislead)
    if refine and REFINE_NFEV and coarse is not problem:
        ref = _minimize(coarse, tried[0][2], max_nfev=REFINE_NFEV * (n_par + 1), rtol=1e-5,
                        tol=1e-8, should_stop=should_stop,
                        on_eval=within(0.6, 0.65, "converging the best start"))
        nfev += ref.nfev
        tried[0] = (_mean_square(ref.residual), tried[0][1], ref.params)
    # 3. polish the best on all samples.
    say(0.65, "polishing on all samples")
    best = polish(tried[0][2], within(0.65, 0.8, "polishing on all samples"))
    nfev += best.nfev
    best_cost = _mean_square(best.residual)
    # 4. global stage: remaining starts when the fit is poor.
    if retry_poor and math.sqrt(best_cost) > POOR_NRMSE and len(ranked) > n_local:
        say(0.8, "fit poor: trying the remaining starts")
        for _, _k, p in ranked[n_local:]:
            res = local(p)
            nfev += res.nfev
            if _mean_square(res.residual) < tried[0][0]:
                cand = polish(res.params)
                nfev += cand.nfev
                c = _mean_square(cand.residual)
                if c < best_cost:
                    best, best_cost = cand, c
    say(1.0, "fit done")
    return _summarise(problem, best, nfev, time.perf_counter() - t_start, stderr)


def _mean_square(residual: np.ndarray) -> float:
    return float(np.mean(residual * residual))


def force_noise(problem: Problem) -> float:
    """Robust white-noise σ of the measured force (N) over the problem's blocks
    (`sessions.signals.smooth_signal_noise`)."""
    return smooth_signal_noise(*(b.f for b in problem.blocks))


def _diversified(ranked, starts):
    """Reorder ranked starts: the best of each `_group` first (by cost), then the rest."""
    firsts, rest, seen = [], [], set()
    for item in ranked:
        grp = starts[item[1]].get("_group")
        g = ("start", item[1]) if grp is None else ("group", grp)
        (rest if g in seen else firsts).append(item)
        seen.add(g)
    return firsts + rest


def _summarise(problem: Problem, res, nfev: int, seconds: float,
               stderr_wanted: bool) -> EngineResult:
    p = res.params
    if res.covar is None and stderr_wanted:
        # lmfit gives no covariance when the evaluation budget ran out: take the Jacobian here
        _covariance_from_jacobian(res, _jacobian(problem, res))
    si = problem.si(p)
    stderr: dict[str, float] = {}
    corr: dict[str, dict[str, float]] = {}
    warns: list[str] = []
    for name, par in p.items():
        if not par.vary:
            continue
        label, se = problem.label(name), par.stderr
        stderr[label] = (float(se * problem.stderr_per_q(name, par.value, si["k1"]))
                         if se is not None and np.isfinite(se) else math.nan)
        if par.correl:
            corr[label] = {problem.label(o): float(c) for o, c in par.correl.items()}
    if res.covar is None and stderr_wanted:
        warns.append("covariance not available: parameters may be degenerate or at a bound")
    elif getattr(res, "_pinv_rank_deficient", False):
        warns.append("the Jacobian is rank deficient: some parameter combination is not "
                      "identified (standard errors from a pseudo-inverse)")
    seen = set()
    for a, row in corr.items():
        for b, c in row.items():
            if abs(c) > 0.98 and (b, a) not in seen and not (a.startswith("state") or
                                                           b.startswith("state")):
                seen.add((a, b))
                warns.append(f"{a} and {b} are degenerate (correlation {c:+.3f}): "
                             "only a combination of them is identified")
    for name, par in p.items():
        if par.vary and par.min is not None and par.max is not None and np.isfinite(par.min) \
                and (abs(par.value - par.min) < 1e-6 * max(1.0, abs(par.min)) or
                     abs(par.value - par.max) < 1e-6 * max(1.0, abs(par.max))) \
                and not problem.coordinate(name).is_state:
            warns.append(f"{problem.label(name)} is at a bound")
    # α, β, γ as well as the coordinates fitted (the warnings above are about the latter)
    derived_se, derived_corr = problem.model_errors(p, res.covar, list(res.var_names))
    stderr.update(derived_se)
    corr.update(derived_corr)
    return EngineResult(params=p, si=si, stderr=stderr, correlations=corr, warnings=warns,
                        nfev=nfev, seconds=seconds)


def _jacobian(problem: Problem, res) -> np.ndarray | None:
    """Forward-difference Jacobian of the residual in lmfit's (internal = external) values."""
    p = res.params.copy()
    r0 = problem.residual(p, rtol=1e-6)
    cols = []
    for name in res.var_names:
        par = p[name]
        x = par.value
        h = 1e-3 * max(1.0, abs(x))
        if par.max is not None and x + h > par.max:
            h = -h
        par.set(value=x + h)
        cols.append((problem.residual(p, rtol=1e-6) - r0) / h)
        par.set(value=x)
    res.residual = r0
    return np.column_stack(cols) if cols else None


def _covariance_from_jacobian(res, jac: np.ndarray | None) -> None:
    """Covariance by SVD pseudo-inverse when lmfit's plain inverse failed (singular JᵀJ)."""
    if jac is None or not np.all(np.isfinite(jac)):
        return
    u, sv, vt = np.linalg.svd(np.asarray(jac), full_matrices=False)
    if sv.size == 0 or sv[0] <= 0:
        return
    keep = sv > sv[0] * 1e-10
    inv = (vt[keep].T / sv[keep] ** 2) @ vt[keep]
    dof = max(1, len(res.residual) - len(res.var_names))
    res.covar = cov = inv * float(np.sum(res.residual ** 2)) / dof
    res._pinv_rank_deficient = bool(not keep.all())
    sd = np.sqrt(np.clip(np.diag(cov), 0, None))
    for k, name in enumerate(res.var_names):
        par = res.params[name]
        par.stderr = float(sd[k])
        par.correl = {other: float(cov[k, j] / (sd[k] * sd[j]))
                      for j, other in enumerate(res.var_names)
                      if j != k and sd[k] > 0 and sd[j] > 0}
