"""`workbench characterise SESSION`: the damper lab's analyses of a session.

    workbench characterise runs/s1
    workbench characterise runs/s1 --spec front.toml --report out/ --pdf --export tables/
    workbench characterise runs/s1 --json

Characteristic points (force at peak velocity, rebound and compression, per current), loops
with energy and equivalent damping, loop quality (empty stroke, fluctuation δ), gas force and
friction from the low-speed steps, MR figures (dynamic range, current-step response,
hysteresis), results against temperature, and with --spec a pass/fail report. --json prints
one JSON object (`CharacterisationResult.to_dict`). --export writes points.csv, the damper
table (damper_table.csv, which `workbench simulate --damper` takes) and one Adams-style
property file per current. Exit code 1 when a spec was given and it fails, 2 on bad input.
"""
from __future__ import annotations

import math
import sys

from workbench.commands._checks import check_finite, check_output, print_json, warn
from workbench.errors import UserError


def register(subparsers) -> None:
    p = subparsers.add_parser("characterise", help="damper-lab analyses and spec pass/fail",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("session", help="session directory")
    p.add_argument("--spec", help="damper spec file (TOML): target forces, tolerances, limits")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("--report", help="write an HTML report with figures into this folder")
    p.add_argument("--pdf", action="store_true", help="with --report, also write report.pdf")
    p.add_argument("--export", help="write points.csv, damper_table.csv and .dpr files here")
    p.add_argument("--compare", action="append", default=[], metavar="SESSION",
                   help="overlay another session's characteristic in the report (repeatable)")
    p.add_argument("--gas-session", metavar="SESSION",
                   help="take the gas force from this session when SESSION has no gas test")
    p.add_argument("--window-fraction", type=float,
                   help="evaluation window half-width, fraction of the stroke (default 0.05 or "
                        "the protocol's)")
    p.add_argument("--warmup-cycles", type=int, help="cycles skipped per step (default: the "
                                                     "protocol's, else 0)")
    p.add_argument("--max-cycles", type=int, help="evaluate at most the last N cycles per step")
    p.add_argument("--compression", choices=("negative", "positive"),
                   help="the velocity sign of the compression stroke (default negative)")
    p.add_argument("--no-gas-subtraction", action="store_true",
                   help="report the forces as recorded even when a gas force was measured")
    p.set_defaults(func=run)


def settings_of(args) -> dict:
    check_finite(window_fraction=args.window_fraction)
    s = {}
    if args.window_fraction is not None:
        s["window_fraction"] = args.window_fraction
    if args.warmup_cycles is not None:
        s["warmup_cycles"] = args.warmup_cycles
    if args.max_cycles is not None:
        s["max_cycles"] = args.max_cycles
    if args.compression:
        s["compression"] = f"{args.compression}_velocity"
    if args.no_gas_subtraction:
        s["subtract_gas"] = False
    from fits.characterise import Settings, SettingsError
    try:
        Settings.from_mapping(s)
    except SettingsError as exc:
        raise UserError(str(exc).replace("setting ", "--", 1).replace("_", "-", 1)) from None
    return s


def _open(path, what: str):
    from sessions.store import SessionError, open_session
    try:
        session = open_session(path)
        _ = session.samples      # loaded and validated now: one line if it is broken
        return session
    except SessionError as exc:
        raise UserError(f"{what}: {exc}" if what else str(exc)) from None


def run(args) -> int:
    from fits.characterise import characterise
    from fits.characterise.spec import SpecError, load_spec

    settings = settings_of(args)
    if args.pdf and not args.report:
        raise UserError("--pdf needs --report DIR")
    if args.report:
        check_output(args.report, "--report", "dir")
    if args.export:
        check_output(args.export, "--export", "dir")
    spec = None
    if args.spec:
        try:
            spec = load_spec(args.spec)
        except SpecError as exc:
            raise UserError(str(exc)) from None
    session = _open(args.session, "")
    others = [(path, _open(path, "--compare")) for path in args.compare]
    gas = None
    try:
        if args.gas_session:
            gas = characterise(_open(args.gas_session, "--gas-session"), settings=settings).gas
            if gas is None:
                raise UserError(f"--gas-session {args.gas_session}: has no low-speed step to "
                                "measure a gas force on")
        result = characterise(session, spec=spec, settings=settings, gas=gas)
        compared = [(path, characterise(s, settings=settings)) for path, s in others]
    except ValueError as exc:
        raise UserError(f"cannot characterise {args.session}: {exc}") from None
    if not result.points:
        raise UserError(f"{args.session}: no step has a full cycle to evaluate "
                        f"({'; '.join(result.notes) or 'no cycles found'})")
    for note in result.notes:
        warn("characterise", note)
    written = []
    if args.report:
        from fits.characterise.report import write_report
        written += write_report(result, args.report, others=compared, pdf=args.pdf)
    if args.export:
        written += export(result, args.export)
    if args.json:
        out = result.to_dict()
        out["written"] = [str(p) for p in written]
        print_json(out, "characterise")
    else:
        print_text(result)
        for p in written:
            print(f"written: {p}")
    return 1 if result.spec is not None and result.spec.verdict == "FAIL" else 0


def export(result, folder) -> list:
    from pathlib import Path

    from fits.characterise.export import (
        DamperTableError,
        write_damper_table,
        write_points_csv,
        write_property_files,
    )
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    files = [write_points_csv(result, out / "points.csv")]
    try:
        files.append(write_damper_table(result, out / "damper_table.csv"))
        files += write_property_files(result, out)
    except DamperTableError as exc:
        warn("characterise", f"no damper table written: {exc}")
    return files


def _g(v, fmt=".4g") -> str:
    return "–" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, fmt)


def print_text(result, out=None) -> None:
    out = out or sys.stdout
    net = result.gas_subtracted
    print(f"session {result.session_id}: {len(result.points)} characteristic points from "
          f"{len(result.loops)} steps; forces {'net of the gas force' if net else 'as recorded'}",
          file=out)
    print(f"  {'step':<18}{'I [A]':>7}{'v_reb':>8}{'F_reb':>9}{'v_comp':>8}{'F_comp':>9}"
          f"{'E [J]':>9}{'c_eq N·s/m':>11}{'δ %':>6}{'empty mm':>9}", file=out)
    qual = {q.segment: q for q in result.quality}
    for lp in result.loops:
        ps = [p for p in result.points if p.segment == lp.segment]
        reb = next((p for p in ps if p.direction == "rebound"), None)
        comp = next((p for p in ps if p.direction == "compression"), None)
        q = qual.get(lp.segment)
        print(f"  {lp.label[:17]:<18}{lp.current_A:7.3g}"
              f"{_g(reb and reb.velocity_m_s, '8.3f') if reb else '       –'}"
              f"{_g(reb and reb.net_N, '9.1f') if reb else '        –'}"
              f"{_g(comp and comp.velocity_m_s, '8.3f') if comp else '       –'}"
              f"{_g(comp and comp.net_N, '9.1f') if comp else '        –'}"
              f"{lp.energy_J:9.3g}{lp.c_eq_Ns_m:11.0f}"
              f"{_g(q.fluctuation_pct, '6.2f') if q else '–':>6}"
              f"{_g(q.empty_stroke_max_m * 1e3, '9.3f') if q else '–':>9}", file=out)
    if result.gas is not None:
        g = result.gas
        print(f"gas force {g.gas_force_mid_N:.1f} N at mid-stroke (pushing the rod out), "
              f"stiffness {g.stiffness_N_m:.0f} N/m", file=out)
    if result.friction is not None:
        f = result.friction
        extra = (f"; {f.friction_zero_speed_N:.1f} N at zero speed (viscous "
                 f"{f.viscous_Ns_m:.0f} N·s/m out)" if f.friction_zero_speed_N is not None else "")
        print(f"friction {f.friction_N:.1f} N at {f.speed_m_s * 1e3:.3g} mm/s{extra}", file=out)
    for d in result.dynamic_range:
        print(f"dynamic range {d.direction} at {d.speed_m_s:.3g} m/s: {d.ratio:.2f} "
              f"({d.current_high_A:g} A / {d.current_low_A:g} A)", file=out)
    for s in result.steps:
        print(f"current step {s.current_from_A:g} → {s.current_to_A:g} A at "
              f"{s.t10_current_s:.3f} s: t10→t90 {_g(s.response_time_s * 1e3, '.1f')} ms, "
              f"overshoot {_g(s.overshoot_pct, '.1f')} %{' (' + s.note + ')' if s.note else ''}",
              file=out)
    for h in result.hysteresis:
        print(f"hysteresis {h.direction} at {h.current_A:g} A: {h.difference_N:+.1f} N "
              f"({h.share_of_range_pct:+.2f} % of range)", file=out)
    for t in result.thermal:
        print(f"thermal {t.current_A:g} A {t.direction}: {t.fade_pct_per_K:+.3f} %/K over "
              f"{t.t_min_C:.1f}–{t.t_max_C:.1f} °C", file=out)
    if result.spec is not None:
        rep = result.spec
        print(f"\nspec {rep.name}: {rep.verdict}", file=out)
        for r in rep.rows:
            print(f"  {r.verdict:<13}{r.item:<22}{r.condition:<34}{r.target:<26}"
                  f"{_g(r.measured, '.4g'):>9} {r.unit}{'  ' + r.note if r.note else ''}",
                  file=out)
