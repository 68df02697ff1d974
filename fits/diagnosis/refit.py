"""A diagnosis refit: the model's Spencer numbers (in the fit's knee coordinates), the blocks'
initial states and the named effects' numbers fitted on the training samples through the
engine's `least_squares` with a shared Jacobian (`fits.estimation.jacobian`)."""
from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import lmfit
import numpy as np

from fits.diagnosis.data import DiagnosisData, block_force, simulate_force
from fits.estimation.engine import fit_initial_state, least_squares, single_thread_blas
from fits.estimation.jacobian import BudgetSpent, Evaluations, SharedJacobian
from fits.estimation.parameters import (
    KNEE,
    SEP,
    YIELD,
    Z_S,
    FreeParam,
    block_state_params,
    knee_of,
    positive,
    spencer_from_knee,
)
from fits.estimation.problem import BAD_RESIDUAL
from fits.model.damper import DamperModel
from fits.model.effects import get_effect
from fits.spencer.parameters import SpencerLevel, SpencerParams

THREADS = 2
FTOL = 1e-5                         # a refit stops when an iterate gains less of the cost
TRUST_BOX = 3.0                     # half-width of a refit call's box, in steps (see _solve)
MAX_RECENTRES = 8
OFFSET = "f0"                       # the Spencer spring's force offset −k1·x0, as in the engine


def _pos(name, value, lo=1e-3, hi=1e20):
    # wide: the fit's c0, c1, k0 can sit decades from the loop's scale
    return positive(name, value, lower=lo, upper=hi)


def _level_ends(model: DamperModel) -> list[str]:
    s = model.spencer
    if isinstance(s, SpencerParams | SpencerLevel):
        return [""]
    return [f"_L{k}" for k in range(len(s.levels))]


def knee_values(model: DamperModel) -> dict[str, float]:
    """The model's Bouc-Wen part in the fit's knee coordinates
    (`fits.estimation.parameters.YIELD`, `Z_S`, `KNEE`), and its spring's force offset
    `OFFSET` = −k1·x0; a current law's yield force has an intercept `yield_N_a` and a slope
    `yield_N_b` (N/A)."""
    vals = model.spencer_values()
    out = {}
    for end in _level_ends(model):
        out[OFFSET + end] = -vals["k1" + end] * vals["x0" + end]
        z_s, knee = knee_of(vals["beta" + end], vals["gamma" + end], vals["A" + end],
                            vals["n" + end])
        out[Z_S + end], out[KNEE + end] = z_s, knee
        if isinstance(model.spencer, SpencerParams):
            out[YIELD + "_a"], out[YIELD + "_b"] = vals["alpha_a"] * z_s, vals["alpha_b"] * z_s
        else:
            out[YIELD + end] = vals["alpha" + end] * z_s
    return out


def spring_from_offset(values: dict[str, float]) -> dict[str, float]:
    """`values` with each spring offset `OFFSET` = −k1·x0 turned into x0 (a refit frees k1 with
    its offset, so k1 is among `values`); k1 is kept at least 1e-9 N/m from zero, where only
    k1·x0 matters."""
    out = {k: v for k, v in values.items() if not k.startswith(OFFSET)}
    for key, f0 in values.items():
        if key.startswith(OFFSET):
            end = key[len(OFFSET):]
            k1 = out["k1" + end]
            if abs(k1) < 1e-9:
                k1 = out["k1" + end] = 1e-9 if k1 >= 0 else -1e-9
            out["x0" + end] = -f0 / k1
    return out


def spencer_free_params(model: DamperModel) -> list[FreeParam]:
    """Spencer numbers a refit frees, the Bouc-Wen part in knee coordinates and the spring as
    k1 and its offset (`knee_values`; `_Objective.model` turns them back). A and n stay fixed
    (the Bouc-Wen scale redundancy); β, γ > 0 keeps z bounded, at the price of excluding the
    rarely fitted β < 0 loops. The offset, not x0, is fitted, as in the fitting engine: with
    x0 a small k1 moves the offset by k1·x0 (generator B's current-lag seed 1 ended at
    k1 = −8.8 N/m, x0 = −3.6 m, 1.22 N above what its data allow held out)."""
    vals = {**model.spencer_values(), **knee_values(model)}
    law = isinstance(model.spencer, SpencerParams)
    out: list[FreeParam] = []
    for end in _level_ends(model):
        c0, c1 = ("c0a", "c1a") if law else ("c0" + end, "c1" + end)
        y = YIELD + ("_a" if law else end)
        out += [_pos(y, vals[y], 1e-6, 1e9), _pos(c0, vals[c0]), _pos(c1, vals[c1]),
                _pos("k0" + end, vals["k0" + end]), _pos(Z_S + end, vals[Z_S + end], 1e-12, 10.0),
                _pos(KNEE + end, vals[KNEE + end], 1e-30, 1e30)]
        if law:       # the current law's slopes
            for name, ref in ((YIELD + "_b", YIELD + "_a"), ("c0b", "c0a"), ("c1b", "c1a")):
                sc = max(abs(vals[name]), 0.05 * abs(vals[ref]), 1e-6)
                out.append(FreeParam(name, -1e12, 1e12, False, sc))
        out.append(FreeParam("k1" + end, -1e9, 1e9, False, max(abs(vals["k1" + end]), 100.0)))
        out.append(FreeParam(OFFSET + end, -1e9, 1e9, False, max(abs(vals[OFFSET + end]), 1.0)))
    if law and math.isfinite(model.spencer.eta):
        out.append(_pos("eta", vals["eta"], 1.0, 1e5))
    return out


def state_free_params(data: DiagnosisData) -> list[FreeParam]:
    """Every block's initial state (`fits.estimation.parameters.block_state_params`), in
    block order."""
    return [p for b in range(len(data.blocks))
            for p in block_state_params(b, data.force_scale_N)]


#: a block's initial state is fitted on the stretch where it still shows: this many of the
#: Spencer model's slowest memory time (c0 + c1)/k0 (the internal displacement y forgets its
#: start at that rate; z within a stroke), between `STATE_WINDOW_S`. A k0 near zero never
#: forgets, but then the state's k0·Δy is a constant force, as well placed on the first 20 s
#: as on the whole block; the refit frees the states with the rest anyway
STATE_MEMORY_TIMES = 5.0
STATE_WINDOW_S = (2.0, 20.0)


def state_window(data: DiagnosisData, model: DamperModel, block: int) -> int:
    """How many of the block's first samples its initial state moves (`STATE_MEMORY_TIMES`)."""
    lo, hi = data.blocks[block]
    u = data.current_A[lo:hi]
    levels = [model.spencer.at(float(c)) for c in (u.min(), u.max(), u[0])]
    memory_s = max((p.c0 + p.c1) / max(p.k0, 1e-12) for p in levels)
    span_s = min(max(STATE_MEMORY_TIMES * memory_s, STATE_WINDOW_S[0]), STATE_WINDOW_S[1])
    return min(int(np.searchsorted(data.time_s[lo:hi], data.time_s[lo] + span_s)) + 1, hi - lo)


def fitted_states(data: DiagnosisData, model: DamperModel,
                  on_block: Callable[[int], None] | None = None) -> np.ndarray:
    """Each block's initial state with `model` held fixed, from rest, fitted on the block's
    first samples (`state_window`): where a refit without given states starts them
    (`fits.estimation.engine.fit_initial_state`, its two difference columns side by side in
    threads). `on_block(b)` after each simulation of block b."""
    out = np.zeros((len(data.blocks), 2))
    tick = on_block or (lambda b: None)

    def residual(b: int, state, tr: np.ndarray, measured: np.ndarray) -> np.ndarray:
        force = block_force(model, data, b, state, head=len(tr))
        tick(b)
        return force[tr] - measured
    with ThreadPoolExecutor(THREADS) as threads:
        for b, (lo, hi) in enumerate(data.blocks):
            n = state_window(data, model, b)
            tr = data.train[lo:lo + n]
            if not tr.any():              # the window is all held out or unscored
                tr = data.train[lo:hi]
            if tr.any():
                measured = data.force_N[lo:lo + len(tr)][tr]
                state = fit_initial_state(lambda *s, b=b, tr=tr, measured=measured: residual(
                    b, s, tr, measured), [(0.0, 0.0)], data.force_scale_N, threads.map)
                if state is not None:
                    out[b] = state
    return out


def effect_free_params(name: str, magnitude_only: bool = False,
                       polish: bool = False) -> list[FreeParam]:
    """The effect's fitted parameters (`magnitude_only`: its magnitudes; `polish`: its
    `polished` ones too)."""
    eff = get_effect(name)
    freed = eff.magnitude_names() if magnitude_only else \
        eff.fitted + (eff.polished if polish else ())
    return [FreeParam(f"{name}{SEP}{p.name}", p.lower, p.upper, p.log,
                      1.0 if p.log else (p.upper - p.lower) / 20.0)
            for p in eff.params if p.name in freed]


# ------------------------------------------------------------------------------ optimiser


@dataclass
class RefitResult:
    model: DamperModel
    force_N: np.ndarray              # model force over the whole record
    rss_train: float
    n_params: int
    jacobian: np.ndarray | None      # the last (max_iter=0: differences at the start)
    seconds: float
    states: np.ndarray               # the blocks' initial states (`simulate_force`)


class _Objective:
    """The training residual of `template` with `params` moved to q; the blocks' initial
    states are among them (contiguous, from `state_start`) or fixed at `states`."""

    def __init__(self, data: DiagnosisData, template: DamperModel, params: list[FreeParam],
                 states: np.ndarray):
        self.data, self.template, self.params, self.states0 = data, template, params, states
        self.state_start = next((j for j, p in enumerate(params) if p.is_state), None)
        self.force_range = data.force_scale_N
        self.fixed = template.spencer_values()        # A and n of the knee coordinates

    def model(self, q: np.ndarray) -> DamperModel:
        """The template at q, the knee coordinates turned back into α, β, γ and the offset
        into x0."""
        return self.template.with_values(spring_from_offset(spencer_from_knee(
            {p.name: p.from_q(float(v)) for p, v in zip(self.params, q) if not p.is_state},
            self.fixed)))

    def states(self, q: np.ndarray) -> np.ndarray:
        if self.state_start is None:
            return self.states0
        j, n = self.state_start, self.states0.size
        return np.array([p.from_q(float(v)) for p, v in zip(self.params[j:j + n], q[j:j + n])]
                        ).reshape(self.states0.shape)

    def _clipped(self, error: np.ndarray) -> np.ndarray:
        # a diverged simulation scores at most BAD_RESIDUAL force ranges per sample, as in
        # the fit (its squares would overflow the optimiser's cost)
        bound = BAD_RESIDUAL * self.force_range
        return np.clip(error, -bound, bound)

    def residual_and_force(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        force = simulate_force(self.model(q), self.data, self.states(q))
        tr = self.data.train
        return self._clipped(force[tr] - self.data.force_N[tr]), force

    def block_residual(self, q: np.ndarray, block: int) -> np.ndarray:
        lo, hi = self.data.blocks[block]
        tr = self.data.train[lo:hi]
        force = block_force(self.model(q), self.data, block, self.states(q)[block])
        return self._clipped(force[tr] - self.data.force_N[lo:hi][tr])

    def local_columns(self) -> dict:
        """A block's state moves only that block's residual (`SharedJacobian`'s `local`)."""
        if self.state_start is None:
            return {}
        return {self.state_start + 2 * b + k: (rows, lambda q, b=b: self.block_residual(q, b))
                for b, rows in enumerate(self.data.train_rows()) for k in range(2)}


def _solve(obj: _Objective, q0: np.ndarray, *, max_iter: int, frozen: np.ndarray | None,
           full_every: int, pool: ThreadPoolExecutor, should_stop, on_iter, on_cost=None,
           on_eval=None):
    """The engine's least-squares call on the training residual in the coordinates q, with
    the shared Jacobian (`fits.estimation.jacobian`): frozen columns, Broyden updates between
    full differences every `full_every` iterates, at most `max_iter` iterates.

    Each call is confined to a box around its start (a factor e^TRUST_BOX of a log parameter,
    3·TRUST_BOX scale units of a linear one), and called again around its end when it ended
    on the box's edge: long refits still travel, but no first step lands decades away, where
    the stiff integration crawls. A fit that stops on a Broyden-updated Jacobian is checked
    from its end with a fresh one (a rough Jacobian can point nowhere). Returns (q, force,
    rss, J) of the best point evaluated. `on_cost(k, cost)` hears the lowest cost so far after
    each iterate k; `on_eval()` each simulation of the whole record (also from the threads that
    difference the columns)."""
    lo = np.array([p.q_bounds[0] for p in obj.params])
    hi = np.array([p.q_bounds[1] for p in obj.params])
    half = TRUST_BOX * np.array([1.0 if p.log else 3.0 for p in obj.params])
    q = np.clip(np.asarray(q0, float), lo, hi)

    def residual_and_force(q: np.ndarray):
        out = obj.residual_and_force(q)
        if on_eval is not None:
            on_eval()
        return out
    evals = Evaluations(residual_and_force)
    # effect magnitudes and initial states: a step of 1 % of their scale (free play must
    # clear the LVDT's LSB)
    steps = [1e-2 if SEP in p.name else 1e-3 for p in obj.params]

    def iterated(k: int) -> None:
        if on_iter is not None:
            on_iter(k)
        if on_cost is not None:
            on_cost(k, evals.best[0])
    jac = SharedJacobian(evals, steps, hi, frozen=frozen, full_every=full_every,
                         max_iter=max(max_iter, 1), pool=pool, on_iter=iterated,
                         local=obj.local_columns())
    evals(q)                            # the start always counts, even when stopped at once
    if max_iter <= 0:
        jac(q)
    else:
        names = [p.name for p in obj.params]

        def vector(pars) -> np.ndarray:
            return np.array([pars[n].value for n in names])

        def residual(pars) -> np.ndarray:
            if should_stop is not None and should_stop():
                raise BudgetSpent
            return evals.at(vector(pars))

        for _call in range(MAX_RECENTRES):
            box_lo, box_hi = np.maximum(lo, q - half), np.minimum(hi, q + half)
            pars = lmfit.Parameters()
            for n, v, a, b in zip(names, q, box_lo, box_hi):
                pars.add(n, value=float(v), min=float(a), max=float(b))
            try:
                least_squares(residual, pars, max_nfev=10 * max_iter + 10, tol=FTOL,
                              jac=lambda p: jac(vector(p)), covariance=False)
            except BudgetSpent:
                break
            q = evals.best[1]
            edge = (np.isclose(q, box_lo, rtol=0, atol=1e-9) & (box_lo > lo)) | \
                   (np.isclose(q, box_hi, rtol=0, atol=1e-9) & (box_hi < hi))
            if edge.any():
                continue                # still going somewhere: a new box around its end
            if jac.fresh or not jac.live:
                break
            jac.difference_next()
    cost, q, force = evals.best
    return q, force, cost, jac.J


def refit(data: DiagnosisData, model: DamperModel, *, states: np.ndarray | None = None,
          effects_to_fit: Iterable[str] = (), fit_spencer: bool = True, max_iter: int = 30,
          frozen_spencer: np.ndarray | None = None,
          magnitude_only: Iterable[str] = (), polish: Iterable[str] = (),
          full_every: int = 3, pool=None,
          should_stop=None, on_iter: Callable[[int], None] | None = None,
          on_cost: Callable[[int, float], None] | None = None,
          on_eval: Callable[[], None] | None = None,
          on_state: Callable[[int], None] | None = None) -> RefitResult:
    """Refit `model`'s Spencer numbers, the blocks' initial states (from `states`, else from
    `fitted_states`) and the named effects' numbers on the training samples.

    Effects named but absent from `model` are added at their defaults (zero magnitude).
    Effects in `magnitude_only` free only their magnitude (their shape parameters have no
    gradient while the magnitude is zero, so a first pass moves the magnitude alone).
    Effects in `polish` free their `polished` parameters too.
    `on_iter(k)` after each iterate k, `on_cost(k, cost)` with the lowest training cost so far
    (`fits.diagnosis.race`), `on_eval()` after each simulation, `on_state(b)` after each simulation of
    block b while its initial state is fitted (without `states`)."""
    tic = time.perf_counter()
    template = model
    for name in effects_to_fit:
        if name not in template.effects:
            template = template.with_values({f"{name}{SEP}{p.name}": p.default
                                             for p in get_effect(name).params})
    if states is None:
        states = fitted_states(data, template, on_state) if fit_spencer \
            else np.zeros((len(data.blocks), 2))
    states = np.asarray(states, dtype=float)
    params = spencer_free_params(template) + state_free_params(data) if fit_spencer else []
    n_sp = len(params)
    for name in template.effects:
        params += effect_free_params(name, name in set(magnitude_only), name in set(polish))
    obj = _Objective(data, template, params, states)
    vals = {**template.flat_values(), **knee_values(template)}
    vals.update({p.name: v for p, v in zip(state_free_params(data), states.ravel())})
    q0 = np.array([p.to_q(vals[p.name]) for p in params])
    frozen = None
    if frozen_spencer is not None:
        frozen = np.full((data.n_train, len(params)), np.nan)
        frozen[:, :n_sp] = frozen_spencer[:, :n_sp]
    with contextlib.ExitStack() as own:
        if pool is None:
            # a refit of its own: one BLAS thread (the limit is process-wide, so callers that
            # run refits side by side set it once around them: `rank_effects`)
            pool = own.enter_context(ThreadPoolExecutor(THREADS))
            own.enter_context(single_thread_blas())
        q, f, rss, J = _solve(obj, q0, max_iter=max_iter, frozen=frozen, full_every=full_every,
                              pool=pool, should_stop=should_stop, on_iter=on_iter,
                              on_cost=on_cost, on_eval=on_eval)
    return RefitResult(obj.model(q), f, rss, len(params), J, time.perf_counter() - tic,
                       obj.states(q))
