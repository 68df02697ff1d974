"""The window's longest event-loop freeze during the GUI flows, idle and under load.

Runs the GUI tests that drive a whole flow (the e2e loop: acquire, fit, diagnose, add,
simulate; the standard protocol at 20x on the Rig tab) with their `freeze_monitor` fixture
switched on, optionally beside CPU-burning processes, and prints each flow's wall time, longest
event-loop gap and longest freeze net of run-queue wait (`benchmarks.freeze_monitor`) against
the 100 ms target. The tests themselves assert only what does not depend on load.

    python -m benchmarks.gui_freeze [--load N] [--repeat K]
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FLOWS = ("tests/test_gui_e2e.py::test_acquire_fit_diagnose_add_simulate",
         "tests/test_gui_rig.py::test_fast_standard_protocol_loses_no_block")
TARGET_MS = 100.0


def burners(n: int) -> list[subprocess.Popen]:
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]


def run_flows(report: Path) -> float:
    env = dict(os.environ, WORKBENCH_FREEZE_REPORT=str(report), QT_QPA_PLATFORM="offscreen")
    tic = time.perf_counter()
    subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:xdist", "-p", "no:cacheprovider",
                    *FLOWS], cwd=ROOT, env=env, check=True)
    return time.perf_counter() - tic


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.gui_freeze")
    ap.add_argument("--load", type=int, default=0, help="CPU-burning processes beside the run")
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args(argv or [])
    hogs = burners(args.load)
    try:
        rows = []
        for _ in range(args.repeat):
            with tempfile.TemporaryDirectory() as tmp:
                report = Path(tmp) / "freeze.jsonl"
                wall = run_flows(report)
                rows += [dict(json.loads(line), suite_wall_s=wall)
                         for line in report.read_text().splitlines()]
    finally:
        for p in hogs:
            p.kill()
    print(f"load: {args.load} CPU burner(s) on {os.cpu_count()} cores, load average "
          f"{os.getloadavg()[0]:.1f} at the end; target {TARGET_MS:.0f} ms")
    print(f"{'flow':60s} {'gap ms':>8s} {'net ms':>8s} {'ticks':>7s}  verdict")
    for r in rows:
        verdict = "met" if r["worst_freeze_ms"] < TARGET_MS else "NOT MET"
        print(f"{r['test'].split('::')[-1]:60s} {r['worst_gap_ms']:8.0f} "
              f"{r['worst_freeze_ms']:8.0f} {r['ticks']:7d}  {verdict}")


if __name__ == "__main__":
    main(sys.argv[1:])
