"""Start-up of the window: seconds from launching `workbench gui` until the start-up window is
drawn, and until the main window is drawn (the issue's targets: a drawn window within 3 s idle
and 8 s with two CPU-burning processes beside it).

    python -m benchmarks.startup                # 3 launches on the machine as it is
    python -m benchmarks.startup --burners 2    # the same beside two busy-looping processes

The window reports its own times (WORKBENCH_STARTUP_REPORT=1) and quits once drawn.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time


def launch() -> tuple[float, float]:
    env = {**os.environ, "WORKBENCH_STARTUP_REPORT": "1",
           "QT_QPA_PLATFORM": os.environ.get("QT_QPA_PLATFORM", "offscreen")}
    t0 = time.time()
    out = subprocess.run([sys.executable, "-m", "workbench.cli", "gui"], env=env, text=True,
                         capture_output=True, timeout=600).stdout
    stamps = dict(line.split() for line in out.splitlines() if line.endswith(tuple("0123456789")))
    return (float(stamps["startup-window-drawn"]) - t0, float(stamps["main-window-drawn"]) - t0)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--burners", type=int, default=0)
    args = ap.parse_args(argv)
    burners = [subprocess.Popen([sys.executable, "-c", "while True: pass"])
               for _ in range(args.burners)]
    try:
        launch()                                  # the first start may compile the kernels
        times = [launch() for _ in range(args.runs)]
    finally:
        for b in burners:
            b.kill()
    print(f"| launch ({args.burners} CPU burners, load {os.getloadavg()[0]:.1f}) | start-up window "
          "drawn [s] | main window drawn [s] |\n|---|---|---|")
    for k, (a, b) in enumerate(times, 1):
        print(f"| {k} | {a:.2f} | {b:.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
