"""Sustained simulated acquisition: 3 channels at 10 kS/s, the equivalent of 10 minutes, run as
fast as possible through the real acquisition loop and crash-safe writer.

Measures dropped samples (expected − recorded, and gaps in the sample clock), memory (RSS of
the process at the first and last block, and its peak while acquiring), loop throughput
(samples/s, as a multiple of real time), writer-only throughput, and the compaction time.

The rig is the simulated one with its velocity channel removed, so the three recorded
channels are force, displacement and current monitor — the NI rig's set — and velocity is
derived at compaction, as for a real LVDT.

    python -m benchmarks.acquisition [--minutes 10] [--rate 10000] [--step-s 60]
"""
from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np


def rss_MB() -> float:
    """Resident set size from /proc (Linux), in MB."""
    with open("/proc/self/statm") as fh:
        pages = int(fh.read().split()[1])
    import os
    return pages * os.sysconf("SC_PAGE_SIZE") / 1e6


def _three_channel_backend(rate, realtime=False):
    from drivers.simbackend import SimBackend

    class ThreeChannelSim(SimBackend):
        provides_velocity = False

        def read(self, n_samples, timeout_s=10.0):
            block = super().read(n_samples, timeout_s)
            block.data.pop("velocity_m_s")
            return block

    return ThreeChannelSim(rate, seed=0, realtime=realtime)


def bench_loop(minutes: float, rate: float, step_s: float, root: Path,
               realtime: bool = False) -> dict:
    from workbench.acquire import run_acquisition
    from workbench.protocol import Protocol, Step

    n_steps = max(1, int(round(minutes * 60 / step_s)))
    currents = np.linspace(0.0, 1.0, 5)
    steps = tuple(Step(float(currents[k % 5]), 2.0, 0.01, duration_s=step_s - 1.0, settle_s=1.0)
                  for k in range(n_steps))
    proto = Protocol(steps=steps, sample_rate_Hz=rate, ramp_s=1.0, name="benchmark")
    expected = proto.n_samples()
    rss = []
    lag = []                      # wall clock behind the sample clock, per block (real time)
    start = []

    def watch(kind, payload):
        if kind == "started":
            start.append(time.perf_counter())
        if kind == "block":
            rss.append(rss_MB())
            lag.append(time.perf_counter() - start[0] - (payload["time_s"][-1] + 1.0 / rate))

    out = root / "bench-session"
    t0 = time.perf_counter()
    result = run_acquisition(_three_channel_backend(rate, realtime), proto, out,
                             subscribers=[watch],
                             block_s=0.1)
    wall = time.perf_counter() - t0
    import pyarrow.parquet as pq

    t = pq.read_table(out / "samples.parquet", columns=["time_s"]).column(0).to_numpy()
    gaps = int(np.sum(np.abs(np.diff(t) - 1.0 / rate) > 0.5 / rate))
    disk = sum(f.stat().st_size for f in out.iterdir())
    return {"status": result.status, "expected": expected, "recorded": len(t),
            "dropped": expected - len(t), "gaps": gaps, "wall_s": wall,
            "samples_per_s": len(t) / wall, "realtime_factor": (len(t) / rate) / wall,
            "rss_first_MB": rss[0], "rss_last_MB": rss[-1], "rss_peak_MB": max(rss),
            "rss_after_compaction_MB": rss_MB(), "parquet_MB": disk / 1e6, "blocks": len(rss),
            "max_lag_s": max(lag), "final_lag_s": lag[-1]}


def bench_writer(n_total: int, rate: float, root: Path) -> dict:
    """LiveWriter alone: blocks of 0.1 s appended, flushed (with fsync) as in acquisition."""
    from sessions.live import LiveWriter

    block = int(rate * 0.1)
    t = np.arange(block) / rate
    cols = {"displacement_m": np.sin(t), "force_N": np.cos(t), "current_A": np.full(block, 0.5),
            "command_A": np.full(block, 0.5), "segment": np.zeros(block, dtype=np.int32)}
    w = LiveWriter(root / "writer-only", {"sample_rate_Hz": rate}, has_velocity=False)
    w.begin_segment({"segment": 0})
    t0 = time.perf_counter()
    for k in range(n_total // block):
        w.append({"time_s": (k * block + np.arange(block)) / rate, **cols})
    w.flush()
    append_s = time.perf_counter() - t0
    n = w.samples_written
    w.end_segment({"segment": 0})
    t1 = time.perf_counter()
    w.close()
    compact_s = time.perf_counter() - t1
    return {"samples": n, "append_samples_per_s": n / append_s, "flushes": w.flushes,
            "compact_s": compact_s, "compact_samples_per_s": n / compact_s}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.acquisition")
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--rate", type=float, default=10_000.0)
    ap.add_argument("--step-s", type=float, default=60.0)
    ap.add_argument("--realtime", action="store_true",
                    help="pace the simulated rig by the wall clock (takes --minutes)")
    # parse_known_args: `python -m benchmarks acquisition` leaves its own argv behind
    args, _ = ap.parse_known_args(argv)
    root = Path(tempfile.mkdtemp(prefix="wb-bench-"))
    try:
        loop = bench_loop(args.minutes, args.rate, args.step_s, root, args.realtime)
        mode = "real time" if args.realtime else "as fast as possible"
        print(f"acquisition loop, 3 channels at {args.rate:g} S/s, {args.minutes:g} min ({mode})")
        print(f"  status {loop['status']}: expected {loop['expected']} samples/channel, recorded "
              f"{loop['recorded']}, dropped {loop['dropped']}, clock gaps {loop['gaps']}")
        print(f"  wall {loop['wall_s']:.1f} s → {loop['samples_per_s']:,.0f} samples/s per channel "
              f"= {loop['realtime_factor']:.1f}× real time")
        print(f"  RSS first block {loop['rss_first_MB']:.1f} MB, last block "
              f"{loop['rss_last_MB']:.1f} MB, peak {loop['rss_peak_MB']:.1f} MB over "
              f"{loop['blocks']} blocks; after compaction {loop['rss_after_compaction_MB']:.1f} MB")
        print(f"  session on disk {loop['parquet_MB']:.1f} MB")
        if args.realtime:
            print(f"  wall clock behind the sample clock: max {loop['max_lag_s'] * 1e3:.0f} ms, "
                  f"at the end {loop['final_lag_s'] * 1e3:.0f} ms")
        w = bench_writer(loop["recorded"], args.rate, root)
        print(f"writer only: {w['samples']} samples in {w['flushes']} fsync'ed flushes, "
              f"{w['append_samples_per_s']:,.0f} samples/s; compaction "
              f"{w['compact_s']:.1f} s ({w['compact_samples_per_s']:,.0f} samples/s)")
    finally:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
