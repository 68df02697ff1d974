"""Diagnosis sweep on the simulated rig: for each catalogue effect (and none), several seeds.

    python -m benchmarks.diagnosis [--seeds 10] [--short] [--effects a b ...] [--jobs 2]

For each case the rig records a session with the effect hidden in the damper; the diagnosis
sees only the recorded channels, fits the base model from a data-driven guess, ranks the eight
candidates and, when it names one, adds it. The table gives, per effect, how often the verdict
named the injected effect (for "none": how often it named nothing), and the validation RMSE
before and after, against the noise floor (RMS of measured − true force on held-out samples,
mean removed: the best any model can do).

The helpers here (magnitudes, protocols, `simulated_session`, `diagnose_case`) are also what
tests/test_diagnosis_sim.py runs on shorter records.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

#: Injected magnitudes, as fractions of the force peak-to-peak (≈ 3.1 kN), RMS / 99th percentile
#: / max of the change (short records, `effect_size`): fluid inertia 1.0/2.1/2.1 %, Coulomb
#: 1.3/1.3/1.3 %, gas spring 1.3/2.6/2.6 %, asymmetry 1.3/2.6/2.6 %, free play 3.6/19/33 %,
#: current lag 1.6/8.9/16 %, thermal fade 0.5/1.3/1.8 %, skew 0.8/5.3/6.3 %. Free play and
#: current lag exceed 10 % only for a few ms after reversals / current steps, where the force
#: swings through its whole range and the effect delays that swing.
MAGNITUDES: dict[str, dict[str, float]] = {
    "fluid_inertia": {"mass_kg": 10.0},              # ≈ 63 N at 4 Hz ± 10 mm
    "coulomb_friction": {"force_N": 40.0},           # ± 40 N, current independent
    "gas_spring": {"stiffness_N_m": 5000.0, "gas_length_m": 0.03},   # ≈ +80/−33 N at ±10 mm
    "asymmetric_damping": {"asymmetry": 0.05},       # rebound/compression 1.05/0.95
    "free_play": {"gap_m": 0.0003},                  # 0.3 mm of backlash
    "current_lag": {"tau_s": 0.02},                  # 20 ms more field lag than η's 10 ms
    "thermal_fade": {"fade_per_kJ": 0.01},           # −1 %/kJ of viscous force
    "channel_skew": {"delay_s": 0.001},              # force channel 1 ms late
    "valve_asymmetry": {"viscous_asymmetry": 0.1, "yield_asymmetry": 0.05},   # c0 ±10 %, α ±5 %
    "series_compliance": {"compliance_m_N": 5.0e-8},  # a 20 MN/m mount in the load path
}
CASES = ("none",) + tuple(MAGNITUDES)


#: Shorter records for CI (`short=True`): fewer steps, 500 Hz sampling (the rig and the
#: diagnosis both run on that grid), about 10 % of the standard protocol's samples.
SHORT_RATE_HZ = 500.0


def _protocol(steps, name: str, rate: float = 1000.0):
    from workbench.protocol import Protocol, Step
    return Protocol(steps=tuple(Step(**s) for s in steps), name=name, ramp_s=1.0,
                    sample_rate_Hz=rate)


def standard(short: bool = False):
    """The standard protocol; `short`: 0, 0.5, 1 A × 1, 4 Hz × 2.5 s at 500 Hz (for CI)."""
    from workbench.protocol import standard_protocol
    if not short:
        return standard_protocol()
    return _protocol([dict(current_A=c, frequency_Hz=f, amplitude_m=0.01, duration_s=2.5,
                           settle_s=0.5) for c in (0.0, 0.5, 1.0) for f in (1.0, 4.0)],
                     "standard-short", SHORT_RATE_HZ)


def current_steps(short: bool = False):
    """Current steps while stroking: at 1, 2 and 4 Hz the current jumps every 0.75 s."""
    seq = (0.0, 1.0, 0.25, 0.75, 0.5, 1.0, 0.0, 0.5)
    freqs = (1.0, 4.0) if short else (1.0, 2.0, 4.0)
    steps = []
    for f in freqs:
        for k, c in enumerate(seq):
            steps.append(dict(current_A=c, frequency_Hz=f, amplitude_m=0.01, duration_s=0.75,
                              settle_s=0.5 if (k == 0 and not steps) else 0.0))
    return _protocol(steps, "current-steps", SHORT_RATE_HZ if short else 1000.0)


def hot_run(short: bool = False):
    """A short characterisation then a long hot run at 1 A, 4 Hz (the damper heats up)."""
    dur = 2.0 if short else 3.0
    base = [dict(current_A=c, frequency_Hz=f, amplitude_m=0.01, duration_s=dur, settle_s=0.5)
            for c in (0.0, 0.5, 1.0) for f in (1.0, 4.0)]
    hot = dict(current_A=1.0, frequency_Hz=4.0, amplitude_m=0.01,
               duration_s=25.0 if short else 60.0, settle_s=0.0)
    tail = dict(current_A=0.5, frequency_Hz=2.0, amplitude_m=0.01, duration_s=4.0 if short
                else 6.0, settle_s=0.0)
    return _protocol(base + [hot, tail], "hot-run", SHORT_RATE_HZ if short else 1000.0)


def protocol_for(case: str, short: bool = False):
    if case == "current_lag":
        return current_steps(short)
    if case == "thermal_fade":
        return hot_run(short)
    return standard(short)


def simulated_session(case: str, seed: int, short: bool = False):
    """(samples, metadata) from the simulated rig with `case` injected (or none)."""
    from drivers.simrig import simulate_session
    effects = {} if case == "none" else {case: dict(MAGNITUDES[case])}
    return simulate_session(protocol_for(case, short), effects=effects, seed=seed)


def recorded_session(case: str, seed: int, short: bool = False):
    """`simulated_session` as the diagnosis sees it: the injected truth taken out."""
    samples, meta = simulated_session(case, seed, short)
    return samples, {k: v for k, v in meta.items() if k != "simulation"}


def true_model(case: str):
    from fits.model.damper import DamperModel
    from fits.spencer.parameters import sim_rig_damper
    effects = {} if case == "none" else {case: dict(MAGNITUDES[case])}
    return DamperModel(sim_rig_damper(), effects)


def effect_size(case: str, samples) -> dict[str, float]:
    """How much the effect changes the force, over the session's force peak-to-peak: RMS,
    99th percentile and maximum of |with − without| on the scored samples."""
    if case == "none":
        return {"rms": 0.0, "p99": 0.0, "max": 0.0}
    from fits.diagnosis.ranking import DiagnosisData, simulate_force
    data = DiagnosisData.from_samples(samples)
    diff = np.abs(simulate_force(true_model(case), data)
                  - simulate_force(true_model("none"), data))[data.scored]
    ptp = float(np.ptp(data.force_N[data.scored]))
    return {"rms": float(np.sqrt(np.mean(diff ** 2))) / ptp,
            "p99": float(np.percentile(diff, 99)) / ptp, "max": float(diff.max()) / ptp}


def noise_floor(case: str, data) -> float:
    """Validation RMS of measured − true force, offset removed: no model can do better."""
    from fits.diagnosis.ranking import simulate_force
    e = (data.force_N - simulate_force(true_model(case), data))[data.valid]
    return float(np.sqrt(np.mean((e - e.mean()) ** 2)))


def no_effect_floor(seed: int, short: bool = False) -> float:
    """The floor of the effect-free session of the same seed (the issue's yardstick)."""
    from fits.diagnosis.ranking import DiagnosisData
    samples, meta = recorded_session("none", seed, short)
    return noise_floor("none", DiagnosisData.from_samples(samples, metadata=meta))


def diagnose_case(case: str, seed: int, short: bool = False, add: bool = True,
                  effects=None) -> dict:
    """Diagnose one simulated session; `effects` limits the ranking to those candidates
    (default: the whole catalogue)."""
    from fits.diagnosis.ranking import Diagnosis
    samples, meta = recorded_session(case, seed, short)
    tic = time.perf_counter()
    diag = Diagnosis.start(samples, metadata=meta)
    t_base = time.perf_counter() - tic
    ranking = diag.rank(effects=effects)
    t_rank = time.perf_counter() - tic - t_base
    out = {"case": case, "seed": seed, "verdict": ranking.verdict,
           "correct": ranking.verdict == (None if case == "none" else case),
           "base_validation_rmse_N": diag.history[0].validation_rmse_N,
           "floor_N": noise_floor(case, diag.data),
           "candidates": [(c.effect, round(c.score.validation_rmse_N, 3), round(c.delta_bic, 1),
                           c.significant) for c in ranking.candidates],
           "seconds_base": t_base, "seconds_rank": t_rank}
    after = diag.history[0].validation_rmse_N
    if ranking.verdict and add:
        after = diag.add(ranking.verdict).validation_rmse_N
    out["after_validation_rmse_N"] = after
    out["after_over_floor"] = after / out["floor_N"]
    out["seconds_total"] = time.perf_counter() - tic
    return out


def _job(args):
    return diagnose_case(*args)


def main(argv=()) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.diagnosis", description=__doc__)
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--short", action="store_true", help="the shorter CI records")
    ap.add_argument("--effects", nargs="+", default=list(CASES))
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--json", help="also write all results to this file")
    args = ap.parse_args(argv)
    # seed-major order: a sweep stopped early still covers every case
    jobs = [(c, s, args.short) for s in range(args.first_seed, args.first_seed + args.seeds)
            for c in args.effects]
    results = []

    def record(r):
        print(f"  {r['case']:20s} seed {r['seed']}: verdict {r['verdict']}, "
              f"{r['base_validation_rmse_N']:.2f} → {r['after_validation_rmse_N']:.2f} N "
              f"(floor {r['floor_N']:.2f}), {r['seconds_total']:.0f} s", file=sys.stderr)
        results.append(r)
        if args.json:                       # rewritten as results come in (long sweeps)
            with open(args.json, "w") as fh:
                json.dump(results, fh, indent=1)

    if args.jobs > 1:
        with ProcessPoolExecutor(args.jobs) as ex:
            for r in ex.map(_job, jobs):
                record(r)
    else:
        for j in jobs:
            record(_job(j))
    print(table(results))
    return 0


def table(results) -> str:
    """Markdown table per case. "own floor" is the case's noise floor (the true model on the
    same channels); "no-effect floor" the floor of the effect-free session of the same seed."""
    none_floor = {r["seed"]: r["floor_N"] for r in results if r["case"] == "none"}
    lines = ["| injected effect | correct verdicts | validation RMSE before → after [N] "
             "| after / own floor (worst) | after / no-effect floor (worst) "
             "| wall time per session [s] (median) |",
             "|---|---|---|---|---|---|"]
    for case in dict.fromkeys(r["case"] for r in results):
        rs = [r for r in results if r["case"] == case]
        ok = sum(r["correct"] for r in rs)
        before = np.median([r["base_validation_rmse_N"] for r in rs])
        after = np.median([r["after_validation_rmse_N"] for r in rs])
        worst = max(r["after_over_floor"] for r in rs)
        vs_none = [r["after_validation_rmse_N"] / none_floor[r["seed"]] for r in rs
                   if r["seed"] in none_floor]
        vs_none_text = f"{max(vs_none):.2f}" if vs_none else "–"
        secs = np.median([r["seconds_total"] for r in rs])
        lines.append(f"| {case} | {ok}/{len(rs)} | {before:.2f} → {after:.2f} | {worst:.2f} "
                     f"| {vs_none_text} | {secs:.0f} |")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
