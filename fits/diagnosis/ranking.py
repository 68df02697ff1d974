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

import itertools
import math
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field, replace

import numpy as np
import pandas as pd

from fits.diagnosis.data import DiagnosisData, block_output, simulate_force
from fits.diagnosis.race import Race, SlowFall
from fits.diagnosis.refit import (
    THREADS,
    RefitResult,
    refit,
    spencer_free_params,
    state_free_params,
)
from fits.estimation import data as fd
from fits.estimation import metrics
from fits.estimation.data import HOLDOUT_FRACTION
from fits.estimation.engine import single_thread_blas
from fits.estimation.fit import fit
from fits.estimation.parameters import SEP
from fits.estimation.starts import loop_features, spencer_from_features
from fits.model.damper import DamperModel
from fits.model.effects import EFFECTS, get_effect
from fits.spencer.parameters import CurrentTable, SpencerLevel, SpencerParams

BIC_THRESHOLD = -10.0
MIN_VALIDATION_GAIN = 0.05          # relative fall of the validation RMSE
#: a candidate the data want (ΔBIC) that gains more than this held out, but short of the rule,
#: gets a fresh multi-start fit: a stalled local fit still gains a little, an absent effect nothing
FRESH_START_GAIN = 0.01
#: significant candidates whose held-out errors are within this fraction of the best are
#: told apart by ΔBIC instead
VALIDATION_TIE = 0.01
#: scored samples (the last whole cycles of each segment) the engine's multi-start sees for a
#: start: it only has to land in the right valley, the diagnosis's refit finishes it
START_SAMPLE_BUDGET = 30_000
#: iterations of add()'s cold start (Broyden updates between full Jacobians): from the
#: loops' rough model it has far to go, but each iteration is cheap
COLD_ITER = 60
#: a candidate whose held-out error is within this factor of the load cell's white noise
#: (`DiagnosisData.force_noise_N`) leaves nothing a rival could explain: no fresh start, cold
#: check or cold start is run for it. The rig's sessions: the right effect 0.97-1.09, the best
#: rival 2.25 and more; generator B's low-passed noise reads 2-2.7x under its RMS, so its
#: sessions never skip them
NOISE_EXPLAINED = 1.2
#: the base refit stops when its cost fell by less than this over this many iterations
#: (two full Jacobians: a Broyden-updated stretch can crawl before a fresh Jacobian jumps)
BASE_SLOW_WINDOW, BASE_SLOW_FALL = 6, 1e-3
#: a loop shape ratio β/(β+γ) this close to 0 or 1 gets add() a centred start for any effect
#: (generator B's valve asymmetry, seed 2: 0.009 from the ranking, 2.86 N held out after
#: adding; 0.31 and 2.08 N when the base had not bent it)
SHAPE_END = 0.05
#: the bar's share of add()'s last refit, which frees an effect's `polished` numbers
POLISH_SHARE = 0.1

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
#: a fitted field lag this many times the expected one is reported as a lag of its own (a coil
#: and driver in good order may lag twice the expected)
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
        return asdict(self) | {"excessive": self.excessive, "sentence": self.sentence()}


def field_lag_of(model: DamperModel, data: DiagnosisData,
                 metadata: dict | None = None) -> FieldLag | None:
    """The base's field lag, or None when it has none fitted (no current steps scored)."""
    eta = model.eta
    if not math.isfinite(eta) or eta <= 0 or not data.current_steps_scored():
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


def leaves_only_noise(c: Candidate, data: DiagnosisData) -> bool:
    """True when the candidate's held-out error is within `NOISE_EXPLAINED` of the load cell's
    white noise."""
    return c.score.validation_rmse_N <= NOISE_EXPLAINED * data.force_noise_N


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
    """A refit's `on_iter` hook moving the bar over [start, start + span] as `iterations`
    iterations pass (counted over refits in two threads: `next` on a count is atomic)."""
    done = itertools.count(1)

    def tick(_k: int) -> None:
        say(start + span * min(1.0, next(done) / max(iterations, 1)), message)
    return tick


def _refit_ticks(report: Callable[[float, str], None], n_iter: int, label: str):
    """(on_iter, on_eval) for a refit of `n_iter` iterations moving `report(fraction,
    message)` over [0, 1]; the message names each simulation, so that the bar shows life
    through a long Jacobian."""
    done = {"k": 0, "n": 0}

    def iterated(k: int) -> None:
        done["k"] = k
        report(min(1.0, k / max(n_iter, 1)), f"{label}, iteration {k}")

    def simulated() -> None:
        done["n"] += 1
        report(min(1.0, done["k"] / max(n_iter, 1)),
               f"{label}, iteration {done['k']}, simulation {done['n']}")
    return iterated, simulated


def _any_stop(*checks: Callable[[], bool] | None) -> Callable[[], bool]:
    """A `should_stop` true when any of `checks` (None: never) is."""
    live = [c for c in checks if c is not None]
    return lambda: any(c() for c in live)


def rank_effects(data: DiagnosisData, base: RefitResult, *,
                 effects: Sequence[str] | None = None, candidate_iter: int = 8,
                 polish_top: int = 3, polish_iter: int = 5,
                 progress: Callable[[float, str], None] | None = None,
                 fresh_start: Callable[[list[str], Callable], DamperModel | None] | None = None,
                 should_stop=None, metadata: dict | None = None, threads: int = THREADS,
                 cold_start: Callable[[str], DamperModel] | None = None) -> Ranking:
    """Fit base + each effect (not already in the base) and rank them on held-out data.

    Stage 1, every candidate: a refit with the base's Spencer Jacobian columns frozen, first the
    effect's magnitude alone, then all its fitted parameters. Stage 2, the `polish_top` best
    and the reference: refits with full Jacobians. The reference (no effect) always gets the same
    stages as the candidates. `threads`: finite-difference columns, and candidates side by
    side (1 in a batch worker that has one core).

    `fresh_start(effect_names, progress)` may supply an independent start (a multi-start fit with the
    effects), tried for the candidates that look like a stalled local fit
    (`fresh_start_candidates`). `cold_start(effect_name)` gives the loops' rough model with the
    base's effects and that one: when two candidates are significant, both are refitted from it
    before the verdict."""
    tic = time.perf_counter()
    say = progress or (lambda f, m: None)
    names = [n for n in (effects or EFFECTS) if n not in base.model.effects]
    not_ranked = {}
    if not data.current_steps_scored():
        not_ranked = {n: NO_CURRENT_STEPS for n in names if EFFECTS[n].needs_current_steps}
        names = [n for n in names if n not in not_ranked]
    n_sp = len(spencer_free_params(base.model)) + len(state_free_params(data))
    base_score = Score.of("base", data, base.force_N, base.rss_train, base.n_params)
    half = max(1, candidate_iter // 2)
    with ThreadPoolExecutor(threads) as pool, ThreadPoolExecutor(threads) as side_by_side, \
            single_thread_blas():
        # a fresh finite-difference Jacobian at the base (the base's own may be a Broyden
        # update, too rough to freeze)
        frozen = refit(data, base.model, states=base.states, max_iter=0,
                       pool=pool).jacobian[:, :n_sp]
        say(0.02, "refitting the base (reference)")
        ref = refit(data, base.model, states=base.states, max_iter=candidate_iter,
                    frozen_spencer=frozen, pool=pool, should_stop=should_stop,
                    on_iter=_ticker(say, 0.02, 0.03, candidate_iter,
                                    "refitting the base (reference)"))

        def stage_one(name: str, tick) -> RefitResult:
            """The magnitude alone from zero and each trial magnitude, then all the effect's
            parameters from the best, with the base's Spencer columns frozen."""
            eff = EFFECTS[name]
            starts = [ref.model] + [ref.model.with_values({f"{name}{SEP}{eff.magnitude}": mag})
                                    for mag in eff.trial_magnitudes]
            first = min((refit(data, start, states=ref.states, effects_to_fit=[name],
                               max_iter=half, frozen_spencer=frozen, magnitude_only=[name],
                               pool=pool, should_stop=should_stop, on_iter=tick)
                         for start in starts), key=lambda trial: trial.rss_train)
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
        # those with more trial starts first, so that the two lanes finish together
        longest_first = sorted(names, key=lambda n: -len(EFFECTS[n].trial_magnitudes))
        done = dict(zip(longest_first, side_by_side.map(lambda n: stage_one(n, tick),
                                                        longest_first)))
        results: dict[str, RefitResult] = {n: done[n] for n in names}
        say(0.7, "polishing the best candidates")
        order = sorted(results, key=lambda n: metrics.rmse(data.force_N, results[n].force_N,
                                                           data.valid))
        # effects far from linear in their magnitude (free play, current lag) often look poor
        # after stage 1: they are always polished
        polish = order[:polish_top] + [n for n in order[polish_top:]
                                       if EFFECTS[n].stalls_from_zero]
        polish_iters = {n: 3 * polish_iter if EFFECTS[n].stalls_from_zero else polish_iter
                        for n in polish}
        tick = _ticker(say, 0.7, 0.2, polish_iter + sum(polish_iters.values()),
                       "polishing the best candidates")
        # one full Jacobian each, Broyden updates after it; the reference (None) beside the
        # candidates, the longest (those that stall from zero) first
        def polished(name: str | None) -> RefitResult:
            start = ref if name is None else results[name]
            res = refit(data, start.model, states=start.states,
                        max_iter=polish_iters.get(name, polish_iter), full_every=polish_iter + 1,
                        pool=pool, should_stop=should_stop, on_iter=tick)
            res.seconds += start.seconds
            return res

        jobs = sorted(polish, key=lambda n: -polish_iters[n]) + [None]
        done = dict(zip(jobs, side_by_side.map(polished, jobs)))
        ref = done.pop(None)
        results.update(done)
    ref_score = Score.of("reference", data, ref.force_N, ref.rss_train, ref.n_params)
    cands = _candidates(data, results, ref_score)

    def settled() -> bool:
        # the best significant candidate leaves only noise: no rival can win
        sig = [c for c in cands if c.significant]
        return bool(sig) and leaves_only_noise(sig[0], data)
    if fresh_start is not None and not settled():
        rescue = fresh_start_candidates(cands)
        for k, name in enumerate(rescue):
            # the bar's [0.9, 0.92], shared: the multi-start fit first, then its refit
            at, span = 0.9 + 0.02 * k / len(rescue), 0.02 / len(rescue)
            message = f"refitting {name} from a fresh start"
            say(at, message)
            other = fresh_start([*base.model.effects, name],
                                lambda f, m, at=at, span=span, message=message: say(
                                    at + 0.5 * span * f, f"{message}: {m}"))
            if other is not None:
                alt = refit(data, with_field_lag(other, data), states=base.states,
                            effects_to_fit=[name], max_iter=3 * polish_iter, full_every=1,
                            should_stop=should_stop,
                            on_iter=_ticker(say, at + 0.5 * span, 0.5 * span, 3 * polish_iter,
                                            message))
                if alt.rss_train < results[name].rss_train:
                    alt.seconds += results[name].seconds
                    results[name] = alt
        cands = _candidates(data, results, ref_score)
    sig = [c for c in cands if c.significant]
    # two effects the data want: the base may have bent its Spencer numbers towards one of
    # them, a valley the warm refits do not leave; both are refitted from the cold start
    contenders = [c.effect for c in sig[:2]] \
        if cold_start is not None and len(sig) >= 2 and not settled() else []
    if contenders:
        tick = _ticker(say, 0.92, 0.08, 2 * COLD_ITER, "checking the two best from a cold start")

        # the first to leave only noise settles it: both stop there (add() goes on from it)
        noise_cost = (NOISE_EXPLAINED * data.force_noise_N) ** 2 * data.n_train
        settled_cold = threading.Event()
        # and each stops when it cannot beat the best warm refit (`fits.diagnosis.race`, any
        # win counts: it would change the verdict)
        race = Race(close=0.0)
        for name in contenders:
            race.post(results[name].rss_train)

        def from_cold(name: str) -> RefitResult:
            entrant = race.entrant(COLD_ITER)

            def heard(k: int, cost: float) -> None:
                entrant.at(k, cost)
                if cost <= noise_cost:
                    settled_cold.set()
            return refit(data, cold_start(name), states=base.states, effects_to_fit=[name],
                         max_iter=COLD_ITER, full_every=3, on_iter=tick, on_cost=heard,
                         should_stop=_any_stop(settled_cold.is_set, entrant.should_stop,
                                               should_stop))
        # side by side: between full Jacobians each step is one serial simulation
        with ThreadPoolExecutor(threads) as side_by_side:
            colds = list(side_by_side.map(from_cold, contenders))
        for name, cold in zip(contenders, colds):
            if cold.rss_train < results[name].rss_train:
                cold.seconds += results[name].seconds
                results[name] = cold
        cands = _candidates(data, results, ref_score)
        sig = [c for c in cands if c.significant]
    for c in cands:
        c.cold_checked = c.effect in contenders
    verdict = None
    if sig:
        # held-out errors this close do not tell the candidates apart: the training data decide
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
    """The fit's start from the loops alone (`fits.estimation.starts`: offset, stiffness, the
    pre- and post-yield slopes, the yield force) per current level, good enough for the base
    refit to converge from; a current law through the levels' numbers."""
    m = data.scored
    rec = fd.Record(data.time_s[m], data.displacement_m[m], data.velocity_m_s[m],
                    data.force_N[m], data.current_A[m], data.segment[m])
    rows = {}
    for level in fd.group_levels(rec):
        k = level.index
        features = loop_features(rec.x[k], rec.v[k], rec.f[k])
        rows[level.current_A] = SpencerLevel(**spencer_from_features(
            features, period_s=fd.period_of(rec.t[k], rec.v[k])))
    if len(rows) == 1:
        return DamperModel(next(iter(rows.values())))
    if mode == "per_level":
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


def with_field_lag(model: DamperModel, data: DiagnosisData) -> DamperModel:
    """Free Spencer's field lag η (start at 200 1/s) when current steps fall inside scored data:
    without it the lag after each step cannot be fitted, and a lag effect would have to stand
    in for η as well."""
    s = model.spencer
    if isinstance(s, SpencerParams) and not math.isfinite(s.eta) and data.current_steps_scored():
        return DamperModel(replace(s, eta=200.0), model.effects, rtol=model.rtol)
    return model


def _shape_keys(vals: dict[str, float]) -> list[tuple[str, str]]:
    """The (β, γ) names of each Bouc-Wen loop among a model's `spencer_values`."""
    return [(key, "gamma" + key[len("beta"):]) for key in vals
            if key == "beta" or key.startswith("beta_L")]


def loop_shape_at_an_end(model: DamperModel) -> bool:
    """Whether a Bouc-Wen shape ratio β/(β+γ) of `model` sits within `SHAPE_END` of 0 or 1:
    a base that bent its loop to imitate a missing effect, worth a centred start."""
    vals = model.spencer_values()
    return any(min(r, 1.0 - r) < SHAPE_END
               for r in (vals[b] / (vals[b] + vals[g]) for b, g in _shape_keys(vals)))


def with_centred_loop_shape(model: DamperModel) -> DamperModel:
    """`model` with each Bouc-Wen shape ratio β/(β+γ) set to ½, the middle of its range, and
    β+γ (which sets where z saturates) kept: a restart for a base that pushed the ratio to an
    end of its range to imitate a missing effect (free play's flat stretch after reversal
    looks like a loop whose z builds up late)."""
    vals = model.spencer_values()
    centred = {}
    for b, g in _shape_keys(vals):
        centred[b] = centred[g] = 0.5 * (vals[b] + vals[g])
    return model.with_values(centred)


# ------------------------------------------------------------------ the diagnosis session


class _SharedBar:
    """One progress bar for jobs running side by side: each `part(share)` fills its share
    (its own fraction times the share), the bar shows their sum and the latest message."""

    def __init__(self, say: Callable[[float, str], None]):
        self._say, self._done, self._lock = say, [], threading.Lock()
        self._shares: list[float] = []

    def part(self, share: float) -> Callable[[float, str], None]:
        with self._lock:
            k = len(self._shares)
            self._shares.append(share)
            self._done.append(0.0)

        def tell(fraction: float, message: str) -> None:
            with self._lock:         # told in order, so the bar never steps back
                self._done[k] = max(self._done[k], min(1.0, fraction))
                total = sum(w * f for w, f in zip(self._shares, self._done))
                self._say(min(1.0, total), message)
        return tell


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
            # the engine's fit can land worse than the loops' rough model: one simulation each decides
            start = better_start(data, [m for m in (fitted, initial_model(data, mode)) if m])
        say(0.8, "base model: refit on the training cycles")
        n_blocks = len(data.blocks)
        iterated, simulated = _refit_ticks(lambda f, m: say(0.82 + 0.18 * f, m), base_iter,
                                           "base model: refit")
        creep = SlowFall(BASE_SLOW_WINDOW, BASE_SLOW_FALL)
        base = refit(data, with_field_lag(start, data), max_iter=base_iter,
                     should_stop=_any_stop(creep.should_stop, should_stop),
                     on_iter=iterated, on_eval=simulated, on_cost=creep.at,
                     on_state=lambda b: say(0.8 + 0.02 * b / n_blocks,
                                            f"base model: the initial state of block {b + 1} "
                                            f"of {n_blocks}"))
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
            kw["fresh_start"] = lambda names, progress: base_from_fitter(
                samples, metadata, mode, names, progress=progress)
        kw.setdefault("cold_start", self.cold_model)
        kw.setdefault("metadata", metadata)
        self.last_ranking = rank_effects(self.data, self.current, effects=effects, **kw)
        return self.last_ranking

    def add(self, effect: str, *, max_iter: int = 150, fresh: bool | None = None,
            should_stop=None, progress=None) -> HistoryEntry:
        """Refit with `effect` added, keeping the best of several starts on the training
        samples: the ranking's candidate (warm); a cold start, the loops' rough
        model (`initial_model`) with the model's effects and this one, unless the ranking has
        refitted the candidate from it already; the candidate with its loop shape centred
        (`fresh`, or its shape ratio at an end: `loop_shape_at_an_end`); and — `fresh` and the
        effect's `engine_start` — the fitting engine's multi-start fit with all the model's
        effects.
        The base may have bent its Spencer numbers to mimic the missing effect, a valley a local
        refit does not leave; `fresh` is on by default for the effects that stall from zero
        (free play, current lag), where that happens most. The starts are independent and run
        two at a time (each keeps its numbers: one BLAS thread throughout, ties go to the
        earlier start), raced: a start that cannot catch the best one stops early
        (`fits.diagnosis.race`). A last refit from the best start frees the effect's
        `polished` numbers too (free play's load-cell zero). `progress(fraction, message)`
        hears them all, each filling its share of the bar; stopped (`should_stop`), it keeps
        the best refit so far."""
        say = progress or (lambda fraction, message: None)
        eff = get_effect(effect)                               # an unknown effect raises here
        fresh = eff.stalls_from_zero if fresh is None else fresh
        if effect in self.model.effects:
            raise ValueError(f"{effect} is already in the model")
        start, states, cold_done = self.model, self.current.states, False
        for c in self.last_ranking.candidates if self.last_ranking else []:
            if c.effect == effect and c.model is not None:
                # a candidate that leaves only noise needs no cold start to find its valley
                start, states = c.model, c.states
                cold_done = c.cold_checked or leaves_only_noise(c, self.data)
        samples, metadata, mode = self._source
        bar, race = _SharedBar(say), Race()
        scale = 1.0 - POLISH_SHARE * bool(eff.polished)    # the starts' part of the bar
        user_stop = should_stop or (lambda: False)

        def refit_from(what: str, model: DamperModel, n_iter: int, share: float,
                       full_every: int = 1, from_states=None, polish=()) -> RefitResult:
            """Refit from `model` and the start's states (or `from_states`), filling `share` of
            the bar (`_refit_ticks`); stopped early when it cannot catch the best start
            (`fits.diagnosis.race`)."""
            part = bar.part(share)
            part(0.0, f"{effect}: {what}")
            entrant = race.entrant(n_iter)
            iterated, simulated = _refit_ticks(part, n_iter, f"{effect}: {what}")
            res = refit(self.data, model, states=states if from_states is None else from_states,
                        effects_to_fit=[effect], polish=polish, max_iter=n_iter,
                        full_every=full_every,
                        should_stop=_any_stop(should_stop, entrant.should_stop),
                        on_iter=iterated, on_eval=simulated, on_cost=entrant.at)
            part(1.0, f"{effect}: {what}, done" if entrant.stopped_at is None else
                 f"{effect}: {what}, stopped at iteration {entrant.stopped_at}: it cannot catch "
                 "the best start")
            return res

        multi = fresh and eff.engine_start
        centred = fresh or loop_shape_at_an_end(start)
        warm, cold = (0.25 + 0.45 * (not multi), 0.2) if fresh else (0.6 - 0.1 * centred, 0.4)
        if cold_done:            # the ranking's candidate is already the better of both
            warm += cold
        # the longest (full Jacobians) and the cold start first: on a long record the cold one
        # is the usual winner, and a leader found early stops the hopeless starts early
        jobs = []
        if centred:
            jobs.append(lambda: refit_from("loop shape centred", with_centred_loop_shape(start),
                                           max_iter, scale * 0.1))
        if not cold_done:
            jobs.append(lambda: refit_from("from the loops' rough model", self.cold_model(effect),
                                           COLD_ITER, scale * cold, 3))
        jobs.append(lambda: refit_from("from the ranking's candidate", start, max_iter,
                                       scale * warm, 3))
        if multi:
            def from_multi_start() -> RefitResult | None:
                part = bar.part(scale * 0.36)
                other = None if samples is None else base_from_fitter(
                    samples, metadata, mode, [*self.model.effects, effect],
                    should_stop=should_stop,
                    progress=lambda f, m: part(f, f"{effect}: multi-start fit: {m}"))
                if other is None:
                    return None
                return refit_from("from the multi-start fit", with_field_lag(other, self.data),
                                  max_iter, scale * 0.09)
            jobs.append(from_multi_start)
        with ThreadPoolExecutor(THREADS) as lanes, single_thread_blas():
            results = [r for r in lanes.map(lambda job: job(), jobs) if r is not None]
        best = min(results, key=lambda res: res.rss_train)      # the earlier of equals
        if eff.polished and not user_stop():
            freed = ", ".join(eff.polished)
            last = refit_from(f"the best start, with {freed} freed", best.model, max_iter,
                              POLISH_SHARE, 3, from_states=best.states, polish=[effect])
            best = min((best, last), key=lambda res: res.rss_train)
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
        base = self.history[0].to_dict()
        out = {"base": {k: base[k] for k in ("rmse_N", "validation_rmse_N", "bic", "n_params")},
               "model_effects": {k: dict(v) for k, v in self.model.effects.items()},
               "history": [h.to_dict() for h in self.history]}
        if ranking is not None:
            r = ranking.to_dict()
            out.update({k: r[k] for k in ("candidates", "verdict", "rule", "finding", "field_lag",
                                          "reference")}, ranking_seconds=r["seconds"])
        return out
