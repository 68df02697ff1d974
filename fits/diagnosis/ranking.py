"""Diagnosis: which physical effect is the fitted model missing? Rank, decide, add, iterate.

    diag = Diagnosis.start(samples)                 # base fit (or Diagnosis.start(samples, base=model))
    ranking = diag.rank()                           # every catalogue effect, best first
    ranking.verdict                                 # effect name, or None: "no missing effect found"
    diag.add(ranking.verdict)                       # refit with it; diag.history records the fall

How a candidate is judged. The record is split per segment: the last `holdout_fraction` of each
segment is held out (simulated with the state carried through, never fitted). For each effect
the augmented model (base + effect) is refitted on the training part, warm-started from the base
with the effect at zero magnitude. So that extra parameters never win by overfitting or by
mere extra optimisation, every candidate is compared with a *reference*: the base refitted with
the same optimiser and the same effort but no effect. The verdict rule:

    significant  ⇔  ΔBIC = BIC(candidate) − BIC(reference) < −10   (on the training samples)
                    AND validation RMSE falls by more than 5 % against the reference;
    verdict      =  the significant candidate with the lowest validation RMSE (of those within
                    1 % of it, the lowest ΔBIC), else None.

Speed: each candidate's refit is the engine's least-squares call (`fits.estimation.engine`)
with a shared Jacobian (`fits.estimation.jacobian`): the columns of the Spencer parameters are
those of the base fit (computed once, shared by all candidates) and only the effect's own
columns are recomputed each iteration; residuals are always exact. Finite-difference columns
run in threads (the compiled kernel releases the GIL). `add()` then refits with full
Jacobians, so the error reported in the history is that of a proper fit.
"""
from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field, replace

import lmfit
import numpy as np
import pandas as pd

from fits.estimation import data as fd
from fits.estimation import metrics
from fits.estimation.engine import fit_initial_state, least_squares, single_thread_blas
from fits.estimation.fit import fit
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
    state_offset,
)
from fits.estimation.problem import BAD_RESIDUAL, SIMULATION_FAILURES
from fits.model.damper import DamperModel
from fits.model.effects import EFFECTS, get_effect
from fits.spencer.parameters import CurrentTable, SpencerLevel, SpencerParams
from sessions.signals import derivative

BIC_THRESHOLD = -10.0
MIN_VALIDATION_GAIN = 0.05          # relative fall of the validation RMSE
#: a candidate which the data want (ΔBIC) and whose held-out gain is above this but short of
#: the rule may get a fresh multi-start fit (see `rank_effects`): a stalled local fit still
#: gains a little held out, an effect that is not there gains nothing (clean sessions: 0.1 %),
#: and the fresh fit costs more than the rest of the ranking
FRESH_START_GAIN = 0.01
#: significant candidates whose held-out errors are within this fraction of the best are
#: told apart by ΔBIC instead
VALIDATION_TIE = 0.01
HOLDOUT_FRACTION = 0.25
THREADS = 2
FTOL = 1e-5                         # a refit stops when an iterate gains less of the cost
TRUST_BOX = 3.0                     # half-width of a refit call's box, in steps (see _solve)
MAX_RECENTRES = 8
MIN_TRAIN_SAMPLES = 200             # scored training samples: ~10× the model's parameters
MIN_VALID_SAMPLES = 20              # held-out samples the candidates are judged on
#: scored samples the fitting engine's multi-start sees when it supplies a start (the last
#: whole cycles of every segment): a start only has to land in the right valley, and the
#: diagnosis's own refit on every training sample finishes it
START_SAMPLE_BUDGET = 30_000
#: iterations of add()'s cold start (Broyden updates between full Jacobians): from the
#: loops' rough model it has far to go, but each iteration is cheap
COLD_ITER = 60

# ------------------------------------------------------------------------------------- data


@dataclass
class DiagnosisData:
    """A session's recorded channels, prepared once by the estimation's rules
    (`fits.estimation.data`: blocks, unscored samples, held-out cycles, the model input). Each
    block starts from a fitted state, as in the fit (`state_free_params`)."""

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

    @property
    def n_train(self) -> int:
        return int(self.train.sum())

    @property
    def force_scale_N(self) -> float:
        """The training force's range: the scale of the blocks' initial spring forces."""
        return max(float(np.ptp(self.force_N[self.train])), 1e-6)

    def train_rows(self) -> list[slice]:
        """Where each block's training samples sit in the training residual (blocks in
        order)."""
        ends = np.cumsum([int(self.train[lo:hi].sum()) for lo, hi in self.blocks])
        return [slice(int(e - n), int(e)) for e, n in zip(ends, np.diff(ends, prepend=0))]

    @classmethod
    def from_samples(cls, samples: pd.DataFrame, *, metadata: dict | None = None,
                     holdout_fraction: float = HOLDOUT_FRACTION,
                     score_steps: bool = True) -> DiagnosisData:
        """`score_steps`: score the transients an import flags after a current step inside one
        recording (the current's rise and the first partial cycle): the model carries its
        state across the step, and a field or current lag shows nowhere else. Off for a
        per-level base, which has no field lag."""
        rec = fd.record_from_samples(samples, metadata)
        all_idx = np.arange(rec.n)
        blocks = fd.blocks_of(rec, all_idx)
        a = np.empty_like(rec.v)
        for lo, hi in blocks:
            a[lo:hi] = derivative(rec.t[lo:hi], rec.v[lo:hi], order=1, window_s=0.03) \
                if hi - lo > 8 else 0.0
        scored = ~fd.unscored_mask(rec, metadata, score_step_transients=score_steps,
                                   blocks=blocks)
        valid = fd.held_out_mask(rec, all_idx, blocks, holdout_fraction, scored)
        return cls(rec.t, rec.x, rec.v, rec.i, a, rec.f, rec.seg,
                   blocks, scored, scored & ~valid, valid)


def check_diagnosable(samples: pd.DataFrame, metadata: dict | None = None,
                      holdout_fraction: float = HOLDOUT_FRACTION) -> DiagnosisData:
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
    out = np.empty_like(data.force_N)
    for b, (lo, hi) in enumerate(data.blocks):
        out[lo:hi] = block_force(model, data, b, None if states is None else states[b])
    return out


def block_force(model: DamperModel, data: DiagnosisData, block: int,
                state: Sequence[float] | None = None) -> np.ndarray:
    """Model force over one block; a simulation that fails (parameters where the integrator
    divides by zero or overflows) scores as zero force, as a diverged one does."""
    out = block_output(model, data, block, state)
    if out is None:
        lo, hi = data.blocks[block]
        return np.zeros(hi - lo)
    return np.where(np.isfinite(out.force_N), out.force_N, 0.0)


def block_output(model: DamperModel, data: DiagnosisData, block: int,
                 state: Sequence[float] | None = None):
    """The model's output over one block from `state` (None: at rest), or None when the
    simulation fails."""
    lo, hi = data.blocks[block]
    sl = slice(lo, hi)
    initial = (0.0, 0.0) if state is None else state_offset(
        model.spencer.at(float(data.current_A[lo])), float(state[0]), float(state[1]))
    try:
        out, _ = model.simulate(data.time_s[sl], data.displacement_m[sl],
                                data.velocity_m_s[sl], data.current_A[sl],
                                acceleration_m_s2=data.acceleration_m_s2[sl],
                                initial_state=initial, components=False)
    except SIMULATION_FAILURES:
        return None
    return out


# ------------------------------------------------------------------------ free parameters


def _pos(name, value, lo=1e-3, hi=1e20):
    # wide: the fit's c0, c1, k0 can sit decades from the loop's scale (clipping them to a
    # narrower box ruined generator B's phase-lead base)
    return positive(name, value, lower=lo, upper=hi)


def _level_ends(model: DamperModel) -> list[str]:
    s = model.spencer
    if isinstance(s, SpencerParams | SpencerLevel):
        return [""]
    return [f"_L{k}" for k in range(len(s.levels))]


def knee_values(model: DamperModel) -> dict[str, float]:
    """The model's Bouc-Wen part in the fit's knee coordinates
    (`fits.estimation.parameters.YIELD`, `Z_S`, `KNEE`); a current law's yield force has an
    intercept `yield_N_a` and a slope `yield_N_b` (N/A)."""
    vals = model.spencer_values()
    out = {}
    for end in _level_ends(model):
        z_s, knee = knee_of(vals["beta" + end], vals["gamma" + end], vals["A" + end],
                            vals["n" + end])
        out[Z_S + end], out[KNEE + end] = z_s, knee
        if isinstance(model.spencer, SpencerParams):
            out[YIELD + "_a"], out[YIELD + "_b"] = vals["alpha_a"] * z_s, vals["alpha_b"] * z_s
        else:
            out[YIELD + end] = vals["alpha" + end] * z_s
    return out


def spencer_free_params(model: DamperModel) -> list[FreeParam]:
    """Spencer numbers a refit frees, the Bouc-Wen part in knee coordinates (`knee_values`;
    `_Objective.model` turns them back). A and n stay fixed (the Bouc-Wen scale redundancy);
    β, γ > 0 keeps z bounded, at the price of excluding the rarely fitted β < 0 loops."""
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
        out.append(FreeParam("x0" + end, -10.0, 10.0, False, max(abs(vals["x0" + end]), 0.01)))
    if law and math.isfinite(model.spencer.eta):
        out.append(_pos("eta", vals["eta"], 1.0, 1e5))
    return out


def state_free_params(data: DiagnosisData) -> list[FreeParam]:
    """Every block's initial state (`fits.estimation.parameters.block_state_params`), in
    block order."""
    return [p for b in range(len(data.blocks))
            for p in block_state_params(b, data.force_scale_N)]


def fitted_states(data: DiagnosisData, model: DamperModel) -> np.ndarray:
    """Each block's initial state with `model` held fixed, from rest: where a refit without
    given states starts them (`fits.estimation.engine.fit_initial_state`)."""
    params = block_state_params(0, data.force_scale_N)
    out = np.zeros((len(data.blocks), 2))
    for b, (lo, hi) in enumerate(data.blocks):
        tr = data.train[lo:hi]
        if tr.any():
            measured = data.force_N[lo:hi][tr]
            q = fit_initial_state(lambda q, b=b, tr=tr, measured=measured: block_force(
                model, data, b, (params[0].from_q(q[0]), q[1]))[tr] - measured,
                [[0.0, 0.0]], params)
            if q is not None:
                out[b] = params[0].from_q(q[0]), q[1]
    return out


def effect_free_params(name: str, magnitude_only: bool = False) -> list[FreeParam]:
    eff = get_effect(name)
    out = []
    for p in eff.params:
        if p.name not in eff.fitted or (magnitude_only
                                        and p.name not in eff.magnitude_names()):
            continue
        if p.log:
            out.append(FreeParam(f"{name}{SEP}{p.name}", p.lower, p.upper, True))
        else:
            out.append(FreeParam(f"{name}{SEP}{p.name}", p.lower, p.upper, False,
                                 (p.upper - p.lower) / 20.0))
    return out


# ------------------------------------------------------------------------------ optimiser


@dataclass
class RefitResult:
    model: DamperModel
    force_N: np.ndarray              # model force over the whole record
    rss_train: float
    n_params: int
    jacobian: np.ndarray | None      # the last (max_iter=0: differences at the start)
    params: list[FreeParam]
    evaluations: int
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
        """The template at q, the knee coordinates turned back into α, β, γ."""
        return self.template.with_values(spencer_from_knee(
            {p.name: p.from_q(float(v)) for p, v in zip(self.params, q) if not p.is_state},
            self.fixed))

    def states(self, q: np.ndarray) -> np.ndarray:
        if self.state_start is None:
            return self.states0
        j = self.state_start
        n = self.states0.size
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


def _fd_step(p: FreeParam) -> float:
    # effect magnitudes and initial states: a step of 1 % of their scale (free play must
    # clear the LVDT's LSB)
    return 1e-2 if SEP in p.name else 1e-3


def _solve(obj: _Objective, q0: np.ndarray, *, max_iter: int, frozen: np.ndarray | None,
           full_every: int, pool: ThreadPoolExecutor, should_stop, on_iter):
    """The engine's least-squares call on the training residual in the coordinates q, with
    the shared Jacobian (`fits.estimation.jacobian`): frozen columns, Broyden updates between
    full differences every `full_every` iterates, at most `max_iter` iterates.

    Each call is confined to a box around its start, ±TRUST_BOX steps of the former
    Levenberg–Marquardt's step caps (a factor e^TRUST_BOX of a log parameter, 3·TRUST_BOX
    scale units of a linear one), and called again around its end when it ended on the box's
    edge: long refits still travel, but no first step lands decades away, where the stiff
    integration crawls. A fit that stops on a Broyden-updated Jacobian is checked from its
    end with a fresh one (a rough Jacobian can point nowhere). Returns (q, force, rss, J) of
    the best point evaluated, and how many simulations it took."""
    lo = np.array([p.q_bounds[0] for p in obj.params])
    hi = np.array([p.q_bounds[1] for p in obj.params])
    half = TRUST_BOX * np.array([1.0 if p.log else 3.0 for p in obj.params])
    q = np.clip(np.asarray(q0, float), lo, hi)
    evals = Evaluations(obj.residual_and_force)
    jac = SharedJacobian(evals, [_fd_step(p) for p in obj.params], hi, frozen=frozen,
                         full_every=full_every, max_iter=max(max_iter, 1), pool=pool,
                         on_iter=on_iter, local=obj.local_columns())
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
    return q, force, cost, jac.J, evals.count


def refit(data: DiagnosisData, model: DamperModel, *, states: np.ndarray | None = None,
          effects_to_fit: Iterable[str] = (), fit_spencer: bool = True, max_iter: int = 30,
          frozen_spencer: np.ndarray | None = None,
          magnitude_only: Iterable[str] = (), full_every: int = 3, pool=None,
          should_stop=None, on_iter: Callable[[int], None] | None = None) -> RefitResult:
    """Refit `model`'s Spencer numbers, the blocks' initial states (from `states`, else from
    `fitted_states`) and the named effects' numbers on the training samples.

    Effects named but absent from `model` are added at their defaults (zero magnitude).
    Effects in `magnitude_only` free only their magnitude (their shape parameters have no
    gradient while the magnitude is zero, so a first pass moves the magnitude alone)."""
    tic = time.perf_counter()
    template = model
    for name in effects_to_fit:
        if name not in template.effects:
            template = template.with_values({f"{name}{SEP}{p.name}": p.default
                                             for p in get_effect(name).params})
    if states is None:
        states = fitted_states(data, template) if fit_spencer else \
            np.zeros((len(data.blocks), 2))
    states = np.asarray(states, dtype=float)
    params = spencer_free_params(template) + state_free_params(data) if fit_spencer else []
    n_sp = len(params)
    for name in template.effects:
        params += effect_free_params(name, name in set(magnitude_only))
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
        q, f, rss, J, n_sim = _solve(obj, q0, max_iter=max_iter, frozen=frozen,
                                     full_every=full_every, pool=pool, should_stop=should_stop,
                                     on_iter=on_iter)
    return RefitResult(obj.model(q), f, rss, len(params), J, params, n_sim,
                       time.perf_counter() - tic, obj.states(q))


# ------------------------------------------------------------------------------- ranking


@dataclass
class Score:
    """How a model does on the session: training and held-out errors, BIC."""

    label: str
    rmse_N: float
    validation_rmse_N: float
    bic: float
    n_params: int
    nrmse: float
    validation_nrmse: float

    @classmethod
    def of(cls, label: str, data: DiagnosisData, force: np.ndarray, rss_train: float,
           n_params: int) -> Score:
        ptp = float(np.ptp(data.force_N[data.scored]))
        rt = math.sqrt(rss_train / data.n_train)
        rv = metrics.rmse(data.force_N, force, data.valid)
        bic = metrics.information(rss_train, data.n_train, n_params * math.log(data.n_train))
        return cls(label, rt, rv, bic, n_params, rt / ptp, rv / ptp)

    def to_dict(self) -> dict:
        return {k: v for k, v in asdict(self).items() if k != "label"}


@dataclass
class Candidate:
    effect: str
    score: Score
    delta_bic: float
    validation_gain: float           # relative fall of validation RMSE against the reference
    significant: bool
    values: dict[str, float]         # the effect's fitted parameters
    explanation: str
    seconds: float
    model: DamperModel | None = None     # the refit, a start for add()
    states: np.ndarray | None = None     # and its blocks' initial states
    cold_checked: bool = False       # refitted from the loops' rough model as well

    def to_dict(self) -> dict:
        return {"effect": self.effect, "size": size_text(self), "note": candidate_note(self),
                "rmse_N": self.score.rmse_N,
                "validation_rmse_N": self.score.validation_rmse_N,
                "delta_bic": self.delta_bic, "validation_gain": self.validation_gain,
                "significant": self.significant, "params": self.values,
                "explanation": self.explanation}


NO_CURRENT_STEPS = ("not ranked: no current step falls in the scored data (the current is "
                    "constant wherever the force is scored), so a lag behind the command "
                    "cannot show; a protocol with current steps while stroking can tell")


#: the field lag of a damper like Spencer's 1997 prototype (η = 190 1/s, REFERENCE §2): a
#: coil and current driver in good order; a metadata "coil_time_constant_s" overrides it
EXPECTED_FIELD_LAG_S = 1.0 / 190.0
#: a fitted field lag this many times the expected one is reported as a lag of its own (the
#: simulated rig's own damper has 10 ms, 1.9×: a clean session must not name a lag)
FIELD_LAG_EXCESS = 3.0


@dataclass
class FieldLag:
    """The base model's own field lag (Spencer's η), when current steps are scored: a
    first-order current lag is indistinguishable from it, so the base absorbs it; this says
    how long the lag is and how it compares with what the coil and driver should give."""

    tau_s: float                     # 1/η
    expected_s: float
    expected_from: str

    @property
    def excessive(self) -> bool:
        return self.tau_s > FIELD_LAG_EXCESS * self.expected_s

    def sentence(self) -> str:
        ratio = self.tau_s / self.expected_s
        head = (f"the field lags the current command by {1e3 * self.tau_s:.3g} ms "
                f"(Spencer's η = {1.0 / self.tau_s:.3g} 1/s, fitted in the base)")
        if self.excessive:
            return (f"{head}: {ratio:.1f}× the {1e3 * self.expected_s:.3g} ms {self.expected_from} "
                    f"— a current lag (slow driver, coil inductance or eddy currents) that the "
                    f"base already carries as η")
        return f"{head}, about the {1e3 * self.expected_s:.3g} ms {self.expected_from}"

    def to_dict(self) -> dict:
        return {"tau_s": self.tau_s, "expected_s": self.expected_s,
                "expected_from": self.expected_from, "excessive": self.excessive,
                "sentence": self.sentence()}


def field_lag_of(model: DamperModel, data: DiagnosisData,
                 metadata: dict | None = None) -> FieldLag | None:
    """The base's field lag, or None when it has none fitted (no current steps scored)."""
    eta = model.eta
    if not math.isfinite(eta) or eta <= 0 or not _current_steps_scored(data):
        return None
    given = (metadata or {}).get("coil_time_constant_s")
    if isinstance(given, (int, float)) and given > 0:
        return FieldLag(1.0 / eta, float(given), "the session's metadata gives for the coil")
    return FieldLag(1.0 / eta, EXPECTED_FIELD_LAG_S,
                    "a coil and driver like Spencer's prototype give (η = 190 1/s)")


@dataclass
class Ranking:
    base: Score
    reference: Score
    candidates: list[Candidate]      # best first
    verdict: str | None
    seconds: float
    field_lag: FieldLag | None = None
    #: catalogue effects left out, and why (they could leave no trace in these data)
    not_ranked: dict[str, str] = field(default_factory=dict)

    @property
    def finding(self) -> str | None:
        """What is missing or found: the verdict, else "current_lag" when the base's own
        field lag is excessive (it carries the lag as η), else None."""
        if self.verdict:
            return self.verdict
        return "current_lag" if self.field_lag is not None and self.field_lag.excessive else None

    def to_dict(self) -> dict:
        return {"base": self.base.to_dict(), "reference": self.reference.to_dict(),
                "candidates": [c.to_dict() for c in self.candidates], "verdict": self.verdict,
                "finding": self.finding,
                "field_lag": None if self.field_lag is None else self.field_lag.to_dict(),
                "not_ranked": self.not_ranked, "rule": verdict_rule(), "seconds": self.seconds}


def verdict_rule() -> str:
    return (f"significant if ΔBIC < {BIC_THRESHOLD:g} against the equally refitted base AND the "
            f"validation RMSE falls by more than {100 * MIN_VALIDATION_GAIN:g} %; the verdict is "
            f"the significant candidate with the lowest validation RMSE (within "
            f"{100 * VALIDATION_TIE:g} % of it, the lowest ΔBIC), else none")


def is_significant(delta_bic: float, validation_gain: float) -> bool:
    return delta_bic < BIC_THRESHOLD and validation_gain > MIN_VALIDATION_GAIN


#: a fitted magnitude below this fraction of its range counts as "fitted to zero size"
ZERO_SIZE_FRACTION = 1e-3


def fitted_to_zero(c: Candidate) -> bool:
    """True when the refit shrank the effect to (almost) nothing: the data do not want it."""
    eff = EFFECTS[c.effect]
    for name in eff.magnitude_names():
        par, value = eff.param(name), c.values.get(name)
        if value is None or abs(value) > ZERO_SIZE_FRACTION * max(abs(par.lower), abs(par.upper)):
            return False
    return True


def _value_text(value: float, unit: str) -> str:
    if unit == "s" and abs(value) < 1:
        return f"{1e3 * value:.3g} ms"
    if unit == "m" and abs(value) < 1:
        return f"{1e3 * value:.3g} mm"
    if unit == "m/N":           # a compliance: in mm/kN, with the stiffness it amounts to
        stiffness = f" ({1e-6 / value:.3g} MN/m)" if value > 0 else ""
        return f"{1e6 * value:.3g} mm/kN{stiffness}"
    return f"{value:.3g} {'' if unit == '1' else unit}".strip()


def size_text(c: Candidate) -> str:
    """The fitted magnitude(s) with unit, e.g. "7.1 N", "−12.4 ms", "0.08, −0.02" (several
    magnitudes, in the order of `Effect.magnitude_names`)."""
    eff = EFFECTS[c.effect]
    values = [(c.values.get(n), eff.param(n).unit)
              for n in eff.magnitude_names() + eff.size_params]
    if any(v is None for v, _ in values):
        return "?"
    return ", ".join(_value_text(v, unit) for v, unit in values)


def candidate_note(c: Candidate) -> str:
    """Why a candidate is or is not significant, in one line (the two tests can disagree)."""
    if fitted_to_zero(c):
        return "fitted to zero size: the data do not want it"
    if c.significant:
        return "better on the held-out cycles and worth its parameters"
    bic_wants = c.delta_bic < BIC_THRESHOLD
    if bic_wants and c.validation_gain <= 0:
        return ("fits the training cycles better but the held-out ones worse: it fits noise "
                "or stands in for another effect")
    if bic_wants:
        return (f"fits the training cycles better, but the held-out ones by only "
                f"{100 * c.validation_gain:.1f} % (needs > {100 * MIN_VALIDATION_GAIN:g} %)")
    if c.validation_gain > MIN_VALIDATION_GAIN:
        return "better on the held-out cycles, but too little to be worth its parameters (ΔBIC)"
    return "no better than the base"


def ranked_for_display(ranking: Ranking) -> list[Candidate]:
    """Significant candidates first (best first), then the rest by held-out error, those
    fitted to zero size last."""
    return sorted(ranking.candidates, key=lambda c: (not c.significant, fitted_to_zero(c),
                                                     c.score.validation_rmse_N))


def _ticker(say, start: float, span: float, iterations: int, message: str):
    """A refit's `on_iter` hook that moves the bar over [start, start + span] as `iterations`
    iterations (counted over several refits) pass."""
    done = [0]

    def tick(_k: int) -> None:
        done[0] += 1
        say(start + span * min(1.0, done[0] / max(iterations, 1)), message)
    return tick


def rank_effects(data: DiagnosisData, base: RefitResult, *,
                 effects: Sequence[str] | None = None, candidate_iter: int = 8,
                 polish_top: int = 3, polish_iter: int = 5,
                 progress: Callable[[float, str], None] | None = None,
                 fresh_start: Callable[[list[str]], DamperModel | None] | None = None,
                 should_stop=None, metadata: dict | None = None,
                 threads: int = THREADS,
                 cold_start: Callable[[str], DamperModel] | None = None) -> Ranking:
    """Fit base + each effect (not already in the base) and rank them on held-out data.

    `fresh_start(effect_names)` may supply an independent start (a multi-start fit with the
    effects); it is tried for a candidate whose polished fit the data want (ΔBIC below the
    threshold) and which gains a little held out (more than FRESH_START_GAIN) but misses the
    validation rule: the sign of a stalled local fit. Free play and current lag stall from zero
    and are always eligible; of the others the best, when no candidate is significant (a fluid
    inertia from a base that bent its loop towards it: 2.8 % warm, 97.7 % fresh).
    `cold_start(effect_name)` gives the loops' rough model with the base's effects and that
    one: when two candidates are significant, both are refitted from it before the verdict.

    Stage 1, every candidate: a refit with the base's Spencer Jacobian columns frozen, first the
    effect's magnitude alone, then all its fitted parameters. Stage 2, the `polish_top` best
    and the reference: refits with full Jacobians. The reference (no effect) always gets the same
    stages as the candidates. `threads`: finite-difference columns, and candidates side by
    side (1 in a batch worker that has one core)."""
    tic = time.perf_counter()
    say = progress or (lambda f, m: None)
    names = [n for n in (effects or EFFECTS) if n not in base.model.effects]
    not_ranked = {}
    if not _current_steps_scored(data):
        not_ranked = {n: NO_CURRENT_STEPS for n in names if EFFECTS[n].needs_current_steps}
        names = [n for n in names if n not in not_ranked]
    n_sp = len(spencer_free_params(base.model)) + len(state_free_params(data))
    base_score = Score.of("base", data, base.force_N, base.rss_train, base.n_params)
    half = max(1, candidate_iter // 2)
    cold_checked: set[str] = set()
    with ThreadPoolExecutor(threads) as pool, ThreadPoolExecutor(threads) as side_by_side, \
            single_thread_blas():
        # a fresh finite-difference Jacobian at the base (the base's own may be a Broyden
        # update, too rough to freeze)
        frozen = refit(data, base.model, states=base.states, max_iter=0,
                       pool=pool).jacobian[:, :n_sp]
        say(0.02, "refitting the base (reference)")
        ref = refit(data, base.model, states=base.states, max_iter=candidate_iter,
                    frozen_spencer=frozen, pool=pool, should_stop=should_stop)

        def stage_one(name: str, tick) -> RefitResult:
            """The magnitude alone from zero and each trial magnitude, then all the effect's
            parameters from the best, with the base's Spencer columns frozen."""
            eff = EFFECTS[name]
            first = None
            for mag in (0.0,) + tuple(eff.trial_magnitudes):
                start = ref.model if mag == 0.0 else ref.model.with_values(
                    {f"{name}{SEP}{eff.magnitude}": mag})
                trial = refit(data, start, states=ref.states, effects_to_fit=[name],
                              max_iter=half,
                              frozen_spencer=frozen, magnitude_only=[name], pool=pool,
                              should_stop=should_stop, on_iter=tick)
                if first is None or trial.rss_train < first.rss_train:
                    first = trial
            res = refit(data, first.model, states=first.states, max_iter=candidate_iter - half,
                        frozen_spencer=frozen, pool=pool, should_stop=should_stop,
                        on_iter=tick)
            res.seconds += first.seconds
            return res

        # stage 1 has one or two live Jacobian columns per candidate: two candidates at a
        # time keep both cores busy (the compiled kernel releases the GIL)
        tick = _ticker(say, 0.05, 0.6, sum((1 + len(EFFECTS[n].trial_magnitudes)) * half
                                           + candidate_iter - half for n in names),
                       "trying the candidates")
        results: dict[str, RefitResult] = dict(zip(names, side_by_side.map(
            lambda n: stage_one(n, tick), names)))
        say(0.7, "polishing the best candidates")
        order = sorted(results, key=lambda n: metrics.rmse(data.force_N, results[n].force_N,
                                                           data.valid))
        # one full Jacobian each, Broyden updates after it
        ref = refit(data, ref.model, states=ref.states, max_iter=polish_iter,
                    full_every=polish_iter + 1,
                    pool=pool, should_stop=should_stop)
        # effects far from linear in their magnitude (free play, current lag) often look poor
        # after stage 1: they are always polished
        polish = order[:polish_top] + [n for n in order[polish_top:]
                                       if EFFECTS[n].stalls_from_zero]
        polish_iters = {n: 3 * polish_iter if EFFECTS[n].stalls_from_zero else polish_iter
                        for n in polish}
        tick = _ticker(say, 0.7, 0.2, sum(polish_iters.values()), "polishing the best candidates")

        def polished(name: str) -> RefitResult:
            res = refit(data, results[name].model, states=results[name].states,
                        max_iter=polish_iters[name],
                        full_every=polish_iter + 1, pool=pool, should_stop=should_stop,
                        on_iter=tick)
            res.seconds += results[name].seconds
            return res

        results.update(zip(polish, side_by_side.map(polished, polish)))
    ref_score = Score.of("reference", data, ref.force_N, ref.rss_train, ref.n_params)
    if fresh_start is not None:
        for name in fresh_start_candidates(_candidates(data, results, ref_score)):
            say(0.9, f"refitting {name} from a fresh start")
            other = fresh_start([*base.model.effects, name])
            if other is not None:
                alt = refit(data, with_field_lag(other, data), states=base.states,
                            effects_to_fit=[name],
                            max_iter=3 * polish_iter, full_every=1, should_stop=should_stop)
                if alt.rss_train < results[name].rss_train:
                    alt.seconds += results[name].seconds
                    results[name] = alt
    cands = _candidates(data, results, ref_score)
    sig = [c for c in cands if c.significant]
    if cold_start is not None and len(sig) >= 2:
        # two effects the data want: the base may have bent its Spencer numbers towards one
        # of them, a valley the warm refits do not leave (generator B's 2 ms skew on the
        # standard protocol: warm −0.39 ms and 21.9 N held out, so fluid inertia won at
        # 16.0 N; from the loops' rough model the skew reaches 1.79 N). Both contenders are
        # refitted from the cold start before the verdict.
        contenders = [c.effect for c in sig[:2]]
        tick = _ticker(say, 0.92, 0.08, 2 * COLD_ITER, "checking the two best from a cold start")

        def from_cold(name: str) -> RefitResult:
            return refit(data, cold_start(name), states=base.states, effects_to_fit=[name],
                         max_iter=COLD_ITER,
                         full_every=3, should_stop=should_stop, on_iter=tick)
        # side by side: between full Jacobians each step is one serial simulation
        with ThreadPoolExecutor(threads) as side_by_side:
            colds = list(side_by_side.map(from_cold, contenders))
        for name, cold in zip(contenders, colds):
            if cold.rss_train < results[name].rss_train:
                cold.seconds += results[name].seconds
                results[name] = cold
            cold_checked.add(name)
        cands = _candidates(data, results, ref_score)
        sig = [c for c in cands if c.significant]
    for c in cands:
        c.cold_checked = c.effect in cold_checked
    verdict = None
    if sig:
        # held-out errors this close do not tell the candidates apart: the training data
        # (ΔBIC) decide (the rig's 1 ms skew: compliance 5.131 N, skew 5.169 N held out,
        # ΔBIC −4320 against −4580; adding the skew reaches the floor, the compliance not)
        close = [c for c in sig if c.score.validation_rmse_N
                 <= (1.0 + VALIDATION_TIE) * sig[0].score.validation_rmse_N]
        verdict = min(close, key=lambda c: c.delta_bic).effect
    return Ranking(base_score, ref_score, cands, verdict, time.perf_counter() - tic,
                   field_lag_of(base.model, data, metadata), not_ranked)


def _candidates(data: DiagnosisData, results: dict[str, RefitResult], ref_score: Score
                ) -> list[Candidate]:
    """The refits scored against the reference, best held-out first."""
    cands = []
    for name, res in results.items():
        sc = Score.of(name, data, res.force_N, res.rss_train, res.n_params)
        gain = 1.0 - sc.validation_rmse_N / ref_score.validation_rmse_N
        dbic = sc.bic - ref_score.bic
        cand = Candidate(name, sc, dbic, gain, False, dict(res.model.effects[name]),
                         EFFECTS[name].explanation, res.seconds, res.model, res.states)
        # an effect fitted to nothing gains only by its refit's extra iterations
        cand.significant = is_significant(dbic, gain) and not fitted_to_zero(cand)
        cands.append(cand)
    cands.sort(key=lambda c: (c.score.validation_rmse_N, c.delta_bic))
    return cands


def fresh_start_candidates(cands: Sequence[Candidate]) -> list[str]:
    """The candidates that look like a stalled local fit (the data want them, ΔBIC below the
    threshold, but they gain only FRESH_START_GAIN to MIN_VALIDATION_GAIN held out) and get a
    fresh multi-start fit: every one that stalls from zero, and of the others the best, only
    when nothing is significant (a rival of an effect already found needs no rescue, and each
    fresh start costs a multi-start fit)."""
    stalled = [c for c in cands if c.delta_bic < BIC_THRESHOLD
               and FRESH_START_GAIN < c.validation_gain <= MIN_VALIDATION_GAIN]
    rescue = [c.effect for c in stalled if EFFECTS[c.effect].stalls_from_zero]
    others = [c for c in stalled if not EFFECTS[c.effect].stalls_from_zero]
    if others and not any(c.significant for c in cands):
        rescue.append(max(others, key=lambda c: c.validation_gain).effect)
    return rescue


# ------------------------------------------------------------------------- starting model


def initial_model(data: DiagnosisData, mode: str = "global") -> DamperModel:
    """A rough Spencer model from the loops alone (per level: offset, stiffness, post-yield
    slope, yield force), good enough for the base refit to converge from."""
    from fits.diagnosis.residuals import current_levels
    ids, reps = current_levels(data.current_A[data.scored])
    m_idx = np.flatnonzero(data.scored)
    rows = {}
    for k, cur in enumerate(reps):
        sel = m_idx[ids == k]
        x, v, f = data.displacement_m[sel], data.velocity_m_s[sel], data.force_N[sel]
        vmax = float(np.percentile(np.abs(v), 99)) or 1e-3
        amp = 0.5 * float(np.ptp(np.percentile(x, [1, 99]))) or 1e-3
        X = np.column_stack([np.ones_like(x), x, v, np.tanh(v / (0.05 * vmax))])
        (off, k1, c, fy), *_ = np.linalg.lstsq(X, f, rcond=None)
        c = max(float(c), 1.0)
        fy = max(float(fy), 1.0)
        delta = 0.01 * amp                      # yield displacement: z saturates within it
        c0 = 1.1 * c
        c1 = 10.0 * c0
        k1 = float(k1)
        x0 = float(np.clip(-off / k1, -1.0, 1.0)) if abs(k1) > 1.0 else 0.0
        rows[float(cur)] = SpencerLevel(alpha=1.1 * fy / delta, c0=c0, c1=c1, k0=max(abs(k1), 100.0),
                                        k1=k1, x0=x0, beta=0.5 / delta ** 2, gamma=0.5 / delta ** 2,
                                        A=1.0, n=2.0)
    if mode == "per_level" or len(rows) == 1:
        if len(rows) == 1:
            return DamperModel(next(iter(rows.values())))
        return DamperModel(CurrentTable.from_levels(rows))
    cur = np.array(sorted(rows))
    fitlin = lambda name: np.polyfit(cur, [getattr(rows[c], name) for c in cur], 1)
    (ab, aa), (c0b, c0a), (c1b, c1a) = fitlin("alpha"), fitlin("c0"), fitlin("c1")
    mean = lambda name: float(np.mean([getattr(rows[c], name) for c in cur]))
    sp = SpencerParams(alpha_a=max(aa, 0.05 * mean("alpha")), alpha_b=ab,
                       c0a=max(c0a, 0.05 * mean("c0")), c0b=c0b, c1a=max(c1a, 0.05 * mean("c1")),
                       c1b=c1b, k0=mean("k0"), k1=mean("k1"), x0=mean("x0"), beta=mean("beta"),
                       gamma=mean("gamma"), A=1.0, n=2.0,
                       eta=100.0 if any(np.any(np.abs(np.diff(data.current_A[lo:hi])) > 0.05)
                                        for lo, hi in data.blocks) else math.inf,
                       source="diagnosis initial guess")
    return DamperModel(sp)


def base_from_fitter(samples, metadata, mode: str, effects: Sequence[str] = (), *,
                     progress=None, should_stop=None) -> DamperModel | None:
    """The fitting engine's fit (fits.estimation.fit: data-driven multi-start, optionally with
    effects), as a start; None if it fails or is stopped (the diagnosis then starts from
    `initial_model`, `add()` from its other starts)."""
    try:
        res = fit(samples, mode=mode, metadata=metadata, effects=tuple(effects), parallel=False,
                  progress=progress, should_stop=should_stop,
                  sample_budget=START_SAMPLE_BUDGET, quick=True)
    except Exception:           # noqa: BLE001 - any failure falls back to the other starts
        return None
    return res.damper_model()


def better_start(data: DiagnosisData, models: Sequence[DamperModel]) -> DamperModel:
    """The model with the lowest training error as it stands (one simulation each)."""
    def cost(model: DamperModel) -> float:
        e = simulate_force(with_field_lag(model, data), data)[data.train] - data.force_N[data.train]
        return float(e @ e)
    return min(models, key=cost)


def with_field_lag(model: DamperModel, data: DiagnosisData, eta0: float = 200.0) -> DamperModel:
    """Free Spencer's field lag η (start at `eta0`) when current steps fall inside scored data:
    without it the lag after each step cannot be fitted, and a lag effect would have to stand
    in for η as well."""
    s = model.spencer
    if isinstance(s, SpencerParams) and not math.isfinite(s.eta) and _current_steps_scored(data):
        return DamperModel(replace(s, eta=eta0), model.effects, rtol=model.rtol)
    return model


def with_centred_loop_shape(model: DamperModel) -> DamperModel:
    """`model` with each Bouc-Wen shape ratio β/(β+γ) set to ½, the middle of its range, and
    β+γ (which sets where z saturates) kept: a restart for a base that pushed the ratio to an
    end of its range to imitate a missing effect (free play's flat stretch after reversal
    looks like a loop whose z builds up late)."""
    vals = model.spencer_values()
    centred = {}
    for key in (k for k in vals if k == "beta" or k.startswith("beta_L")):
        other = "gamma" + key[len("beta"):]
        centred[key] = centred[other] = 0.5 * (vals[key] + vals[other])
    return model.with_values(centred)


def _current_steps_scored(data: DiagnosisData, window_s: float = 0.1) -> bool:
    steps = np.flatnonzero(np.abs(np.diff(data.current_A)) > 0.05) + 1
    for k in steps:
        after = (data.time_s >= data.time_s[k]) & (data.time_s < data.time_s[k] + window_s)
        same_block = any(lo < k < hi for lo, hi in data.blocks)
        if same_block and np.any(data.scored & after):
            return True
    return False


# ------------------------------------------------------------------ the diagnosis session


@dataclass
class HistoryEntry:
    label: str                       # "base", "+fluid_inertia", ...
    effects: list[str]
    rmse_N: float
    validation_rmse_N: float
    bic: float
    n_params: int

    def to_dict(self) -> dict:
        return dict(self.__dict__)


class Diagnosis:
    """One diagnosis session: a base fit, rankings, effects added one by one, the history."""

    def __init__(self, data: DiagnosisData, base: RefitResult, *, samples=None, metadata=None,
                 mode: str = "global"):
        self.data = data
        self._source = (samples, metadata, mode)     # for fresh multi-start fits in add()
        self.current = base
        self.history: list[HistoryEntry] = [self._entry("base", base)]
        self.last_ranking: Ranking | None = None

    @classmethod
    def start(cls, samples: pd.DataFrame, *, base_model: DamperModel | None = None,
              metadata: dict | None = None, mode: str = "global",
              holdout_fraction: float = HOLDOUT_FRACTION, base_iter: int = 40,
              should_stop=None, progress=None) -> Diagnosis:
        """Prepare the data and fit the base (from `base_model`, e.g. a saved fit, or from a
        data-driven guess). The base is always refitted on the diagnosis's own training set.
        `progress(fraction, message)` hears the fitting engine's stages (to 0.8) and the
        refit."""
        say = progress or (lambda fraction, message: None)
        per_level = mode == "per_level" if base_model is None else \
            not isinstance(base_model.spencer, SpencerParams)
        data = DiagnosisData.from_samples(samples, metadata=metadata,
                                          holdout_fraction=holdout_fraction,
                                          score_steps=not per_level)
        start = base_model
        if start is None:
            say(0.0, "base model: multi-start fit")
            fitted = base_from_fitter(samples, metadata, mode, progress=lambda f, m: say(
                0.8 * f, f"base model: {m}"))
            # the engine's fit can land far off (generator B's phase-lead session: 4866 N on
            # the training cycles, the loops' rough model 124 N): one simulation each decides
            start = better_start(data, [m for m in (fitted, initial_model(data, mode)) if m])
        say(0.8, "base model: refit on the training cycles")
        base = refit(data, with_field_lag(start, data), max_iter=base_iter,
                     should_stop=should_stop,
                     on_iter=lambda k: say(0.8 + 0.2 * min(1.0, k / base_iter),
                                           f"base model: refit, iteration {k}"))
        say(1.0, "base model ready")
        return cls(data, base, samples=samples, metadata=metadata, mode=mode)

    def _entry(self, label: str, res: RefitResult) -> HistoryEntry:
        sc = Score.of(label, self.data, res.force_N, res.rss_train, res.n_params)
        return HistoryEntry(label, list(res.model.effects), sc.rmse_N, sc.validation_rmse_N,
                            sc.bic, sc.n_params)

    @property
    def model(self) -> DamperModel:
        return self.current.model

    def cold_model(self, effect: str) -> DamperModel:
        """The loops' rough model (`initial_model`) with the current model's effects and
        `effect` at its defaults: a start that knows nothing of the base's bent numbers."""
        values = {f"{n}{SEP}{k}": v for n, p in self.model.effects.items() for k, v in p.items()}
        values.update({f"{effect}{SEP}{p.name}": p.default for p in get_effect(effect).params})
        return with_field_lag(initial_model(self.data, self._source[2]), self.data).with_values(
            values)

    def rank(self, effects: Sequence[str] | None = None, **kw) -> Ranking:
        samples, metadata, mode = self._source
        if samples is not None and "fresh_start" not in kw:
            kw["fresh_start"] = lambda names: base_from_fitter(samples, metadata, mode, names)
        kw.setdefault("cold_start", self.cold_model)
        kw.setdefault("metadata", metadata)
        self.last_ranking = rank_effects(self.data, self.current, effects=effects, **kw)
        return self.last_ranking

    def add(self, effect: str, *, max_iter: int = 150, fresh: bool | None = None,
            should_stop=None, progress=None) -> HistoryEntry:
        """Refit with `effect` added, keeping the best of several starts on the training
        samples: the ranking's candidate (warm, full Jacobians); a cold start, the loops' own
        rough model (`initial_model`) with the model's effects and this one; and — `fresh` —
        the candidate with its loop shape centred, and the fitting engine's multi-start fit
        with all the model's effects. The base may have bent its Spencer numbers to mimic the
        missing effect, a valley a local refit does not leave (generator B's fluid inertia:
        warm 51.6 N on the training cycles, cold 2.6 N). By default `fresh` is on for effects
        that stall from zero (free play, current lag), where that happens most. The cold start
        is skipped when the ranking has already refitted this candidate from it.
        `progress(fraction, message)` hears each start; stopped (`should_stop`), it keeps the
        best refit so far."""
        say = progress or (lambda fraction, message: None)
        if fresh is None:
            fresh = get_effect(effect).stalls_from_zero
        get_effect(effect)
        if effect in self.model.effects:
            raise ValueError(f"{effect} is already in the model")
        start, states, cold_done = self.model, self.current.states, False
        if self.last_ranking is not None:
            for c in self.last_ranking.candidates:
                if c.effect == effect and c.model is not None:
                    start, states, cold_done = c.model, c.states, c.cold_checked
        samples, metadata, mode = self._source
        best = None

        def start_from(what: str, model: DamperModel, n_iter: int, lo: float, hi: float,
                       full_every: int = 1) -> None:
            """Refit from `model` (and the start's initial states), filling [lo, hi] of the
            bar; keep it if it is the best."""
            nonlocal best
            say(lo, f"{effect}: {what}")
            res = refit(self.data, model, states=states, effects_to_fit=[effect],
                        max_iter=n_iter,
                        full_every=full_every, should_stop=should_stop,
                        on_iter=lambda k: say(lo + (hi - lo) * min(1.0, k / n_iter),
                                              f"{effect}: {what}, iteration {k}"))
            if best is None or res.rss_train < best.rss_train:
                best = res

        warm_to, cold_to = (0.25, 0.45) if fresh else (0.6, 1.0)
        if cold_done:            # the ranking's candidate is already the better of both
            warm_to = cold_to
        start_from("from the ranking's candidate", start, max_iter, 0.0, warm_to,
                   full_every=3)
        if not cold_done:
            start_from("from the loops' rough model", self.cold_model(effect), COLD_ITER,
                       warm_to, cold_to, full_every=3)
        if fresh:
            start_from("loop shape centred", with_centred_loop_shape(start), max_iter,
                       0.45, 0.55)
            other = None if samples is None else base_from_fitter(
                samples, metadata, mode, [*self.model.effects, effect], should_stop=should_stop,
                progress=lambda f, m: say(0.55 + 0.36 * f, f"{effect}: multi-start fit: {m}"))
            if other is not None:
                start_from("from the multi-start fit", with_field_lag(other, self.data),
                           max_iter, 0.91, 1.0)
        say(1.0, f"{effect} added")
        self.current = best
        self.last_ranking = None
        entry = self._entry("+" + effect, best)
        self.history.append(entry)
        return entry

    def views(self):
        from fits.diagnosis.residuals import residual_views
        d = self.data
        return residual_views(d.time_s, d.displacement_m, d.velocity_m_s, d.acceleration_m_s2,
                              d.current_A, d.force_N, self.current.force_N, mask=d.scored)

    def heat(self) -> np.ndarray:
        """Heat the current model has stored in the damper at each sample (J)."""
        heat = np.zeros_like(self.data.force_N)
        for b, (lo, hi) in enumerate(self.data.blocks):
            out = block_output(self.model, self.data, b, self.current.states[b])
            if out is not None:
                heat[lo:hi] = out.heat_J
        return heat

    def hint(self):
        """Sparse regression of the current residual on the term library (fits.diagnosis.sparse_hint)."""
        from fits.diagnosis.sparse_hint import sparse_hint
        d = self.data
        m = d.scored
        r = d.force_N - self.current.force_N
        return sparse_hint(r[m], d.displacement_m[m], d.velocity_m_s[m],
                           d.acceleration_m_s2[m], heat_J=self.heat()[m],
                           model_force=self.current.force_N[m],
                           dt_s=float(np.median(np.diff(d.time_s))))

    def to_dict(self, ranking: Ranking | None = None) -> dict:
        ranking = ranking or self.last_ranking
        first = self.history[0]
        out = {"base": {"rmse_N": first.rmse_N, "validation_rmse_N": first.validation_rmse_N,
                        "bic": first.bic, "n_params": first.n_params},
               "model_effects": {k: dict(v) for k, v in self.model.effects.items()},
               "history": [h.to_dict() for h in self.history]}
        if ranking is not None:
            r = ranking.to_dict()
            out.update(candidates=r["candidates"], verdict=r["verdict"], rule=r["rule"],
                       finding=r["finding"], field_lag=r["field_lag"],
                       reference=r["reference"], ranking_seconds=r["seconds"])
        return out
