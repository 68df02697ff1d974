"""`workbench evaluate SESSION --fit FIT.json`: score a saved fit on a session, no refitting.

The model's parameters stay as saved; only each block's initial internal state (y0, z0: two
numbers per continuous block) is fitted, so no block starts from an arbitrary state. The metrics
are the fit's (fits/estimation/metrics.py), overall and per current level.
"""
from __future__ import annotations

import numpy as np

from workbench.commands._checks import print_json, warn
from workbench.commands.fit import add_transients_option, open_session_or_fail, r2_warnings
from workbench.errors import UserError


def register(subparsers) -> None:
    p = subparsers.add_parser("evaluate", help="score a saved fit on a session (no refitting)",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("session")
    p.add_argument("--fit", required=True, help="fit file written by `workbench fit --out`")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    add_transients_option(p)
    p.set_defaults(func=run)


def load_fit_or_fail(path):
    from fits.estimation.fit import FitResult
    from fits.estimation.fitfile import FitFileError
    try:
        return FitResult.from_json(path)
    except FitFileError as exc:
        raise UserError(str(exc)) from None


def evaluate(result, samples, meta) -> dict:
    from fits.estimation import metrics
    from fits.report.comparison import levels_of
    from sessions.store import fit_mask
    pred = result.predict(samples)
    rows = fit_mask(samples, meta)
    n_par = int(result.metrics.get("n_params", 0) or 0)
    f = samples["force_N"].to_numpy()
    out = metrics.score(f, pred, n_par, rows)
    cur = samples["current_A"].to_numpy()
    levels = []
    for lv in levels_of(samples):
        m = rows & (np.abs(cur - lv) <= 0.05)
        levels.append({"current_A": lv, **metrics.score(f, pred, 0, m)})
    return {"session_id": meta.get("session_id"), "fit_mode": result.mode,
            "rmse_N": out["rmse_N"], "nrmse": out["nrmse"], "r2": out["r2"], "metrics": out,
            "levels": levels}


def run(args) -> int:
    result = load_fit_or_fail(args.fit)
    samples, meta = open_session_or_fail(args.session, args.include_transients)
    report = evaluate(result, samples, meta)
    bad_r2 = r2_warnings(report, "saved fit")
    if bad_r2:
        report["metrics"] = {**report["metrics"], "warnings": bad_r2}
        report["warnings"] = bad_r2
        for w in bad_r2:
            warn("evaluate", w)
    if args.json:
        print_json(report, "evaluate")
    else:
        print(f"{args.fit} on {args.session}: RMSE {report['rmse_N']:.2f} N, NRMSE "
              f"{100 * report['nrmse']:.2f} %, R² {report['r2']:.4f}")
        for lv in report["levels"]:
            print(f"  {lv['current_A']:.3f} A: RMSE {lv['rmse_N']:.2f} N, NRMSE "
                  f"{100 * lv['nrmse']:.2f} %")
    return 0
