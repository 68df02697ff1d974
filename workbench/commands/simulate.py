"""`workbench simulate`: the seated human on a quarter car over a road, passive vs MR damper."""
from __future__ import annotations

import math
import os
from dataclasses import fields, replace
from pathlib import Path

from workbench.commands._checks import check_finite, check_output, print_json
from workbench.errors import UserError

DEFAULT_ROAD = "bump:height=0.1,length=1,speed=10"
MAX_OUTPUT_SAMPLES = 1e8          # the run's record must fit in memory


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "simulate", help="ride comfort of a seated human on a quarter car (passive vs MR)",
        description="Simulate the 7-DoF seated human on a quarter car over a road with the "
                    "passive suspension and, unless --damper passive, with an MR damper; print "
                    "peak accelerations and ISO 2631-1 comfort per body.")
    p.add_argument("--damper", default="sim-rig",
                   help="passive, a fitted damper FIT.json, a measured force–velocity table "
                        "TABLE.csv (`workbench characterise --export`), or a preset "
                        "(paper-table2, spencer1997, sim-rig); default sim-rig")
    p.add_argument("--control", default="constant:0.4",
                   help="constant:I | skyhook[:gain=N·s/m] | skyhook-onoff | groundhook[:gain=] "
                        "| groundhook-onoff | hybrid[:sky=,ground=,alpha=]; default constant:0.4")
    p.add_argument("--road", default=DEFAULT_ROAD,
                   help="bump:height=,length=,speed= | haversine:... | pothole:depth=,length=,"
                        "speed= | sweep:amp=,f0=,f1=,duration= | iso8608:C,speed=20[,seed=1,"
                        f"length=,duration=10]; default {DEFAULT_ROAD}")
    p.add_argument("--k1", default="paper",
                   help="head-neck stiffness N/m, or 'paper' (10000) / 'boileau-rakheja' (310000)")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="override any vehicle parameter, e.g. --set ks_N_m=25000 (repeatable)")
    p.add_argument("--current-range", metavar="MIN:MAX",
                   help="the damper's command range for control (default per preset)")
    p.add_argument("--duration", type=float, help="simulated time s (default from the road)")
    p.add_argument("--dt", type=float, default=1e-3, help="output interval s (default 0.001)")
    p.add_argument("--substeps", type=int, default=2, help="integration substeps per output")
    p.add_argument("--json", action="store_true", help="print the results as JSON")
    p.add_argument("--out", type=Path, help="directory for PNG plots")
    p.add_argument("--table4", action="store_true",
                   help="print the paper's Table 4 comparison (ignores road/damper options; "
                        "with --out, plots passive vs Table 2 on its bump)")
    p.add_argument("--sweep", metavar="PARAM=VALUES",
                   help="batch over speed|class|current|gain|sky|ground|alpha|k1|seed|height, "
                        "e.g. speed=10:30:5 or class=A,B,C (uses all cores)")
    p.add_argument("--workers", type=int, help="processes for --sweep (default all cores)")
    p.set_defaults(func=run)


# -- parsing --------------------------------------------------------------------------------
def _vehicle(args):
    from workbench.vehicle.model import VEHICLE_PRESETS, VehicleParams, vehicle_preset

    k1 = str(args.k1).strip()
    if k1 in VEHICLE_PRESETS:
        vehicle = vehicle_preset(k1)
    else:
        try:
            vehicle = VehicleParams(k1_N_m=float(k1))
        except ValueError:
            raise UserError(f"--k1 {k1!r} is neither a finite number ≥ 0 (N/m) nor one of "
                            f"{', '.join(VEHICLE_PRESETS)}") from None
    names = {f.name for f in fields(VehicleParams)}
    changes = {}
    for item in args.set:
        key, eq, value = item.partition("=")
        key = key.strip()
        if not eq or key not in names:
            raise UserError(f"--set {item!r}: expected NAME=VALUE with NAME one of "
                            f"{', '.join(sorted(names))}")
        try:
            changes[key] = float(value)
        except ValueError:
            raise UserError(f"--set {item!r}: {value!r} is not a number") from None
        if not math.isfinite(changes[key]):
            raise UserError(f"--set {item!r}: {value!r} is not a finite number")
    try:
        return vehicle.with_(**changes) if changes else vehicle
    except ValueError as exc:
        raise UserError(str(exc)) from None


def _damper(args):
    from workbench.vehicle.control import damper_from_spec
    try:
        damper = damper_from_spec(args.damper)
    except ValueError as exc:
        raise UserError(f"--damper: {exc}") from None
    if damper is None:
        return None
    if args.current_range:
        from sessions.schema import MAX_CURRENT_A
        try:
            lo, hi = (float(v) for v in args.current_range.split(":"))
            if not (math.isfinite(lo) and math.isfinite(hi)
                    and -MAX_CURRENT_A <= lo <= hi <= MAX_CURRENT_A):
                raise ValueError
            damper = damper.with_range(lo, hi)
        except ValueError:
            raise UserError(f"--current-range {args.current_range!r} must be MIN:MAX with "
                            f"finite MIN ≤ MAX within ±{MAX_CURRENT_A:g}") from None
    return damper


def _check_command(control, damper, option: str, currents=None) -> None:
    """A constant command (or swept currents) must lie in the damper's range: the law would
    clip it silently, and the run would not be the one asked for."""
    if damper is None:
        return
    values = list(currents) if currents is not None else (
        [control.current] if control.law == "constant" else [])
    tol = 1e-9 * max(1.0, abs(damper.i_max), abs(damper.i_min))
    for v in values:
        if not damper.i_min - tol <= v <= damper.i_max + tol:
            raise UserError(f"{option}: {v:g} {damper.unit} is outside the damper's command range "
                            f"{damper.i_min:g}–{damper.i_max:g} {damper.unit} (--current-range "
                            "sets another)")


def _parse(fn, spec: str, option: str):
    try:
        return fn(spec)
    except ValueError as exc:
        raise UserError(f"{option}: {exc}") from None


# -- output ---------------------------------------------------------------------------------
def _summary(result) -> dict:
    from workbench.vehicle.comfort import ride_metrics

    m = ride_metrics(result)
    return {"label": result.label, "info": {k: v for k, v in result.info.items()
                                            if isinstance(v, (str, float, int))},
            "bodies": {b: {"peak_m_s2": bm.peak_m_s2, "a_w_m_s2": bm.a_w_m_s2,
                           "mtvv_m_s2": bm.mtvv_m_s2, "vdv_m_s175": bm.vdv_m_s175,
                           "crest_factor": bm.crest_factor, "comfort": bm.comfort}
                       for b, bm in m.bodies.items()},
            "suspension_travel_m": {"max": m.travel_max_m, "min": m.travel_min_m,
                                    "rms": m.travel_rms_m},
            "tyre_load": {"rms_N": m.tyre_load_rms_N, "peak_N": m.tyre_load_peak_N,
                          "rms_over_static": m.tyre_load_ratio_rms, "wheel_lift": m.wheel_lift},
            "damper_force_peak_N": m.damper_force_peak_N}


def _print_text(road, vehicle, summaries) -> None:
    from workbench.vehicle.model import BODIES, BODY_LABELS

    print(f"road: {road.describe()}; vehicle: Table 3 with k1 = {vehicle.k1_N_m:g} N/m")
    for s in summaries:
        extra = f" [{s['info'].get('damper')}]" if s["info"].get("damper") else ""
        print(f"\n{s['label']}{extra}")
        print(f"  {'body':<14}{'peak':>9}{'a_w':>9}{'MTVV':>9}{'VDV':>9}  comfort (a_w)")
        for b in BODIES:
            m = s["bodies"][b]
            print(f"  {BODY_LABELS[b]:<14}{m['peak_m_s2']:9.3f}{m['a_w_m_s2']:9.3f}"
                  f"{m['mtvv_m_s2']:9.3f}{m['vdv_m_s175']:9.3f}  {m['comfort']}")
        tr, ty = s["suspension_travel_m"], s["tyre_load"]
        print(f"  suspension travel {tr['min'] * 1e3:+.1f} … {tr['max'] * 1e3:+.1f} mm; dynamic "
              f"tyre load r.m.s. {ty['rms_N']:.0f} N ({100 * ty['rms_over_static']:.1f} % of "
              f"static){', WHEEL LIFTS' if ty['wheel_lift'] else ''}; damper force peak "
              f"{s['damper_force_peak_N']:.0f} N")
    print("\nunits: m/s² (VDV m/s^1.75); a_w, MTVV, VDV Wk-weighted (ISO 2631-1)")


def run(args) -> int:
    from workbench.vehicle.control import parse_control
    from workbench.vehicle.roads import ISO8608Road, parse_road
    from workbench.vehicle.simulator import simulate

    check_finite(duration=args.duration, dt=args.dt)
    if args.dt <= 0 or args.substeps < 1 or (args.duration is not None and args.duration <= 0):
        raise UserError("--dt and --duration must be positive and --substeps at least 1")
    if 1.0 / args.dt <= 200.0:
        raise UserError("--dt must be below 5 ms: the Wk weighting needs a rate above 200 Hz")
    if args.duration is not None and args.duration / args.dt > MAX_OUTPUT_SAMPLES:
        raise UserError(f"--duration {args.duration:g} s at --dt {args.dt:g} s is "
                        f"{args.duration / args.dt:.3g} output samples; at most "
                        f"{MAX_OUTPUT_SAMPLES:.0e}")
    if args.workers is not None and args.workers < 1:
        raise UserError("--workers must be at least 1")
    if args.out:
        check_output(args.out, "--out", "dir")
    if args.table4:
        return _table4(args)
    vehicle = _vehicle(args)
    road = _parse(parse_road, args.road, "--road")
    if args.duration and isinstance(road, ISO8608Road) and "duration=" not in args.road:
        road = replace(road, duration_s_=args.duration)     # drive a road as long as the run
    control = _parse(parse_control, args.control, "--control")
    damper = _damper(args)
    _check_command(control, damper, f"--control {args.control}")
    if args.sweep:
        return _sweep(args, vehicle, road, damper, control)
    kw = dict(duration_s=args.duration, dt_out_s=args.dt, substeps=args.substeps)
    results = [simulate(vehicle, road, **kw)]
    if damper is not None:
        results.append(simulate(vehicle, road, damper, control, **kw))
    summaries = [_summary(r) for r in results]
    notes = list(getattr(damper, "notes", ()) or ())
    if args.out:
        _plots(args.out, results, road)
    if args.json:
        from workbench.vehicle.model import transmissibility_peak

        f_res, peak = transmissibility_peak(vehicle)
        print_json({"road": road.describe(), "vehicle": vehicle.to_dict(),
                    "seat_to_head": {"resonance_Hz": f_res, "peak": peak}, "runs": summaries,
                    "damper_notes": notes}, "simulate", indent=2)
    else:
        _print_text(road, vehicle, summaries)
        for note in notes:
            print(f"note: {note}")
        if args.out:
            print(f"plots written to {args.out}/")
    return 0


def _plots(out: Path, results, road) -> None:
    from workbench.vehicle import plots
    from workbench.vehicle.model import boileau_rakheja, paper

    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"--out {out}: cannot create the directory ({exc.strerror})") from None
    plots.acceleration_panels(results, out / "accelerations.png", title=road.describe())
    plots.head_displacement(results, out / "head_displacement.png", title=road.describe())
    curves = {"k1 = 10000 (paper)": paper(), "k1 = 310000 (Boileau & Rakheja)": boileau_rakheja()}
    if results[0].vehicle not in curves.values():
        curves[f"this run, k1 = {results[0].vehicle.k1_N_m:g}"] = results[0].vehicle
    plots.transmissibility(curves, out / "transmissibility.png")


def _table4(args) -> int:
    from workbench.vehicle import table4

    t = table4.compare()
    if args.out:
        from workbench.vehicle.control import Control, damper_from_preset
        from workbench.vehicle.model import paper
        from workbench.vehicle.simulator import simulate

        runs = [simulate(paper(), table4.BUMP),
                simulate(paper(), table4.BUMP, damper_from_preset("paper-table2"),
                         Control("constant", current=table4.CURRENT_A),
                         label="MR, Table 2 at 0.4 A")]
        _plots(args.out, runs, table4.BUMP)
    if args.json:
        print_json(t.to_dict(), "simulate", indent=2)
    else:
        print(t.markdown())
        if args.out:
            print(f"\nplots written to {args.out}/")
    return 0


def _sweep(args, vehicle, road, damper, control) -> int:
    from workbench.vehicle.sweep import Case, parse_sweep, run_cases, sweep_cases

    param, values = _parse(parse_sweep, args.sweep, "--sweep")
    if param == "current":
        _check_command(control, damper, f"--sweep {args.sweep}", currents=values)
    base = Case(road=road, vehicle=vehicle, damper=damper, control=control,
                duration_s=args.duration)
    try:
        cases = sweep_cases(base, param, values)
        if damper is not None and param not in ("current", "gain", "sky", "ground", "alpha"):
            # Road/vehicle sweeps: each MR case beside its passive twin.
            cases = [c for case in cases for c in (replace(
                case, damper=None, label=case.label + " passive"), case)]
        elif damper is not None:
            # Control sweeps: one passive baseline on the same road.
            cases = [replace(base, damper=None, label="passive")] + cases
    except (ValueError, TypeError) as exc:
        raise UserError(f"--sweep {args.sweep}: {exc}") from None
    rows = run_cases(cases, workers=args.workers or os.cpu_count())
    if args.json:
        print_json(rows, "simulate", indent=2)
        return 0
    print(f"{'case':<24}{'control':<28}{'head a_w':>9}{'head MTVV':>10}{'head VDV':>9}"
          f"{'seat a_w':>9}{'tyre rms/st':>12}")
    for r in rows:
        print(f"{r['label']:<24}{r['control'][:27]:<28}{r['head.a_w']:9.3f}{r['head.mtvv']:10.3f}"
              f"{r['head.vdv']:9.3f}{r['seat.a_w']:9.3f}{r['tyre_load_ratio_rms']:12.3f}")
    return 0

