"""`workbench plot SESSION --fit FIT.json --out DIR`: the paper's Figs. 4–6 as PNG files.

For every current level (or one, with --level): force vs time, vs displacement and vs velocity,
measured and model, each with the residual panel beneath.
"""
from __future__ import annotations

from workbench.commands._checks import check_finite, check_output
from workbench.commands.evaluate import load_fit_or_fail
from workbench.commands.fit import add_transients_option, open_session_or_fail
from workbench.errors import UserError


def register(subparsers) -> None:
    p = subparsers.add_parser("plot", help="comparison plots of a fit on a session (PNG)",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("session")
    p.add_argument("--fit", required=True, help="fit file written by `workbench fit --out`")
    p.add_argument("--out", required=True, help="directory for the PNG files")
    p.add_argument("--level", type=float, help="only this current level (A)")
    add_transients_option(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from fits.report.comparison import save_comparison_plots
    from sessions.store import fit_mask
    check_finite(level=args.level)
    check_output(args.out, "--out", "dir")
    result = load_fit_or_fail(args.fit)
    samples, meta = open_session_or_fail(args.session, args.include_transients)
    pred = result.predict(samples)
    try:
        paths = save_comparison_plots(samples, pred, args.out, level=args.level,
                                      mask=fit_mask(samples, meta))
    except ValueError as exc:
        raise UserError(f"cannot plot {args.session}: {exc}") from None
    for p in paths:
        print(p)
    return 0
