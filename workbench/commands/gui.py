"""`workbench gui`: the workbench window (Rig, Sessions, Fit, Diagnose, Simulator tabs)."""
from __future__ import annotations

from pathlib import Path

from workbench.errors import UserError


def register(subparsers) -> None:
    p = subparsers.add_parser("gui", help="open the workbench window", description=__doc__)
    p.add_argument("--session", default=None, metavar="DIR", help="open this session at start")
    p.add_argument("--backend", choices=("sim", "nidaqmx", "replay"), default="sim",
                   help="rig backend selected on the Rig tab (default: the simulated rig)")
    p.add_argument("--screenshot-dir", default=None, metavar="DIR",
                   help="grab every tab into DIR/<tab>.png after start-up and quit")
    p.set_defaults(func=run)


def run(args) -> int:
    if args.session and not (Path(args.session) / "metadata.json").exists():
        raise UserError(f"{args.session} is not a session (no metadata.json)")
    try:
        from workbench.gui.app import main
    except ImportError as exc:
        raise UserError(f"the GUI cannot start: {exc} (is the Qt platform library installed? "
                        f"see `make debs`)") from None
    return main(session=args.session, backend=args.backend, screenshot_dir=args.screenshot_dir)
