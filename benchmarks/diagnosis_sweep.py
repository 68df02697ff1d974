"""Diagnosis sweep over two hidden-effect generators: the simulated rig and generator B.

    python -m benchmarks.diagnosis_sweep [--generators rig b] [--seeds 10] [--short]
                                         [--cases ...] [--workers 2] [--json OUT] [--direct]

"rig" is the project's simulated rig (`benchmarks.diagnosis.recorded_session`), whose effect
laws are the diagnosis's own catalogue; "b" is `benchmarks.generator_b`, written apart from it
(other laws for the same physics, other noise, other rates), so its table shows whether the
diagnosis generalises. Generator B's recording is written as one CSV file the way a rig exports
it and read back through the project's importer (`sessions.importers.import_files`, what
`workbench import` runs), so the diagnosis sees a lab file; `--direct` hands it the generated
table and metadata instead.

Each session: `Diagnosis.start`, `rank()`, and when there is a verdict `add(verdict)`. Recorded:
the verdict and whether it is right (for "none": no verdict; for generator B's phase_lead: any
name containing "lead", "lag" or "skew"), the held-out RMSE before and after, the clean floor —
held-out RMS (mean removed) of measured − true force on the same seed's recording without the
effect, on the diagnosis's own held-out rows — and the seconds of start, rank and add. Sessions
run on a Dask LocalCluster (processes, one thread each); results are written to --json as they
arrive. The tables are judged against: ≥ 9 of 10 seeds named per effect, no verdict on clean
sessions, after ≤ 1.5 × the clean floor.
"""
from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import tempfile
import time
import traceback
from pathlib import Path

import numpy as np

GENERATORS = ("rig", "b")
TARGET_NAMED = 0.9
TARGET_FLOOR_RATIO = 1.5
#: generator B's phase_lead has no catalogue entry of its own: any of these in the name counts
PHASE_LEAD_WORDS = ("lead", "lag", "skew")
#: catalogue names that count as right for a generator-B case besides the case's own name
#: (generator B's asymmetry is a valve asymmetry of c0 and α, which the catalogue now has)
B_ALIASES: dict[str, tuple[str, ...]] = {"asymmetric_damping": ("valve_asymmetry",)}


def cases_of(generator: str) -> tuple[str, ...]:
    if generator == "rig":
        from benchmarks.diagnosis import CASES
        return tuple(CASES)
    if generator == "b":
        from benchmarks.generator_b import CASES
        return tuple(CASES)
    raise ValueError(f"unknown generator {generator!r}; choose from {', '.join(GENERATORS)}")


def is_correct(generator: str, case: str, verdict: str | None) -> bool:
    if case == "none":
        return verdict is None
    if verdict is None:
        return False
    if generator == "b" and case == "phase_lead":
        return any(w in verdict for w in PHASE_LEAD_WORDS)
    accepted = (case,) + (B_ALIASES.get(case, ()) if generator == "b" else ())
    return verdict in accepted


def _rms_centred(e: np.ndarray) -> float:
    e = np.asarray(e, dtype=float)
    return float(np.sqrt(np.mean((e - e.mean()) ** 2))) if e.size else float("nan")


# --- the sessions ------------------------------------------------------------------------------

def rig_session(case: str, seed: int, short: bool):
    """(samples, metadata, floors) for the simulated rig; floors(diag) → (clean, own)."""
    from benchmarks.diagnosis import noise_floor, protocol_for, recorded_session, true_model
    from drivers.simrig import simulate_session
    from fits.diagnosis.ranking import DiagnosisData, simulate_force

    samples, meta = recorded_session(case, seed, short)

    def floors(diag):
        clean, clean_meta = simulate_session(protocol_for(case, short), effects={}, seed=seed)
        if len(clean) != len(samples):
            raise RuntimeError("the clean recording has other rows than the session")
        data = DiagnosisData.from_samples(clean, metadata={k: v for k, v in clean_meta.items()
                                                           if k != "simulation"})
        e = (data.force_N - simulate_force(true_model("none"), data))[diag.data.valid]
        return _rms_centred(e), noise_floor(case, diag.data)

    return samples, meta, floors, {}


def b_session(case: str, seed: int, short: bool, direct: bool = False, workdir=None):
    """(samples, metadata, floors, extra) for generator B, through the rig's CSV file and the
    project's importer unless `direct`."""
    from benchmarks.generator_b import align_rows, effect_size, generate, write_csv

    tic = time.perf_counter()
    gen = generate(case, seed, short)
    extra = {"seconds_generate": time.perf_counter() - tic,
             "effect_rms_over_ptp": effect_size(gen)["rms"], "truth": _jsonable(gen.truth)}
    if direct:
        samples, meta = gen.samples, gen.metadata
        rows = np.arange(len(samples))
    else:
        from sessions.importers import import_files
        tic = time.perf_counter()
        with tempfile.TemporaryDirectory(dir=workdir) as tmp:
            csv = write_csv(gen, Path(tmp) / f"{case}-seed{seed}.csv")
            session = import_files([csv], Path(tmp) / "session")
            samples, meta = session.samples, session.metadata
        extra["seconds_import"] = time.perf_counter() - tic
        extra["imported_segments"] = [
            {k: s.get(k) for k in ("current_A", "frequency_Hz", "start_s", "stop_s")}
            | {"transients": [t["kind"] for t in s.get("transients") or []]}
            for s in meta.get("segments") or []]
        rows = align_rows(samples["time_s"].to_numpy(), gen)
    force = samples["force_N"].to_numpy()

    def floors(diag):
        valid = diag.data.valid
        clean = _rms_centred(gen.clean_noise_N[rows][valid])
        own = _rms_centred((force - gen.true_force_N[rows])[valid])
        return clean, own

    return samples, meta, floors, extra


def _jsonable(d):
    if isinstance(d, dict):
        return {k: _jsonable(v) for k, v in d.items()}
    if isinstance(d, list | tuple):
        return [_jsonable(v) for v in d]
    if isinstance(d, np.generic):
        return d.item()
    return d


def run_job(generator: str, case: str, seed: int, short: bool, direct: bool = False) -> dict:
    """One session: generate, diagnose, score. Never raises: a failure is recorded."""
    out = {"generator": generator, "case": case, "seed": seed, "short": short,
           "via": "direct" if (direct or generator == "rig") else "csv import"}
    try:
        if generator == "rig":
            samples, meta, floors, extra = rig_session(case, seed, short)
        else:
            samples, meta, floors, extra = b_session(case, seed, short, direct)
        out.update(extra)
        from fits.diagnosis.ranking import Diagnosis
        tic = time.perf_counter()
        diag = Diagnosis.start(samples, metadata=meta)
        out["seconds_start"] = time.perf_counter() - tic
        tic = time.perf_counter()
        ranking = diag.rank()
        out["seconds_rank"] = time.perf_counter() - tic
        verdict = ranking.verdict
        out["verdict"] = verdict
        # the finding is the verdict, or a current lag the base carries as its own η
        out["finding"] = ranking.finding
        out["field_lag"] = None if ranking.field_lag is None else ranking.field_lag.to_dict()
        out["correct"] = is_correct(generator, case, ranking.finding)
        out["candidates"] = [(c.effect, round(c.score.validation_rmse_N, 3),
                              round(c.delta_bic, 1), bool(c.significant))
                             for c in ranking.candidates]
        out["before_N"] = diag.history[0].validation_rmse_N
        out["seconds_add"] = 0.0
        if verdict:
            tic = time.perf_counter()
            diag.add(verdict)
            out["seconds_add"] = time.perf_counter() - tic
        out["after_N"] = diag.history[-1].validation_rmse_N
        out["n_train"], out["n_valid"] = diag.data.n_train, int(diag.data.valid.sum())
        out["clean_floor_N"], out["own_floor_N"] = floors(diag)
        floor = out["clean_floor_N"]
        out["after_over_clean_floor"] = out["after_N"] / floor if floor > 0 else float("inf")
    except Exception as exc:        # noqa: BLE001 - one failed session must not end the sweep
        out["error"] = f"{type(exc).__name__}: {exc}"
        out["traceback"] = traceback.format_exc()
    return out


# --- the sweep ---------------------------------------------------------------------------------

def jobs_of(generators, cases, seeds, short, direct):
    """Seed-major order: a sweep stopped early still covers every case."""
    jobs = []
    for seed in seeds:
        for g in generators:
            known = cases_of(g)
            for c in cases or known:
                if c in known:
                    jobs.append((g, c, seed, short, direct))
    return jobs


def _say(r: dict) -> str:
    head = f"  [{r['generator']}] {r['case']:20s} seed {r['seed']}: "
    if "error" in r:
        return head + "ERROR " + r["error"]
    return (head + f"verdict {r['verdict']} ({'right' if r['correct'] else 'wrong'}), "
            f"{r['before_N']:.2f} → {r['after_N']:.2f} N (clean floor {r['clean_floor_N']:.2f}),"
            f" {r['seconds_start']:.0f}/{r['seconds_rank']:.0f}/{r['seconds_add']:.0f} s")


def main(argv=()) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.diagnosis_sweep",
                                 description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--generators", nargs="+", default=list(GENERATORS), choices=GENERATORS)
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--short", action="store_true", help="the shorter CI records")
    ap.add_argument("--cases", nargs="+", default=None,
                    help="cases to run (each generator runs those it has)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", help="write all results to this file, rewritten as they arrive")
    ap.add_argument("--direct", action="store_true",
                    help="generator B: hand the diagnosis the generated table, no CSV import")
    args = ap.parse_args(argv)
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    jobs = jobs_of(args.generators, args.cases, seeds, args.short, args.direct)
    if not jobs:
        print("no sessions to run", file=sys.stderr)
        return 2
    results: list[dict] = []

    def record(r):
        print(_say(r), file=sys.stderr, flush=True)
        results.append(r)
        if args.json:
            tmp = Path(args.json).with_suffix(".tmp")
            tmp.write_text(json.dumps(results, indent=1, default=_json_default))
            os.replace(tmp, args.json)

    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")         # inherited by the workers
    from dask.distributed import Client, LocalCluster, as_completed

    from benchmarks import diagnosis_sweep as this  # by reference, not by value (__main__)
    print(f"{len(jobs)} sessions on {args.workers} worker(s)", file=sys.stderr, flush=True)
    tic = time.perf_counter()
    with LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True,
                      dashboard_address=None, silence_logs=logging.ERROR) as cluster, \
            Client(cluster) as client:
        futures = [client.submit(this.run_job, *job, pure=False) for job in jobs]
        for fut in as_completed(futures):
            record(fut.result())
    print(f"sweep took {time.perf_counter() - tic:.0f} s", file=sys.stderr)
    order = {(j[0], j[1]): k for k, j in enumerate(jobs)}
    results.sort(key=lambda r: (order[(r["generator"], r["case"])], r["seed"]))
    for g in args.generators:
        rs = [r for r in results if r["generator"] == g]
        if rs:
            print(f"\n### generator {g}" + (" (short records)" if args.short else "") + "\n")
            print(table(rs))
    return 0


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def table(results: list[dict]) -> str:
    """One Markdown row per case: named (k/n), held-out before → after (median), after over
    the clean floor (worst), seconds (median start / rank / add)."""
    lines = ["| case | named (k/n) | held-out before → after [N] (median) "
             "| after / clean floor (worst) | seconds (median start / rank / add) |",
             "|---|---|---|---|---|"]
    for case in dict.fromkeys(r["case"] for r in results):
        rs = [r for r in results if r["case"] == case]
        ok = [r for r in rs if "error" not in r]
        failed = len(rs) - len(ok)
        named = f"{sum(r['correct'] for r in ok)}/{len(rs)}"
        wrong = sorted({str(r.get("finding", r["verdict"])) for r in ok if not r["correct"]
                        or (case == "phase_lead")})
        if wrong:
            named += f" ({', '.join(wrong)})"
        if failed:
            named += f", {failed} failed"
        if not ok:
            lines.append(f"| {case} | {named} | – | – | – |")
            continue
        med = {key: float(np.median([r[key] for r in ok])) for key in (
            "before_N", "after_N", "seconds_start", "seconds_rank", "seconds_add")}
        worst = max(r["after_over_clean_floor"] for r in ok)
        lines.append(f"| {case} | {named} | {med['before_N']:.2f} → {med['after_N']:.2f} "
                     f"| {worst:.2f} | {med['seconds_start']:.0f} / {med['seconds_rank']:.0f} / "
                     f"{med['seconds_add']:.0f} |")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
