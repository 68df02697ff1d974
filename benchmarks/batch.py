"""`workbench batch` on many short simulated sessions: serial against local Dask workers, the
per-session cost, the scheduler's overhead, a paper estimate for a 64-worker cluster on 10,000
sessions, and a check of that estimate by simulation with Dask itself.

    python -m benchmarks.batch [--sessions 200] [--workers 2] [--sim-tasks 10000] [--quick]

1. 200 sessions (2 current levels × 1.5 s at 500 Hz, dampers varied around the simulated
   rig's, a few with a c0 far off) are fitted per level by the same task function
   (`workbench.batch.tasks.run_task`): in a plain loop in this process, then through
   `workbench.batch.runner.run_batch` on a 2-worker LocalCluster (rows stored as they come).
2. The scheduler's cost per task: many no-op tasks (growing counts), and the gaps between
   consecutive tasks on a worker in `distributed`'s task stream of the real run.
3. The paper estimate for W = 64 workers, N = 10,000 sessions (the formula is printed).
4. The check: a LocalCluster of 64 worker threads (4 processes × 16 threads) runs N tasks
   that sleep for the measured per-session time and return a real row, consumed as the runner
   does (as_completed in batches, one durable part per batch of rows). Sleeping tasks use no
   CPU, so a 2-core machine can stand in for 64 cores for everything except the compute
   itself: the scheduler, the transfers and the client's row loop are real; the scheduler
   sees 4 workers of 16 threads, not 64 of one.

Figures move with the machine's load; the numbers in the README come from one run.
"""
from __future__ import annotations

import argparse
import math
import os
import statistics
import tempfile
import time
from dataclasses import replace
from pathlib import Path

PROTOCOL_STEPS = ((0.0, 2.0, 0.005, 1.5, 0.5), (0.5, 2.0, 0.005, 1.5, 0.5))
OUTLIER_EVERY = 50            # every 50th damper has its c0 40 % off


def build_archive(root: Path, n: int, seed: int = 0) -> list[Path]:
    import numpy as np

    from drivers.simrig import simulate_session
    from fits.spencer.parameters import sim_rig_damper
    from sessions.store import write_session
    from workbench.protocol import Protocol, Step

    protocol = Protocol(steps=tuple(Step(c, f, a, duration_s=d, settle_s=s)
                                    for c, f, a, d, s in PROTOCOL_STEPS),
                        name="batch-bench", sample_rate_Hz=500.0, ramp_s=0.2)
    rng = np.random.default_rng(seed)
    base = sim_rig_damper()
    paths = []
    for k in range(n):
        f = rng.lognormal(0.0, 0.03, size=3)
        off = 1.4 if k % OUTLIER_EVERY == OUTLIER_EVERY - 1 else 1.0
        damper = replace(base, c0a=base.c0a * f[0] * off, c0b=base.c0b * f[0] * off,
                         alpha_a=base.alpha_a * f[1], alpha_b=base.alpha_b * f[1],
                         c1a=base.c1a * f[2], c1b=base.c1b * f[2])
        samples, meta = simulate_session(protocol, seed=k, damper=damper)
        meta["damper_id"] = f"D{k:04d}"
        paths.append(write_session(root / f"s{k:04d}", samples, meta).path)
    return paths


def noop(x):
    return x


def sleeping_row(index: int, seconds: float, row: dict) -> dict:
    """A stand-in for one session's task: as long as one, returns a row as large as one."""
    time.sleep(seconds)
    return {**row, "session_path": f"/sim/{index:06d}"}


def serial(paths, settings) -> list[float]:
    from workbench.batch.tasks import run_task

    run_task("fit", paths[0], settings)                  # warm-up (imports, kernels)
    out = []
    for p in paths:
        t0 = time.perf_counter()
        row = run_task("fit", p, settings)
        out.append(time.perf_counter() - t0)
        assert row["status"] == "ok", row["reason"]
    return out


def stream_figures(stream: list[dict], nthreads: dict[str, int]) -> dict:
    """Per-task compute time, the idle gap between consecutive tasks on one-thread workers,
    and the share of the worker threads' time spent computing."""
    computes, by_worker = [], {}
    for t in stream:
        for ss in t.get("startstops", ()):
            if ss.get("action") == "compute":
                computes.append(ss["stop"] - ss["start"])
                by_worker.setdefault(t["worker"], []).append((ss["start"], ss["stop"]))
    gaps = []
    busy = 0.0
    first, last = math.inf, -math.inf
    for worker, spans in by_worker.items():
        spans.sort()
        if nthreads.get(worker, 1) == 1:
            gaps += [b[0] - a[1] for a, b in zip(spans, spans[1:])]
        busy += sum(b - a for a, b in spans)
        first, last = min(first, spans[0][0]), max(last, spans[-1][1])
    span = max(last - first, 1e-9)
    threads = sum(nthreads.values()) or 1
    return {"compute_mean": statistics.fmean(computes) if computes else math.nan,
            "compute_median": statistics.median(computes) if computes else math.nan,
            "gap_median": statistics.median(gaps) if gaps else math.nan,
            "gap_mean": statistics.fmean(gaps) if gaps else math.nan,
            "utilisation": busy / (threads * span) if by_worker else math.nan,
            "tasks_per_s": len(computes) / span if computes else math.nan}


def noop_overhead(client, counts) -> list[tuple[int, float]]:
    """(tasks, wall seconds per task) for `n` no-op tasks submitted at once and awaited."""
    from distributed import as_completed, wait

    wait(client.map(noop, range(50), pure=False))       # warm
    out = []
    for n in counts:
        t0 = time.perf_counter()
        futures = client.map(noop, range(n), pure=False)
        for batch in as_completed(futures, with_results=True).batches():
            for f, _r in batch:
                f.release()
        out.append((n, (time.perf_counter() - t0) / n))
    return out


def append_cost(row: dict, n: int = 200) -> float:
    """Seconds the client spends storing one row (durable Parquet part)."""
    from workbench.batch.results import ResultsStore

    with tempfile.TemporaryDirectory() as d, ResultsStore(Path(d) / "r.parquet") as store:
        t0 = time.perf_counter()
        for k in range(n):
            store.append({**row, "session_path": f"/x/{k}"})
        return (time.perf_counter() - t0) / n


def consume_like_runner(client, futures, store) -> float:
    from distributed import as_completed

    t0 = time.perf_counter()
    for batch in as_completed(futures, with_results=True).batches():
        rows = [r for _f, r in batch]
        for f, _r in batch:
            f.release()
        store.append_rows(rows)
    return time.perf_counter() - t0


def estimate(n: int, w: int, t: float, gap: float, sched: float, client_row: float,
             start: float) -> dict:
    waves = math.ceil(n / w)
    compute_bound = waves * (t + gap)
    throughput_bound = n * max(sched, client_row)
    return {"waves": waves, "compute_bound": compute_bound, "throughput_bound": throughput_bound,
            "total": start + max(compute_bound, throughput_bound)}


def simulate(plan: list[tuple[int, float]], row: dict, processes: int, threads: int,
             out_dir: Path) -> list[dict]:
    """(tasks, seconds each) runs on a cluster of `processes` × `threads` sleeping workers."""
    from distributed import Client, LocalCluster, get_task_stream

    from workbench.batch.results import ResultsStore

    t0 = time.perf_counter()
    cluster = LocalCluster(n_workers=processes, threads_per_worker=threads, processes=True,
                           dashboard_address=None, silence_logs=50)
    out = []
    with cluster, Client(cluster) as client:
        client.wait_for_workers(processes)
        start = time.perf_counter() - t0
        shared = client.scatter(row, broadcast=True)
        for n, seconds in plan:
            with ResultsStore(out_dir / f"sim-{n}.parquet") as store, \
                    get_task_stream(client) as ts:
                t1 = time.perf_counter()
                futures = client.map(sleeping_row, range(n), [seconds] * n, [shared] * n,
                                     pure=False)
                consume_like_runner(client, futures, store)
                wall = time.perf_counter() - t1
                t2 = time.perf_counter()
                store.consolidate()
                consolidate = time.perf_counter() - t2
            out.append({"n": n, "seconds": seconds, "wall": wall, "consolidate": consolidate,
                        "start": start,
                        **stream_figures(ts.data, client.nthreads())})
    return out


def _fmt(x: float, unit: str = "s") -> str:
    if not math.isfinite(x):
        return "–"
    if unit == "ms":
        return f"{1e3 * x:.1f} ms"
    return f"{x:.2f} s" if x < 100 else f"{x:.0f} s"


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.batch")
    ap.add_argument("--sessions", type=int, default=200)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--sim-tasks", type=int, default=10_000)
    ap.add_argument("--sim-compress", type=float, default=4.0,
                    help="the large simulated run sleeps t / this (default 4: four times the "
                         "real rate, a harder test of the overheads)")
    ap.add_argument("--quick", action="store_true", help="40 sessions, 1,280 simulated tasks")
    ap.add_argument("--keep", metavar="DIR", help="keep the archive and results here")
    args = ap.parse_args(argv)
    if args.quick:
        args.sessions, args.sim_tasks = 40, 1280

    from distributed import Client, get_task_stream

    from workbench.batch.population import load_population, write_report
    from workbench.batch.results import load_results
    from workbench.batch.runner import local_cluster, run_batch
    from workbench.batch.tasks import normalise_fit, warm_up

    root = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="batch-bench-"))
    root.mkdir(parents=True, exist_ok=True)
    print(f"machine: {os.cpu_count()} cores; load average {os.getloadavg()[0]:.2f}; "
          f"working in {root}")
    t0 = time.perf_counter()
    paths = build_archive(root / "archive", args.sessions)
    print(f"built {len(paths)} sessions in {time.perf_counter() - t0:.1f} s")
    settings = normalise_fit({})

    loads = {"serial": os.getloadavg()[0]}
    per = serial(paths, settings)
    serial_total = sum(per)
    loads["workers"] = os.getloadavg()[0]
    print(f"serial: {serial_total:.1f} s, {statistics.fmean(per):.3f} s per session")

    t0 = time.perf_counter()
    out = root / "results.parquet"
    with local_cluster(args.workers) as cluster, Client(cluster) as client:
        client.wait_for_workers(args.workers)
        start_s = time.perf_counter() - t0
        t1 = time.perf_counter()
        client.gather(client.map(warm_up, ["fit"] * args.workers, pure=False))
        warm_s = time.perf_counter() - t1
        with get_task_stream(client) as ts:
            t2 = time.perf_counter()
            outcome = run_batch("fit", paths, settings, out, client=client, progress=False)
            dask_wall = time.perf_counter() - t2
        real = stream_figures(ts.data, client.nthreads())
        noops = noop_overhead(client, (500, 2000, 5000) if not args.quick else (500, 2000))
    print(f"{args.workers} workers: {dask_wall:.1f} s ({outcome.ok} ok, {outcome.failed} failed)")
    rows = load_results(out)
    pop = load_population(out)
    report = write_report(pop, root / "population.html")
    flagged = sorted(pop.dampers.loc[pop.dampers["outliers"] > 0, "damper_id"])
    pop_c = load_population(out, judged=["c0", "c1", "alpha"])
    flagged_c = sorted(pop_c.dampers.loc[pop_c.dampers["outliers"] > 0, "damper_id"])
    planted = [f"D{k:04d}" for k in range(len(paths)) if k % OUTLIER_EVERY == OUTLIER_EVERY - 1]
    row = rows[rows["status"] == "ok"].iloc[0].to_dict()
    row = {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in row.items()}
    c_row = append_cost(row)
    sched = noops[-1][1]

    t_worker = real["compute_mean"]
    gap = real["gap_median"]
    n_big, w_big = 10_000, 64
    paper = estimate(n_big, w_big, t_worker, gap, sched, c_row, start_s)

    processes, threads = 4, 16
    loads["simulation"] = os.getloadavg()[0]
    plan = [(w_big * 10, t_worker), (args.sim_tasks, t_worker / args.sim_compress)]
    sims = simulate(plan, row, processes, threads, root)
    loads["end"] = os.getloadavg()[0]

    print()
    print(f"### Batch fit, {len(paths)} sessions ({PROTOCOL_STEPS[0][3] * 2:g} s of 500 Hz "
          f"record each, per-level fit), {os.cpu_count()}-core machine")
    print()
    print("| figure | value |")
    print("|---|---|")
    print(f"| serial (one process, warm), total | {_fmt(serial_total)} |")
    print(f"| serial, per session (mean / median) | {_fmt(statistics.fmean(per))} / "
          f"{_fmt(statistics.median(per))} |")
    print(f"| {args.workers} local workers, batch wall time (warm cluster) | {_fmt(dask_wall)} "
          f"(speed-up {serial_total / dask_wall:.2f}×) |")
    print(f"| local cluster start / first-task warm-up per worker | {_fmt(start_s)} / "
          f"{_fmt(warm_s)} |")
    print(f"| per session on a worker (task stream, mean / median) | {_fmt(t_worker)} / "
          f"{_fmt(real['compute_median'])} |")
    print(f"| idle gap between tasks on a worker (median / mean) | {_fmt(gap, 'ms')} / "
          f"{_fmt(real['gap_mean'], 'ms')} |")
    print(f"| worker utilisation during the batch | {100 * real['utilisation']:.1f} % |")
    for n, per_task in noops:
        print(f"| no-op tasks: {n:,} submitted at once, wall per task | {_fmt(per_task, 'ms')} |")
    print(f"| client: store one row alone (durable part, fsync) | {_fmt(c_row, 'ms')} |")
    print(f"| dampers with an outlier (population, all parameters) | {len(flagged)}: "
          f"{', '.join(flagged[:12])}{' …' if len(flagged) > 12 else ''} |")
    print(f"| … counting c0, c1 and α only | {', '.join(flagged_c) or 'none'} (planted: "
          f"{', '.join(planted)}) |")
    print("| 1-min load average at the start of serial / workers / simulation / end | "
          + " / ".join(f"{v:.1f}" for v in loads.values()) + " |")
    print()
    print(f"### Estimate on paper: W = {w_big} workers, N = {n_big:,} sessions")
    print()
    print("T ≈ T_start + max(⌈N/W⌉ · (t + g), N · max(s, c)), with t the per-session time on a "
          "worker, g the gap between tasks, s the scheduler's cost per task (no-op wall per "
          "task), c the client's cost per row.")
    print()
    print("| term | value |")
    print("|---|---|")
    print(f"| ⌈N/W⌉ · (t + g) = {paper['waves']} × ({_fmt(t_worker)} + {_fmt(gap, 'ms')}) "
          f"| {_fmt(paper['compute_bound'])} |")
    print(f"| N · max(s, c) = {n_big:,} × {_fmt(max(sched, c_row), 'ms')} | "
          f"{_fmt(paper['throughput_bound'])} |")
    print(f"| T_start (as measured here) | {_fmt(start_s)} |")
    print(f"| **estimate** | **{_fmt(paper['total'])}** ({n_big * t_worker / paper['total']:.0f} "
          "workers' worth of speed-up) |")
    print()
    print(f"### Check by simulation: {processes} processes × {threads} threads = "
          f"{processes * threads} workers, sleeping tasks returning real rows")
    print()
    print("| tasks | each sleeps | predicted T − T_start | measured wall | tasks/s (ideal W/t) | "
          "thread utilisation | consolidate at the end |")
    print("|---|---|---|---|---|---|---|")
    for s in sims:
        pred = estimate(s["n"], processes * threads, s["seconds"], gap, sched, c_row, 0.0)
        print(f"| {s['n']:,} | {_fmt(s['seconds'])} | {_fmt(pred['total'])} | {_fmt(s['wall'])} | "
              f"{s['tasks_per_s']:.1f} ({processes * threads / s['seconds']:.1f}) | "
              f"{100 * s['utilisation']:.1f} % | {_fmt(s['consolidate'])} |")
    print()
    print(f"simulated cluster start ({processes} processes): {_fmt(sims[0]['start'])}; "
          f"population report: {report}")


if __name__ == "__main__":
    main()
