"""`workbench fit SESSION`: fit the Spencer model per current level or globally across currents.

    workbench fit runs/s1 --per-level --out fit.json
    workbench fit runs/s1 --global --with fluid_inertia --json

With --json one JSON object goes to stdout: rmse_N, nrmse, r2, metrics, validation (the same
metrics on held-out cycles), levels [{current_A, params, stderr, rmse_N, nrmse, ...}], global,
effects, warnings. Otherwise a short table. The fit is saved with --out (fits/estimation/fitfile.py format).
"""
from __future__ import annotations

import math
import sys

from workbench.commands._checks import check_finite, check_output, print_json, warn
from workbench.errors import UserError


def register(subparsers) -> None:
    p = subparsers.add_parser("fit", help="fit the Spencer model to a session",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("session", help="session directory")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--per-level", dest="mode", action="store_const", const="per_level",
                      help="one parameter set per current level (default)")
    mode.add_argument("--global", dest="mode", action="store_const", const="global",
                      help="one current-dependent parameter set (α, c0, c1 linear in current)")
    p.add_argument("--with", dest="effects", action="append", default=[], metavar="EFFECT",
                   help="also fit a physical effect from fits.model.effects (repeatable)")
    p.add_argument("--out", help="write the fit as JSON here")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    add_holdout_options(p)
    add_transients_option(p)
    p.set_defaults(func=run, mode="per_level")


def add_holdout_options(parser) -> None:
    parser.add_argument("--no-holdout", action="store_true",
                        help="fit every cycle (no held-out validation cycles)")
    parser.add_argument("--holdout-fraction", type=float, default=None,
                        help="fraction of whole cycles per segment held out (default 0.25, "
                             "as in the diagnosis)")


def add_transients_option(parser) -> None:
    parser.add_argument("--include-transients", action="store_true",
                        help="also score the flagged run-in from rest and stop of each segment "
                             "(left out by default)")


def open_session_or_fail(path, include_transients: bool = False):
    """(samples, metadata) of a session directory; UserError with one sentence otherwise.
    With `include_transients` the metadata says to score the flagged transients too."""
    from sessions.store import SessionError, open_session, with_transients_scored
    try:
        s = open_session(path)
        meta = with_transients_scored(s.metadata) if include_transients else s.metadata
        return s.samples, meta
    except SessionError as exc:
        raise UserError(str(exc)) from None


def r2_warnings(report: dict, what: str) -> list[str]:
    """A sentence for each R² ≤ 0 (overall, held-out, per level): the model explains none of
    the force's variance there, whatever the optimiser reported."""
    out = []
    parts = [("", report.get("metrics") or {}), ("held-out ", report.get("validation") or {})]
    parts += [(f"{lv.get('current_A', 0):g} A level ", lv) for lv in report.get("levels") or []]
    for label, m in parts:
        r2 = m.get("r2")
        if isinstance(r2, (int, float)) and math.isfinite(r2) and r2 <= 0:
            out.append(f"{label}R² = {r2:.3g} ≤ 0: the {what} explains none of the measured "
                       "force's variance (worse than its mean); do not use it")
    return out


def print_table(summary: dict, out=None) -> None:
    out = out or sys.stdout          # looked up per call (stdout may be redirected)
    v = summary.get("validation") or {}
    print(f"mode {summary['mode']}: RMSE {summary['rmse_N']:.2f} N, NRMSE "
          f"{100 * summary['nrmse']:.2f} %, R² {summary['metrics'].get('r2', float('nan')):.4f}"
          + (f"; held-out RMSE {v['rmse_N']:.2f} N, NRMSE {100 * v['nrmse']:.2f} %" if v else ""),
          file=out)
    for lv in summary["levels"]:
        lv_v = lv.get("validation") or {}
        print(f"  {lv['current_A']:.3f} A: RMSE {lv['rmse_N']:.2f} N, NRMSE "
              f"{100 * lv['nrmse']:.2f} %"
              + (f" (held-out {100 * lv_v['nrmse']:.2f} %)" if lv_v.get("nrmse") else ""),
              file=out)
        for w in lv.get("warnings") or []:
            print(f"    warning: {w}", file=out)
    for w in summary.get("warnings") or []:
        print(f"  warning: {w}", file=out)


def run(args) -> int:
    from fits.estimation.data import HOLDOUT_FRACTION
    from fits.estimation.fit import fit
    fraction = HOLDOUT_FRACTION if args.holdout_fraction is None else args.holdout_fraction
    check_finite(holdout_fraction=fraction)
    if not 0.0 <= fraction < 0.9:
        raise UserError("--holdout-fraction must be between 0 and 0.9")
    if args.out:
        check_output(args.out, "--out", "file")
    if args.effects:
        from fits.model.effects import EFFECTS
        bad = [n for n in args.effects if n not in EFFECTS]
        if bad:
            raise UserError(f"unknown effect(s) {', '.join(bad)}; the catalogue has "
                            f"{', '.join(EFFECTS)}")
    samples, meta = open_session_or_fail(args.session, args.include_transients)
    progress = None
    if not args.json:
        def progress(fraction, message):
            print(f"\r[{100 * fraction:5.1f} %] {message:<50}", end="", file=sys.stderr,
                  flush=True)
    try:
        result = fit(samples, mode=args.mode, effects=tuple(args.effects), metadata=meta,
                     holdout=None if args.no_holdout else "last_cycles",
                     holdout_fraction=fraction, progress=progress,
                     session_id=str(meta.get("session_id", "")))
    except (ValueError, KeyError) as exc:
        raise UserError(f"cannot fit {args.session}: {exc}") from None
    if progress:
        print(file=sys.stderr)
    if args.out:
        from fits.estimation.fitfile import FitFileError, check_fit_dict, fit_to_dict
        try:        # what is written must load again: finite and within physical bounds
            check_fit_dict(fit_to_dict(result), "the fitted parameters")
        except FitFileError as exc:
            raise UserError(f"{exc}; the fit was not written") from None
        result.to_json(args.out)
    summary = result.summary()
    if args.out:
        summary["fit_file"] = str(args.out)
    bad_r2 = r2_warnings(summary, "fit")
    if bad_r2:
        summary["metrics"] = {**summary["metrics"], "warnings": bad_r2}
        summary["warnings"] = list(summary.get("warnings") or []) + bad_r2
        for w in bad_r2:
            warn("fit", w)
    if args.json:
        print_json(summary, "fit")
    else:
        print_table(summary)
        if args.out:
            print(f"fit written to {args.out}")
    return 0
