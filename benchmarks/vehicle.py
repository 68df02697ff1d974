"""Vehicle simulator benchmarks and the numbers behind docs/results/vehicle.md.

    python -m benchmarks.vehicle            # everything (≈ 1–2 min on 2 cores)
    python -m benchmarks.vehicle --quick    # speed only

Sections: speed of the compiled kernel against a plain solve_ivp simulation of the same case;
convergence when the step is halved; a 100-case sweep; the control strategies on an ISO 8608
class C road at 20 m/s; Table 4 and its sensitivity to the assumed bump; transmissibility.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from collections import defaultdict

import numpy as np

from workbench.vehicle import model, reference, table4
from workbench.vehicle.control import Control, damper_from_preset
from workbench.vehicle.model import boileau_rakheja, paper
from workbench.vehicle.roads import HalfSineBump, ISO8608Road
from workbench.vehicle.simulator import simulate
from workbench.vehicle.sweep import Case, run_cases


def _best_of(fn, n=7):
    fn()
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times), float(np.median(times))


def speed() -> None:
    print("## Speed: 10 s of ISO 8608 class C road at 20 m/s, 1 kHz output\n")
    v = paper()
    road = ISO8608Road("C", 20.0, seed=1, duration_s_=10.0)
    t_out = np.arange(10001) * 1e-3
    rig = damper_from_preset("sim-rig")
    print("| case | compiled best / median ms | solve_ivp s | ratio | max head-accel difference |")
    print("|---|---|---|---|---|")
    cases = [("passive", None, None, "RK45"),
             ("MR sim-rig, constant 0.5 A", rig, Control("constant", 0.5), "LSODA"),
             ("MR paper-table2, 0.4 A", damper_from_preset("paper-table2"),
              Control("constant", 0.4), "LSODA")]
    for label, d, ctrl, method in cases:
        best, med = _best_of(lambda d=d, ctrl=ctrl: simulate(v, road, d, ctrl))
        r = simulate(v, road, d, ctrl)
        current = ctrl.current if ctrl else 0.0
        t0 = time.perf_counter()
        ys, sol = reference.solve(v, road, t_out, damper=d, current=current, method=method,
                                  rtol=1e-6, atol=1e-9)
        t_ivp = time.perf_counter() - t0
        rhs = reference.rhs_factory(v, road, d, current)
        acc_ivp = np.array([rhs(t, s)[7:14] for t, s in zip(t_out, ys)])
        diff = np.abs(acc_ivp[:, 0] - r.accel("head")).max() / np.abs(acc_ivp[:, 0]).max()
        print(f"| {label} ({method}) | {best * 1e3:.1f} / {med * 1e3:.1f} | {t_ivp:.2f} | "
              f"{t_ivp / best:.0f}× | {100 * diff:.3f} % of peak |")
    for law in ("skyhook", "hybrid", "skyhook-onoff"):
        best, med = _best_of(lambda law=law: simulate(v, road, rig, Control(law)))
        print(f"| MR sim-rig, {law} | {best * 1e3:.1f} / {med * 1e3:.1f} | – | – | – |")
    print()


def convergence() -> None:
    print("## Convergence: half-sine bump 0.1 m × 1 m at 10 m/s, step halved\n")
    v = paper()
    road = HalfSineBump(0.1, 1.0, 10.0)
    print("| damper | substep ms | head peak m/s² | max head error % of peak | max error any body % |")
    print("|---|---|---|---|---|")
    for label, d, ctrl in (("passive", None, None),
                           ("sim-rig skyhook", damper_from_preset("sim-rig"), Control("skyhook")),
                           ("paper-table2 0.4 A", damper_from_preset("paper-table2"),
                            Control("constant", 0.4))):
        ref = simulate(v, road, d, ctrl, substeps=64).accel_m_s2
        scale = np.abs(ref).max(axis=0)
        for sub in (1, 2, 4, 8, 16):
            a = simulate(v, road, d, ctrl, substeps=sub).accel_m_s2
            err = np.abs(a - ref).max(axis=0) / scale
            print(f"| {label} | {1.0 / sub:.4g} | {np.abs(a[:, 0]).max():.4f} | "
                  f"{100 * err[0]:.4f} | {100 * err.max():.3f} |")
    print("\n(reference: 1/64 ms substeps)\n")


def sweep100() -> None:
    print("## 100-case sweep (sim-rig skyhook, class C at 20 m/s, seeds 1–100, 10 s each)\n")
    base = Case(road=ISO8608Road("C", 20.0), damper=damper_from_preset("sim-rig"),
                control=Control("skyhook"))
    cases = [Case(road=ISO8608Road("C", 20.0, seed=s), damper=base.damper, control=base.control)
             for s in range(1, 101)]
    run_cases(cases[:4])
    t0 = time.perf_counter()
    rows = run_cases(cases)
    el = time.perf_counter() - t0
    aw = np.array([r["head.a_w"] for r in rows])
    print(f"{len(rows)} cases on {os.cpu_count()} cores in {el:.1f} s (simulation + all metrics); "
          f"head a_w {aw.mean():.3f} ± {aw.std():.3f} m/s² over seeds\n")


CONTROLS = [("constant 0 A", Control("constant", 0.0)),
            ("constant 0.25 A", Control("constant", 0.25)),
            ("constant 1 A", Control("constant", 1.0)),
            ("skyhook on-off", Control("skyhook-onoff")),
            ("skyhook c_sky 1000", Control("skyhook", c_sky_Ns_m=1000.0)),
            ("skyhook c_sky 4000", Control("skyhook", c_sky_Ns_m=4000.0)),
            ("skyhook c_sky 10000", Control("skyhook", c_sky_Ns_m=10000.0)),
            ("groundhook on-off", Control("groundhook-onoff")),
            ("groundhook c_ground 2000", Control("groundhook", c_ground_Ns_m=2000.0)),
            ("hybrid α 0.5", Control("hybrid")),
            ("hybrid α 0.8", Control("hybrid", hybrid_alpha=0.8))]


def soft_off_damper():
    """The sim-rig damper with its 0 A terms α_a and c0a cut to 5 %: a damper whose off-state
    is softer than Table 3's passive one (what a semi-active law needs to have room)."""
    from dataclasses import replace

    from fits.spencer.parameters import sim_rig_damper
    from workbench.vehicle.control import MRDamper

    s = sim_rig_damper()
    return MRDamper.from_spencer(replace(s, alpha_a=0.05 * s.alpha_a, c0a=0.05 * s.c0a),
                                 name="sim-rig, soft off-state", i_range=(0.0, 1.0))


def controls(seeds=range(1, 6), damper=None, title="sim-rig preset (Spencer 1997 prototype "
             "driven in A, 1 A ≈ 2 V, η 100 1/s), current range 0–1 A") -> None:
    damper = damper or damper_from_preset("sim-rig")
    print("## Control strategies: ISO 8608 class C, 20 m/s, 10 s, seeds 1–5, Table 3 vehicle "
          "(k1 = 10000)\n")
    print(f"MR damper: {title}.\n")
    cases = []
    for s in seeds:
        road = ISO8608Road("C", 20.0, seed=s)
        cases.append(Case(road=road, label="passive cs = 750 (Table 3)"))
        cases.append(Case(road=road, vehicle=paper().with_(cs_Ns_m=2100.0),
                          label="passive cs = 2100 (≈ MR at 0 A)"))
        for name, ctrl in CONTROLS:
            cases.append(Case(road=road, damper=damper, control=ctrl, label=name))
    rows = run_cases(cases)
    agg = defaultdict(list)
    for r in rows:
        agg[r["label"]].append(r)
    base = np.mean([r["head.a_w"] for r in agg["passive cs = 750 (Table 3)"]])
    print("| suspension | head a_w m/s² | vs passive | head VDV | seat a_w | travel max mm | "
          "tyre load r.m.s./static |")
    print("|---|---|---|---|---|---|---|")
    best = None
    for label, rs in agg.items():
        aw = np.mean([r["head.a_w"] for r in rs])
        if not label.startswith("passive") and (best is None or aw < best[1]):
            best = (label, aw)
        print(f"| {label} | {aw:.3f} | {100 * (aw / base - 1):+.1f} % | "
              f"{np.mean([r['head.vdv'] for r in rs]):.3f} | "
              f"{np.mean([r['seat.a_w'] for r in rs]):.3f} | "
              f"{1e3 * np.mean([r['travel_max_m'] for r in rs]):.1f} | "
              f"{np.mean([r['tyre_load_ratio_rms'] for r in rs]):.3f} |")
    print(f"\nBest semi-active law for head a_w: {best[0]} at {best[1]:.3f} m/s², "
          f"{100 * (best[1] / base - 1):+.1f} % against the Table 3 passive suspension.\n")


def table4_section() -> None:
    print("## Table 4\n")
    print(table4.compare().markdown())
    print("\n### Sensitivity to the assumed bump (head peak m/s², passive → Table 2 MR at 0.4 A)\n")
    print("| bump | passive | MR Table 2 | paper |")
    print("|---|---|---|---|")
    t2 = damper_from_preset("paper-table2")
    for h, L, V in ((0.05, 1.0, 10.0), (0.1, 1.0, 5.0), (0.1, 1.0, 10.0), (0.1, 2.0, 10.0),
                    (0.1, 1.0, 20.0)):
        b = HalfSineBump(h, L, V)
        p = np.abs(simulate(paper(), b).accel("head")).max()
        m = np.abs(simulate(paper(), b, t2, Control("constant", 0.4)).accel("head")).max()
        print(f"| {b.describe()} | {p:.2f} | {m:.2f} | 8.82 → 4.5 |")
    print()


def transmissibility() -> None:
    print("## Seat-to-head transmissibility (human on a rigid shaken seat)\n")
    for label, p in (("k1 = 10000 (paper)", paper()),
                     ("k1 = 310000 (Boileau & Rakheja)", boileau_rakheja())):
        f, pk = model.transmissibility_peak(p)
        print(f"- {label}: resonance {f:.2f} Hz, peak |T| {pk:.2f}")
    print()


def main(argv=()) -> int:
    """`argv` defaults to none, so `python -m benchmarks vehicle` (which calls main()) runs all."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="speed section only")
    args = ap.parse_args(list(argv))
    speed()
    if not args.quick:
        convergence()
        sweep100()
        controls()
        controls(damper=soft_off_damper(), title="sim-rig with its 0 A terms α_a, c0a cut to "
                 "5 % (a soft off-state), 0–1 A")
        table4_section()
        transmissibility()
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
