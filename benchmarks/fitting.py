"""Fitting benchmarks: the 30-file real-data table, the global fit, speed against plain scipy.

    python -m benchmarks.fitting             # everything (several minutes on 2 cores)
    python -m benchmarks.fitting table       # per-file fits of the 30 Quiroz files vs REFERENCE §8
    python -m benchmarks.fitting global      # global current-dependent fit, 10 mm 1 Hz files
    python -m benchmarks.fitting speed       # standard protocol per-level fit + scipy baseline
    python -m benchmarks.fitting sim         # standard protocol: parameter recovery, noise floor

Prints Markdown tables (pasted into docs/results/fitting.md).
"""
from __future__ import annotations

import math
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

import numpy as np

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "quiroz-utfsm-sinusoidal"
COLUMNS = ["time_s", "displacement_mm", "velocity_mm_s", "force_N"]

#: REFERENCE §8: plain per-file Spencer fit, NRMSE in % (rows: stroke/frequency; cols: current)
CURRENTS = (0.0, 0.25, 0.5, 0.75, 1.0)
ROWS = {"10mm1Hz": (2.23, 2.12, 2.01, 2.13, 2.18), "5mm3Hz": (3.88, 2.62, 2.77, 2.37, 2.71),
        "2mm5Hz": (4.68, 4.62, 3.26, 3.60, 3.30), "25mm0x1Hz": (4.05, 2.46, 2.94, 2.79, 2.74),
        "25mm0x25Hz": (3.88, 2.72, 2.47, 2.65, 2.62), "25mm0x5Hz": (3.95, 3.19, 2.90, 3.07, 3.44)}
ROW_LABEL = {"10mm1Hz": "10 mm, 1 Hz", "5mm3Hz": "5 mm, 3 Hz", "2mm5Hz": "2 mm, 5 Hz",
             "25mm0x1Hz": "25 mm, 0.1 Hz", "25mm0x25Hz": "25 mm, 0.25 Hz",
             "25mm0x5Hz": "25 mm, 0.5 Hz"}


def current_tag(i: float) -> str:
    return {0.0: "0", 0.25: "0x25", 0.5: "0x5", 0.75: "0x75", 1.0: "1"}[i]


def file_of(row: str, current: float) -> Path:
    return DATA / f"{row}{current_tag(current)}A.txt"


def reference_nrmse(row: str, current: float) -> float:
    return ROWS[row][CURRENTS.index(current)] / 100.0


def load_files(paths):
    """Import files into a temporary session (one segment per file) and return its samples."""
    from sessions.importers import import_files
    with tempfile.TemporaryDirectory() as tmp:
        session = import_files([str(p) for p in paths], Path(tmp) / "s", columns=COLUMNS,
                               current_from_name=True)
        return session.samples.copy(), dict(session.metadata)


def fit_file(path: Path) -> dict:
    """The file fitted as the reference did (every sample scored), and as a user's import
    fits it by default (its flagged run-in and stop left out of scoring)."""
    from fits.estimation import metrics
    from fits.estimation.fit import fit
    from sessions.store import with_transients_scored
    samples, meta = load_files([path])
    t0 = time.perf_counter()
    full = fit(samples, metadata=with_transients_scored(meta), holdout=None, parallel=False)
    t_full = time.perf_counter() - t0
    held = fit(samples, metadata=with_transients_scored(meta), holdout="last_cycles",
               parallel=False)
    steady = fit(samples, metadata=meta, holdout=None, parallel=False)
    f = samples["force_N"].to_numpy()
    return {"file": path.name, "nrmse": full.metrics["nrmse"], "rmse_N": full.metrics["rmse_N"],
            "seconds": t_full, "val_nrmse": held.validation.get("nrmse", float("nan")),
            "train_nrmse": held.metrics["nrmse"], "warnings": full.levels[0].warnings,
            "steady_nrmse": steady.metrics["nrmse"],
            "steady_whole_nrmse": metrics.nrmse(f, steady.fitted_force)}


def table(workers: int = 2) -> list[dict]:
    jobs = [(row, c) for row in ROWS for c in CURRENTS]
    with ProcessPoolExecutor(workers, mp_context=get_context("spawn")) as pool:
        results = list(pool.map(fit_file, [file_of(r, c) for r, c in jobs]))
    out = []
    for (row, c), res in zip(jobs, results):
        res.update(row=row, current_A=c, reference=reference_nrmse(row, c))
        out.append(res)
    print("\n### Per-file fit NRMSE (%), workbench / reference (REFERENCE §8)\n")
    print("| stroke, frequency | " + " | ".join(f"{c:g} A" for c in CURRENTS) + " |")
    print("|---|" + "---|" * len(CURRENTS))
    for row in ROWS:
        cells = []
        for c in CURRENTS:
            r = next(o for o in out if o["row"] == row and o["current_A"] == c)
            mark = "" if r["nrmse"] <= r["reference"] else " ✗"
            cells.append(f"**{100 * r['nrmse']:.2f}** / {100 * r['reference']:.2f}{mark}")
        print(f"| {ROW_LABEL[row]} | " + " | ".join(cells) + " |")
    vals = np.array([o["nrmse"] for o in out])
    refs = np.array([o["reference"] for o in out])
    print(f"\nmedian {100 * np.median(vals):.2f} % (reference {100 * np.median(refs):.2f} %); "
          f"files at or below the reference: {int(np.sum(vals <= refs))} of {len(vals)}; "
          f"mean fit time {np.mean([o['seconds'] for o in out]):.1f} s per file")
    print("\n### Held-out validation (last 25 % of cycles not fitted), NRMSE %\n")
    print("| stroke, frequency | " + " | ".join(f"{c:g} A" for c in CURRENTS) + " |")
    print("|---|" + "---|" * len(CURRENTS))
    for row in ROWS:
        cells = [f"{100 * o['val_nrmse']:.2f}" for o in out if o["row"] == row]
        print(f"| {ROW_LABEL[row]} | " + " | ".join(cells) + " |")
    print(f"\nmedian held-out {100 * np.nanmedian([o['val_nrmse'] for o in out]):.2f} %")
    print("\n### As imported: run-in and stop flagged and left out of scoring (the default), "
          "NRMSE % on the steady cycles / on the whole file\n")
    print("| stroke, frequency | " + " | ".join(f"{c:g} A" for c in CURRENTS) + " |")
    print("|---|" + "---|" * len(CURRENTS))
    for row in ROWS:
        cells = [f"{100 * o['steady_nrmse']:.2f} / {100 * o['steady_whole_nrmse']:.2f}"
                 for o in out if o["row"] == row]
        print(f"| {ROW_LABEL[row]} | " + " | ".join(cells) + " |")
    print(f"\nmedian {100 * np.median([o['steady_nrmse'] for o in out]):.2f} % on the steady "
          f"cycles, {100 * np.median([o['steady_whole_nrmse'] for o in out]):.2f} % on the whole "
          "file")
    return out


def global_fit() -> dict:
    from fits.estimation.fit import fit
    samples, meta = load_files([file_of("10mm1Hz", c) for c in CURRENTS])
    t0 = time.perf_counter()
    res = fit(samples, mode="global", holdout="last_cycles")
    dt = time.perf_counter() - t0
    print("\n### Global current-dependent fit, five 10 mm 1 Hz files\n")
    print(f"train NRMSE {100 * res.metrics['nrmse']:.2f} %, held-out NRMSE "
          f"{100 * res.validation['nrmse']:.2f} %, RMSE {res.metrics['rmse_N']:.1f} N, "
          f"{dt:.1f} s")
    print("\n| current | NRMSE train % | NRMSE held-out % |\n|---|---|---|")
    for lv in res.levels:
        print(f"| {lv.current_A:g} A | {100 * lv.nrmse:.2f} | "
              f"{100 * lv.validation.get('nrmse', float('nan')):.2f} |")
    g = res.global_params
    print(f"\nα = {g.alpha_a:.4g} + {g.alpha_b:.4g}·i N/m, c0 = {g.c0a:.4g} + {g.c0b:.4g}·i N·s/m, "
          f"c1 = {g.c1a:.4g} + {g.c1b:.4g}·i N·s/m; k0 {g.k0:.4g}, k1 {g.k1:.4g} N/m, "
          f"β {g.beta:.4g}, γ {g.gamma:.4g} m⁻², A {g.A:g}")
    return {"nrmse": res.metrics["nrmse"], "val_nrmse": res.validation["nrmse"], "seconds": dt}


def standard_session(seed: int = 1):
    from drivers.simrig import simulate_session
    from workbench.protocol import standard_protocol
    return simulate_session(standard_protocol(), seed=seed)


def fit_samples_of(samples, metadata):
    """Rows outside the settle intervals, as `Session.fit_samples` gives them."""
    t = samples["time_s"].to_numpy()
    keep = np.ones(len(t), bool)
    for seg in metadata["segments"]:
        keep &= ~((t >= seg["settle_start_s"]) & (t < seg["settle_stop_s"]))
    return samples.loc[keep].reset_index(drop=True)


def speed() -> dict:
    from fits.estimation.fit import fit
    samples, meta = standard_session()
    fs = fit_samples_of(samples, meta)
    t0 = time.perf_counter()
    res = fit(samples, metadata=meta, mode="per_level", holdout=None)
    dt = time.perf_counter() - t0
    n_fit = int(res.metrics["n_samples"])
    print("\n### Speed: per-level fit of the standard protocol\n")
    print(f"workbench: 5 levels, {n_fit} fitted samples ({len(fs)} outside settle), "
          f"{dt:.1f} s wall, NRMSE {100 * res.metrics['nrmse']:.2f} %")
    evals = [lv.n_evaluations for lv in res.levels]
    print(f"per level: {', '.join(f'{lv.seconds:.1f} s' for lv in res.levels)}; "
          f"{sum(evals)} model simulations in all (mean {np.mean(evals):.0f} per level)")
    base = baseline_one_level(fs)
    print(f"plain lmfit + solve_ivp (Radau, rtol 1e-6), ONE segment of one level "
          f"({base['n']} samples, single start): {base['seconds']:.1f} s for {base['nfev']} "
          f"evaluations = {base['per_call_s']:.2f} s per simulation"
          f"{' (stopped at the time cap)' if base['capped'] else ''}; "
          f"at the workbench's {np.mean(evals):.0f} simulations per level that is "
          f"{np.mean(evals) * base['per_call_s'] * 21000 / base['n'] / 60:.0f} min per level")
    return {"seconds": dt, "baseline": base}


def baseline_one_level(fs, cap_s: float = 120.0) -> dict:
    """A plain fit: lmfit least_squares over fits.spencer.reference.simulate_scipy, one start."""
    import lmfit

    from fits.estimation import metrics
    from fits.estimation import starts as ig
    from fits.spencer.parameters import SpencerLevel
    from fits.spencer.reference import simulate_scipy
    lvl = fs[fs["current_A"].between(0.4, 0.6)]
    seg = lvl[lvl["segment"] == lvl["segment"].iloc[0]]        # one segment of the level
    t = seg["time_s"].to_numpy()
    x = seg["displacement_m"].to_numpy()
    v = seg["velocity_m_s"].to_numpy()
    f = seg["force_N"].to_numpy()
    feat = ig.loop_features(x, v, f)
    s = ig.spencer_from_features(feat)
    p = lmfit.Parameters()
    for k in ("alpha", "c0", "c1", "k0", "beta", "gamma"):
        p.add(f"log_{k}", value=math.log(s[k]))
    p.add("k1", value=s["k1"])
    p.add("x0", value=s["x0"])
    xf = lambda tt: np.interp(tt, t, x)
    vf = lambda tt: np.interp(tt, t, v)
    t_start = time.perf_counter()
    calls = {"n": 0}

    def resid(pp):
        calls["n"] += 1
        if time.perf_counter() - t_start > cap_s:
            raise TimeoutError
        lv = SpencerLevel(**{k: math.exp(pp[f"log_{k}"].value) for k in
                             ("alpha", "c0", "c1", "k0", "beta", "gamma")},
                          k1=pp["k1"].value, x0=pp["x0"].value, A=1.0, n=2.0)
        try:
            return simulate_scipy(t, xf, vf, lv, rtol=1e-6, atol=1e-9) - f
        except RuntimeError:
            return np.full(len(t), 1e4)

    capped = False
    try:
        out = lmfit.minimize(resid, p, method="least_squares", max_nfev=200)
        pp = out.params
    except TimeoutError:
        capped, pp = True, p
    dt = time.perf_counter() - t_start
    try:
        pred = resid(pp) + f if not capped else np.full(len(t), np.nan)
    except TimeoutError:
        pred = np.full(len(t), np.nan)
    return {"seconds": dt, "nfev": calls["n"], "n": len(t), "capped": capped,
            "nrmse": metrics.nrmse(f, pred), "per_call_s": dt / max(1, calls["n"])}


def sim_recovery() -> dict:
    """Standard protocol, no effect: fitted parameters vs truth, residual vs noise floor.

    Identified by this protocol (10 mm at 1–4 Hz): the yield force α·z_s, c0, c1, k0, the
    static offset k1·x0 and, since the fit frees the knee coordinates (α·z_s, z_s, β/γ), the
    β/γ split and with it α·A (seeds 1–4: β·A and γ·A within 4.1 % at every level, about the
    reported standard errors; in α, β, γ the local fits stopped in a curved valley 30–90 %
    off at ≥ 0.5 A, which looked like a protocol that cannot tell them apart). Not identified:
    k1 alone (k1·x at 10 mm is ~5 N, traded against k0)."""
    from fits.estimation import metrics
    from fits.estimation.fit import fit
    from fits.spencer import parameters as spencer
    samples, meta = standard_session()
    truth = spencer.sim_rig_damper()
    res = fit(samples, metadata=meta, mode="per_level", holdout=None)
    floor_pred = spencer.simulate(samples["time_s"], samples["displacement_m"],
                                  samples["velocity_m_s"], samples["command_A"], truth).force_N
    mask = res.scored_mask
    floor = metrics.rmse(samples["force_N"], floor_pred, mask)
    print("\n### Simulated standard protocol, no effect: recovery and noise floor\n")
    print(f"residual RMS {res.metrics['rmse_N']:.2f} N, noise floor (true model on the noisy "
          f"channels) {floor:.2f} N, ratio {res.metrics['rmse_N'] / floor:.3f}; "
          f"fit {res.seconds:.1f} s")
    worst = 0.0
    print("\nerror vs truth (relative standard error, %); *not identified by the protocol* in "
          "italics\n")
    print("| current | " + " | ".join(INVARIANTS) + " |\n|---|" + "---|" * len(INVARIANTS))
    for lv in res.levels:
        true = invariants(truth.at(lv.current_A).to_dict())
        got = invariants(lv.params)
        cells = []
        for k in INVARIANTS:
            err = got[k] / true[k] - 1
            raw = SOURCE.get(k)
            rel = (lv.stderr.get(raw, float("nan")) / abs(lv.params[raw])) if raw else 0.0
            ident = k in IDENTIFIED
            if ident:
                worst = max(worst, abs(err))
                cells.append(f"{100 * err:+.2f} % ({100 * rel:.2f})")
            else:
                cells.append(f"*{100 * err:+.1f} % ({100 * rel:.1f})*")
        print(f"| {lv.current_A:.2f} A | " + " | ".join(cells) + " |")
    print(f"\nworst error among identified parameters {100 * worst:.2f} %")
    print("(k1·x0 includes the rig's 3 N force-sensor offset, 4.2 % of the true 71.5 N)")
    return {"ratio": res.metrics["rmse_N"] / floor, "worst": worst}


#: Scale-free combinations (A fixed at 1 in the fit, the truth has A = 301): α·A, β·A^(n−1) …
INVARIANTS = ("yield α·z_s", "alpha·A", "beta·A", "gamma·A", "c0", "c1", "k0", "k1", "k1·x0")
IDENTIFIED = ("yield α·z_s", "alpha·A", "beta·A", "gamma·A", "c0", "c1", "k0", "k1·x0")
SOURCE = {"alpha·A": "alpha", "beta·A": "beta", "gamma·A": "gamma", "c0": "c0", "c1": "c1",
          "k0": "k0", "k1": "k1", "k1·x0": "x0"}


def invariants(p: dict) -> dict:
    from fits.estimation.parameters import knee_of
    scale = p["A"] ** (p["n"] - 1)
    z_s, _ = knee_of(p["beta"], p["gamma"], p["A"], p["n"])
    return {"yield α·z_s": p["alpha"] * z_s, "alpha·A": p["alpha"] * p["A"],
            "beta·A": p["beta"] * scale, "gamma·A": p["gamma"] * scale, "c0": p["c0"],
            "c1": p["c1"], "k0": p["k0"], "k1": p["k1"], "k1·x0": p["k1"] * p["x0"]}


def main(argv: list[str]) -> int:
    what = argv or ["table", "global", "sim", "speed"]
    for w in what:
        {"table": table, "global": global_fit, "speed": speed, "sim": sim_recovery}[w]()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
