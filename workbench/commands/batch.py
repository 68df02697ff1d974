"""`workbench batch fit|diagnose|characterise SESSION_OR_FOLDER... --out RESULTS.parquet`: run
one job on every session of an archive, the same way, on a Dask cluster; one row per session.

    workbench batch fit archive/2026-09-* --out runs/fit.parquet --per-level
    workbench batch diagnose archive --out runs/diag.parquet --scheduler tcp://10.0.0.5:8786
    workbench batch report runs/fit.parquet --out runs/population.html

Without --scheduler a local cluster runs one worker process per core (--workers N to choose).
Each finished row is on disk at once (RESULTS.parquet.parts/); RESULTS.parquet is written at the
end and on Ctrl-C. Rerunning the same command skips the sessions already done with the same
settings (failed ones too, unless --retry-failed). A session that fails gets its reason in its
row and the batch goes on. Exit code 0 when the batch ran (see the rows for failed sessions),
2 for bad input, 130 when interrupted.
"""
from __future__ import annotations

import json
import signal
import sys
import threading

from workbench.commands._checks import check_finite, check_output, print_json
from workbench.commands.fit import add_holdout_options, add_transients_option
from workbench.errors import UserError


def register(subparsers) -> None:
    p = subparsers.add_parser("batch", help="fit, diagnose or characterise many sessions",
                              description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="batch_task", metavar="TASK")
    fit = _task_parser(sub, "fit", "fit the Spencer model to every session")
    mode = fit.add_mutually_exclusive_group()
    mode.add_argument("--per-level", dest="mode", action="store_const", const="per_level",
                      help="one parameter set per current level (default)")
    mode.add_argument("--global", dest="mode", action="store_const", const="global",
                      help="one current-dependent parameter set")
    fit.add_argument("--with", dest="effects", action="append", default=[], metavar="EFFECT",
                     help="also fit a physical effect (repeatable)")
    add_holdout_options(fit)
    fit.set_defaults(mode="per_level")
    diag = _task_parser(sub, "diagnose", "rank the missing physical effects of every session")
    diag.add_argument("--mode", choices=("global", "per_level"), default="global",
                      help="base model: one current-dependent set or one per level")
    diag.add_argument("--effects", nargs="+", metavar="EFFECT",
                      help="rank only these effects (default: the whole catalogue)")
    char = _task_parser(sub, "characterise", "characterise every session (when available)",
                        transients=False)
    char.add_argument("--spec", help="a damper spec file: pass/fail rows")
    char.add_argument("--gas-session", help="a session whose gas curve is used when a session "
                                            "has no low-speed step")
    char.add_argument("--setting", action="append", default=[], metavar="NAME=VALUE",
                      help="a characterisation setting (repeatable; VALUE read as JSON if it "
                           "can be)")
    rep = sub.add_parser("report", help="the population report of a results file",
                         description="Parameter distributions per current across dampers, "
                                     "outliers by median and MAD, as one HTML page.")
    rep.add_argument("results", help="RESULTS.parquet of a batch")
    rep.add_argument("--out", required=True, help="HTML file to write")
    _population_options(rep)
    rep.set_defaults(func=run_report)
    p.set_defaults(func=lambda args: _no_task(p))


def _no_task(parser) -> int:
    parser.print_help(sys.stderr)
    return 2


def _population_options(p) -> None:
    p.add_argument("--task", help="which task's rows (default: the set with most rows)")
    p.add_argument("--settings", metavar="HASH", help="which settings hash (a prefix will do)")
    p.add_argument("-k", type=float, default=3.5,
                   help="outlier cut in robust standard deviations (default 3.5)")
    p.add_argument("--judge", nargs="+", metavar="PARAM",
                   help="count outliers of these parameters only (e.g. c0 c1 alpha); "
                        "default: all")


def _task_parser(sub, name: str, text: str, transients: bool = True):
    p = sub.add_parser(name, help=text, description=text)
    p.add_argument("sessions", nargs="+", metavar="SESSION_OR_FOLDER",
                   help="session folders, or folders holding sessions at any depth")
    p.add_argument("--out", required=True, metavar="RESULTS.parquet", help="results file")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="an existing Dask scheduler (e.g. tcp://host:8786) instead of a local "
                        "cluster")
    p.add_argument("--workers", type=int, help="local worker processes (default: one per core)")
    p.add_argument("--retry-failed", action="store_true",
                   help="run again the sessions whose row says failed")
    p.add_argument("--report", metavar="HTML", help="also write the population report here")
    p.add_argument("--judge", nargs="+", metavar="PARAM",
                   help="in the report, count outliers of these parameters only")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print the outcome as one JSON object")
    if transients:
        add_transients_option(p)
    p.set_defaults(func=run, task=name)
    return p


def settings_of(args) -> dict:
    if args.task == "fit":
        settings = {"mode": args.mode, "effects": list(args.effects),
                    "holdout": None if args.no_holdout else "last_cycles",
                    "include_transients": bool(args.include_transients)}
        if args.holdout_fraction is not None:      # else the library's (normalise_fit)
            check_finite(holdout_fraction=args.holdout_fraction)
            settings["holdout_fraction"] = args.holdout_fraction
        return settings
    if args.task == "diagnose":
        return {"mode": args.mode, "effects": args.effects,
                "include_transients": bool(args.include_transients)}
    if args.task == "characterise":
        out = {}
        for item in args.setting:
            name, eq, value = item.partition("=")
            if not eq or not name.strip():
                raise UserError(f"--setting {item!r}: write NAME=VALUE")
            try:
                out[name.strip()] = json.loads(value)
            except ValueError:
                out[name.strip()] = value
        if args.spec:
            out["spec"] = args.spec
        if args.gas_session:
            out["gas_session"] = args.gas_session
        return out
    return {}


class _TermAsInterrupt:
    """SIGTERM (a `kill`, a scheduler stopping the job) ends the batch as Ctrl-C does: what is
    queued is cancelled and the rows kept are consolidated."""

    def __enter__(self):
        self._old = None
        if threading.current_thread() is threading.main_thread():
            self._old = signal.signal(signal.SIGTERM, self._raise)
        return self

    @staticmethod
    def _raise(signum, frame):
        raise KeyboardInterrupt

    def __exit__(self, *exc):
        if self._old is not None:
            signal.signal(signal.SIGTERM, self._old)


def run(args) -> int:
    from workbench.batch.discover import find_sessions
    from workbench.batch.runner import run_batch
    from workbench.batch.tasks import get_task

    why = get_task(args.task).unavailable()
    if why:
        raise UserError(why)
    if args.workers is not None:
        if args.scheduler:
            raise UserError("--workers sets the local cluster's size; an existing cluster "
                            "(--scheduler) has its own workers")
        if args.workers < 1:
            raise UserError(f"--workers {args.workers}: at least 1")
    settings = settings_of(args)
    out = check_output(args.out, "--out", "file")
    if args.report:
        check_output(args.report, "--report", "file")
    paths = find_sessions(args.sessions)
    say = (lambda line: None) if args.json else (lambda line: print(line, file=sys.stderr))
    with _TermAsInterrupt():
        outcome = run_batch(args.task, paths, settings, out, scheduler=args.scheduler,
                            workers=args.workers, retry_failed=args.retry_failed,
                            progress=not (args.no_progress or args.json), say=say)
    report = None
    if args.report and not outcome.interrupted:
        report = _write_report(out, args.report, task=args.task, settings=outcome.settings_hash,
                               judged=args.judge)
    if args.json:
        print_json({**vars(outcome), "out": str(outcome.out), "report": report}, "batch")
    else:
        _print_outcome(outcome, report)
    return 130 if outcome.interrupted else 0


def _print_outcome(o, report) -> None:
    if o.interrupted:
        print(f"interrupted: {o.ok + o.failed} row(s) of this run kept in {o.out} "
              f"({o.ok} ok, {o.failed} failed); {o.remaining} session(s) not done: rerun the "
              "same command to run only those", file=sys.stderr)
        return
    print(f"batch {o.task}: {o.ok} ok, {o.failed} failed, {o.skipped} already done "
          f"(settings {o.settings_hash[:12]}) in {o.seconds:.1f} s -> {o.out}")
    if o.failed:
        print(f"  the failed sessions' reasons are in the 'reason' column of {o.out}")
    if report:
        print(f"population report: {report}")


def _write_report(results, out, *, task=None, settings=None, k: float = 3.5,
                  judged=None) -> str | None:
    from workbench.batch.population import load_population, write_report

    try:
        pop = load_population(results, task=task, settings_hash=settings, k=k, judged=judged)
    except ValueError as exc:
        raise UserError(f"{results}: {exc}") from None
    return str(write_report(pop, out))


def run_report(args) -> int:
    check_finite(k=args.k)
    if args.k <= 0:
        raise UserError(f"-k {args.k}: must be positive")
    check_output(args.out, "--out", "file")
    page = _write_report(args.results, args.out, task=args.task, settings=args.settings, k=args.k,
                         judged=args.judge)
    print(f"population report: {page}")
    return 0
