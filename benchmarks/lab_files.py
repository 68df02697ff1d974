"""Files exported the way rigs export them, imported with no manual step.

    python -m benchmarks.lab_files           # both (a few minutes on 2 cores)
    python -m benchmarks.lab_files protocol  # the standard protocol as one CSV vs five files
    python -m benchmarks.lab_files random    # random excitation with time rounded to 0.1 ms

protocol: the simulated rig runs the standard protocol (five currents × three frequencies);
its samples are written as one CSV with the measured current channel (no command, no
metadata: what a rig's export holds), and again as five CSVs, one per current level. Both
are imported and fitted per level; the import issue's target is the one-file RMS within 2 %
of the five files'.

random: a band-limited random stroke at 3004.8 Hz whose time column is rounded to 0.1 ms
(steps alternate between 0.3 and 0.4 ms), one current; the global fit on the first 70 % of
the record is scored on the last 15 % (the split of the public random-excitation benchmark).
"""
from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def _csv(path: Path, t, x, f, i, time_decimals: int = 6) -> Path:
    np.savetxt(path, np.column_stack([np.round(t, time_decimals), 1e3 * x, f, i]), delimiter=",",
               fmt=[f"%.{time_decimals}f", "%.6f", "%.3f", "%.5f"],
               header="time_s,displacement_mm,force_N,current_A", comments="")
    return path


def protocol(tmp: Path) -> None:
    from drivers.simrig import simulate_session
    from fits.estimation.fit import fit
    from sessions.importers import import_files
    from workbench.protocol import standard_protocol

    samples, meta = simulate_session(standard_protocol(), seed=0)
    cols = [samples[c].to_numpy() for c in ("time_s", "displacement_m", "force_N", "current_A")]
    one = import_files([_csv(tmp / "protocol.csv", *cols)], tmp / "one")
    level_of_segment = {s["segment"]: s["current_A"] for s in meta["segments"]}
    level = samples["segment"].map(level_of_segment).to_numpy()
    files = []
    for k, current in enumerate(sorted(set(level_of_segment.values()))):
        rows = level == current
        files.append(_csv(tmp / f"level{k}.csv", *(c[rows] for c in cols)))
    five = import_files(files, tmp / "five")
    print("| import | segments | currents found [A] | per-level fit RMSE [N] | fit [s] |")
    print("|---|---|---|---|---|")
    out = {}
    for name, s in (("one CSV, split where the measured current steps", one),
                    ("five CSVs, one per level", five)):
        t0 = time.perf_counter()
        r = fit(s.samples, metadata=s.metadata)
        out[name] = r.metrics["rmse_N"]
        currents = ", ".join(f"{seg['current_A']:.3f}" for seg in s.segments)
        print(f"| {name} | {len(s.segments)} | {currents} | {out[name]:.2f} | "
              f"{time.perf_counter() - t0:.0f} |", flush=True)
    a, b = out.values()
    print(f"\none file / five files: {a / b:.4f} (target within 2 %: 0.98-1.02)")


def random_stroke(rate_Hz: float, seconds: float, seed: int = 0):
    """Displacement: white noise through a 0.5-4 Hz band, 10 mm rms; its exact velocity."""
    from scipy.signal import butter, sosfiltfilt
    rng = np.random.default_rng(seed)
    n = int(seconds * rate_Hz)
    t = np.arange(n) / rate_Hz
    sos = butter(4, [0.5, 4.0], btype="band", fs=rate_Hz, output="sos")
    x = sosfiltfilt(sos, rng.standard_normal(n))
    x *= 0.010 / np.std(x)
    return t, x, np.gradient(x, t)


def random_excitation(tmp: Path) -> None:
    from fits.estimation.fit import fit
    from fits.spencer import parameters as spencer
    from sessions.importers import import_files
    from sessions.store import fit_mask

    rate = 3004.8
    t, x, v = random_stroke(rate, 60.0)
    i = np.full(t.size, 0.5)
    f = spencer.simulate(t, x, v, i, spencer.sim_rig_damper()).force_N
    f = f + np.random.default_rng(1).normal(0, 5.0, t.size)
    path = _csv(tmp / "random.csv", t, x + np.random.default_rng(2).normal(0, 5e-6, t.size), f, i,
                time_decimals=4)
    steps = np.unique(np.round(np.diff(np.round(t, 4)), 6))
    s = import_files([path], tmp / "random")
    seg = s.segments[0]
    print(f"time steps in the file: {', '.join(f'{1e3 * d:.1f}' for d in steps)} ms; "
          f"clock: {s.metadata['sample_clock'][0]}")
    print(f"excitation: {seg['excitation']} ({seg['stroke_estimate']}); "
          f"transients: {seg['transients']}")
    n = len(s.samples)
    train, test = s.samples.iloc[:int(0.70 * n)], s.samples.iloc[int(0.85 * n):]
    t0 = time.perf_counter()
    r = fit(train, metadata=s.metadata, mode="global", holdout=None)
    pred = r.predict(test)
    scored = fit_mask(test, s.metadata)
    err = (test["force_N"].to_numpy() - pred)[scored]
    print(f"global fit on the first 70 % ({time.perf_counter() - t0:.0f} s): training RMSE "
          f"{r.metrics['rmse_N']:.2f} N; last 15 %: RMSE {np.sqrt(np.mean(err ** 2)):.2f} N "
          f"(noise 5 N)")


def main(argv=()) -> int:
    which = list(argv) or ["protocol", "random"]
    with tempfile.TemporaryDirectory() as d:
        for name in which:
            print(f"\n## {name}\n", flush=True)
            {"protocol": protocol, "random": random_excitation}[name](Path(d))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
