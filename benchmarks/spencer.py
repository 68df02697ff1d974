"""Spencer kernel speed: compiled Rosenbrock kernel vs plain scipy `solve_ivp(LSODA, rtol=1e-6)`.

Prints samples/s of each, measured here in the same run, their ratio on a 50,000-sample record
(2.5 Hz ± 15 mm at 2 kHz) after JIT warm-up, and the cold first call (fresh interpreter, on-disk
numba cache). Two kernel modes: "fit" (the default: every step ends on a sample, rtol 1e-6, a
smooth objective for fitting) and "sim" (`spencer.SIMULATION_MODE`: steps may span samples).
Each line also gives the force error against Radau (rtol 1e-9) on the first 10 s, so that the
ratio is read at the accuracy it comes with. Best of 5 kernel runs and of 3 LSODA runs,
because this machine is shared.
"""
from __future__ import annotations

import subprocess
import sys
import time

import numpy as np

from fits.spencer import parameters as spencer
from fits.spencer.reference import simulate_scipy

COLD_SNIPPET = """
import time; t0 = time.perf_counter()
import numpy as np
from fits.spencer import parameters as spencer
t = np.arange(0, 1, 1e-3); x = 0.01*np.sin(6.28*t); v = 0.0628*np.cos(6.28*t)
spencer.simulate(t, x, v, 0.5, spencer.spencer_1997())
print(time.perf_counter() - t0)
"""


MODES = {"fit": {}, "sim": spencer.SIMULATION_MODE}
REFERENCE_SAMPLES = 20_000        # 10 s at 2 kHz: the accuracy record of tests/test_spencer.py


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
        ref = simulate_scipy(t[:REFERENCE_SAMPLES], xf, vf, level, method="Radau", rtol=1e-9,
                             atol=1e-12)
        peak = np.max(np.abs(ref))

        def error(force, ref=ref, peak=peak):
            return 100 * np.max(np.abs(force[:REFERENCE_SAMPLES] - ref)) / peak

        scipy_times = []
        for _ in range(3):             # best of 3 for the baseline too
            t0 = time.perf_counter()
            slow = simulate_scipy(t, xf, vf, level, method="LSODA", rtol=1e-6, atol=None,
                                  analytic_jacobian=False)
            scipy_times.append(time.perf_counter() - t0)
        scipy_s = min(scipy_times)
        print(f"{label}: LSODA {len(t) / scipy_s:12,.0f} samples/s "
              f"| error vs Radau {error(slow):.4f} % of peak")
        for mode, kwargs in MODES.items():
            spencer.simulate(t[:100], x[:100], v[:100], u, level, **kwargs)       # warm-up
            times = []
            for _ in range(5):
                t0 = time.perf_counter()
                fast = spencer.simulate(t, x, v, u, level, **kwargs).force_N
                times.append(time.perf_counter() - t0)
            kernel_s = min(times)
            print(f"    kernel {mode:3s} {len(t) / kernel_s:12,.0f} samples/s | ratio "
                  f"{scipy_s / kernel_s:6.0f}x | error vs Radau {error(fast):.4f} % of peak")

if __name__ == "__main__":
    main()
