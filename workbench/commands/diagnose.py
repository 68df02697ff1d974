"""`workbench diagnose SESSION`: which physical effect is the model missing?

Fits the base model (or starts from `--fit FIT.json`), refits it with each catalogue effect,
judges every candidate on held-out cycles with ΔBIC, and names the most likely missing effect
(or none). `--add EFFECT ...` adds effects (in order) and records the error history;
`--out FIT.json` saves the resulting model (Spencer + the effects added) as a fit file for
`workbench simulate` and `evaluate`; `--report DIR` writes the residual views as PNG and an
HTML page.
"""
from __future__ import annotations

import sys

from workbench.commands._checks import check_output, print_json
from workbench.commands.fit import add_transients_option
from workbench.errors import UserError


def register(subparsers) -> None:
    p = subparsers.add_parser("diagnose", help="rank the physical effects the model misses",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("session", help="session directory")
    p.add_argument("--fit", help="start from this fit file (`workbench fit --out`)")
    p.add_argument("--mode", choices=("global", "per_level"), default="global",
                   help="base model without --fit: one current-dependent set or one per level")
    p.add_argument("--add", nargs="+", default=[], metavar="EFFECT",
                   help="effects to add after ranking, in order (e.g. --add fluid_inertia)")
    p.add_argument("--effects", nargs="+", metavar="EFFECT",
                   help="rank only these effects (default: the whole catalogue)")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("--report", metavar="DIR", help="write PNG views and index.html here")
    p.add_argument("--out", metavar="FIT.json",
                   help="save the diagnosed model (with the --add effects) as a fit file")
    add_transients_option(p)
    p.set_defaults(func=run)


def _check_effects(names, what: str) -> None:
    from fits.model.effects import EFFECTS
    bad = [n for n in names if n not in EFFECTS]
    if bad:
        raise UserError(f"unknown effect(s) {', '.join(bad)} in {what}; the catalogue has "
                        f"{', '.join(EFFECTS)}")


def run(args) -> int:
    import numpy as np

    from fits.diagnosis.data import check_diagnosable
    from fits.diagnosis.ranking import Diagnosis
    from workbench.commands.fit import open_session_or_fail

    _check_effects(args.add, "--add")
    if args.effects:
        _check_effects(args.effects, "--effects")
    if args.report:
        check_output(args.report, "--report", "dir")
    if args.out:
        check_output(args.out, "--out", "file")
    base_model = None
    if args.fit:
        from fits.estimation.fit import FitResult
        from fits.estimation.fitfile import FitFileError
        try:
            base_model = FitResult.from_json(args.fit).damper_model()
        except FitFileError as exc:
            raise UserError(str(exc)) from None
        except (ValueError, KeyError, TypeError) as exc:
            raise UserError(f"{args.fit}: cannot build the model ({exc})") from None
    samples, meta = open_session_or_fail(args.session, args.include_transients)
    try:
        check_diagnosable(samples, meta)
    except ValueError as exc:
        raise UserError(f"{args.session}: {exc}") from None
    say = (lambda m: None) if args.json else (lambda m: print(m, file=sys.stderr))
    say("fitting the base model ...")
    stage = "fit the base model"
    try:
        diag = Diagnosis.start(samples, base_model=base_model, metadata=meta, mode=args.mode)
        stage = "rank the effects"
        say("ranking the catalogue effects ...")
        ranking = diag.rank(effects=args.effects)
        result = diag.to_dict(ranking)
        for name in args.add:
            if name in diag.model.effects:
                continue
            stage = f"add {name}"
            say(f"adding {name} ...")
            diag.add(name)
        result["history"] = [h.to_dict() for h in diag.history]
        result["model_effects"] = {k: dict(v) for k, v in diag.model.effects.items()}
        stage = "study the residual"
        views = diag.views()
        result["where"] = views.where
        hint = diag.hint()
        result["hint"] = hint.to_dict()
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise UserError(f"{args.session}: cannot {stage} ({' '.join(str(exc).split())})") from None
    if args.out:
        from fits.diagnosis.diagnosed_fit import fit_result_of
        fit_result_of(diag, str(meta.get("session_id", ""))).to_json(args.out)
        result["fit_file"] = str(args.out)
    if args.report:
        from fits.report.diagnosis import write_report
        page = write_report(args.report, views, result, hint_text=hint.text)
        result["report"] = str(page)
    if args.json:
        print_json(result, "diagnose")
        return 0
    _print_human(result)
    return 0


def _print_human(result: dict) -> None:
    b, ref = result["base"], result["reference"]
    print(f"base model: RMSE {b['rmse_N']:.2f} N, validation {b['validation_rmse_N']:.2f} N; "
          f"refitted as the candidates are (the yardstick below): validation "
          f"{ref['validation_rmse_N']:.2f} N")
    print(f"{'effect':20s} {'size':>10s} {'valid. RMSE [N]':>15s} {'ΔBIC':>10s} {'gain':>7s}  "
          "significant  why")
    cands = sorted(result.get("candidates", []), key=lambda c: not c["significant"])
    for c in cands:
        print(f"{c['effect']:20s} {c['size']:>10s} {c['validation_rmse_N']:15.2f} "
              f"{c['delta_bic']:10.1f} {100 * c['validation_gain']:6.1f}%  "
              f"{'yes' if c['significant'] else 'no ':11s}  {c['note']}")
    v = result.get("verdict")
    print(f"verdict: {v}" if v else "verdict: no missing effect found")
    if result.get("field_lag"):
        print("field lag:", result["field_lag"]["sentence"])
    for name, why in (result.get("not_ranked") or {}).items():
        print(f"{name}: {why}")
    print(result["where"]["summary"])
    print("hint:", result["hint"]["text"])
    if len(result["history"]) > 1:
        print("history: " + " → ".join(f"{h['label']} {h['validation_rmse_N']:.2f} N"
                                        for h in result["history"]))
    if result.get("report"):
        print(f"report: {result['report']}")
