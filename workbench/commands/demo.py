"""`workbench demo --out DIR`: the whole headless pipeline on the simulated rig.

It runs the same sub-commands a user would: acquire the standard protocol on the simulated rig
with a hidden physical effect, fit the Spencer model per level, write the comparison plots,
diagnose the residual, and drive the fitted damper through the ride-comfort simulator.
"""
from __future__ import annotations

import argparse
import contextlib
import io
import json
import shutil
from pathlib import Path

from workbench.commands._checks import check_output
from workbench.errors import UserError

DEFAULT_EFFECT = "coulomb_friction:force_N=60"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="run the headless pipeline (acquire, fit, diagnose, ride) on "
                       "the simulated rig")
    p.add_argument("--out", type=Path, default=Path("demo-output"), help="output folder (replaced)")
    p.add_argument("--effect", default=DEFAULT_EFFECT,
                   help=f"hidden effect the simulated rig injects (default {DEFAULT_EFFECT}; "
                        "'none' for none)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--protocol", type=Path,
                   help="test protocol (TOML) to acquire instead of the standard one")
    p.add_argument("--skip-diagnosis", action="store_true", help="stop after fitting and plotting")
    p.set_defaults(func=run)


def _step(title: str, argv: list[str], capture: Path | None = None) -> None:
    from workbench.cli import main

    print(f"== {title}: workbench {' '.join(argv)}", flush=True)
    out = io.StringIO()
    with contextlib.redirect_stdout(out) if capture else contextlib.nullcontext():
        code = main(argv)
    if capture:
        capture.write_text(out.getvalue())
    if code != 0:
        raise UserError(f"demo step '{title}' failed with exit code {code}")


def run(args: argparse.Namespace) -> int:
    out: Path = args.out
    check_output(out, "--out", "dir")
    if out.exists():
        if not out.is_dir() or (any(out.iterdir()) and not (out / "demo.json").exists()):
            raise UserError(f"{out} exists and is not an earlier demo output; choose another --out")
        shutil.rmtree(out)
    out.mkdir(parents=True)
    session, fit = out / "session", out / "fit.json"
    acquire = ["acquire", "--backend", "sim", "--out", str(session), "--seed", str(args.seed),
               "--operator", "demo", "--damper-id", "sim-rig", "--notes", "workbench demo",
               "--no-progress"]
    if args.effect.lower() != "none":
        acquire += ["--effect", args.effect]
    if args.protocol is not None:
        acquire += ["--protocol", str(args.protocol)]
    _step(f"acquire {'the standard protocol' if args.protocol is None else args.protocol} "
          "(hidden effect)", acquire)
    _step("fit per level", ["fit", str(session), "--per-level", "--out", str(fit), "--json"],
          capture=out / "fit-summary.json")
    _step("comparison plots", ["plot", str(session), "--fit", str(fit), "--out", str(out / "plots")])
    summary = {"session": str(session), "fit": str(fit), "hidden_effect": args.effect}
    if not args.skip_diagnosis:
        _step("diagnose", ["diagnose", str(session), "--fit", str(fit), "--json", "--report",
                           str(out / "diagnosis")], capture=out / "diagnosis.json")
        summary["verdict"] = json.loads((out / "diagnosis.json").read_text()).get("verdict")
    _step("ride comfort with the fitted damper",
          ["simulate", "--damper", str(fit), "--road", "bump:height=0.1,length=1,speed=10",
           "--json", "--out", str(out / "ride")], capture=out / "ride.json")
    (out / "demo.json").write_text(json.dumps(summary, indent=2))
    print(f"demo finished: {out}" + (f" (diagnosis verdict: {summary['verdict']})"
                                      if "verdict" in summary else ""))
    return 0
