"""Spencer kernel speed: compiled Rosenbrock kernel vs plain scipy `solve_ivp(LSODA, rtol=1e-6)`.

Prints samples/s of each, measured here in the same run, their ratio on a 50,000-sample record
after JIT warm-up, and the cold first call (fresh interpreter, on-disk numba cache).
"""
from __future__ import annotations

import subprocess
import sys
import time

import numpy as np

from fits import spencer
from fits.spencer_reference import simulate_scipy

COLD_SNIPPET = """
import time; t0 = time.perf_counter()
import numpy as np
from fits import spencer
t = np.arange(0, 1, 1e-3); x = 0.01*np.sin(6.28*t); v = 0.0628*np.cos(6.28*t)
spencer.simulate(t, x, v, 0.5, spencer.spencer_1997())
print(time.perf_counter() - t0)
"""


def _stroke(n=50_000, fs=2000.0, f=2.5, amp=0.015):
    t = np.arange(n) / fs
    w = 2 * np.pi * f
    return t, amp * np.sin(w * t), amp * w * np.cos(w * t), (lambda s: amp * np.sin(w * s)), (
        lambda s: amp * w * np.cos(w * s))


def main() -> None:
    t, x, v, xf, vf = _stroke()
    subprocess.run([sys.executable, "-c", COLD_SNIPPET], check=True, capture_output=True)  # fill cache
    cold = float(subprocess.run([sys.executable, "-c", COLD_SNIPPET], check=True,
                                capture_output=True, text=True).stdout)
    print(f"cold first call (new interpreter, import + cached JIT load + 1,000 samples): {cold:.2f} s")
    for label, params, u in [("spencer1997 0 V", spencer.spencer_1997(), 0.0),
                             ("spencer1997 2.25 V", spencer.spencer_1997(), 2.25),
                             ("paper Table 2", spencer.paper_table2(), 0.4)]:
        level = params.at(u)
        spencer.simulate(t[:100], x[:100], v[:100], u, level)          # warm-up
        reps = 5
        t0 = time.perf_counter()
        for _ in range(reps):
            fast = spencer.simulate(t, x, v, u, level).force_N
        kernel_s = (time.perf_counter() - t0) / reps
        t0 = time.perf_counter()
        slow = simulate_scipy(t, xf, vf, level, method="LSODA", rtol=1e-6, atol=1e-9)
        scipy_s = time.perf_counter() - t0
        diff = np.max(np.abs(fast - slow)) / np.max(np.abs(slow))
        print(f"{label:20s} kernel {len(t) / kernel_s:12,.0f} samples/s | LSODA "
              f"{len(t) / scipy_s:10,.0f} samples/s | ratio {scipy_s / kernel_s:7.0f}x | "
              f"max diff {100 * diff:.3f} % of peak")


if __name__ == "__main__":
    main()
