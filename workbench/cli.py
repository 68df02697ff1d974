"""`workbench` command line: one sub-command per job, each in `workbench/commands/<name>.py`.

A command module defines `register(subparsers)`, which adds its parser and sets
`func=run(args) -> int`. Modules are discovered, so adding a command touches no other file.
User errors are raised as `UserError` and become one line on stderr and exit code 2.
"""
from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import sys

from workbench import __version__
from workbench.errors import UserError


def build_parser() -> argparse.ArgumentParser:
    import workbench.commands as commands

    parser = argparse.ArgumentParser(prog="workbench", description="MR damper workbench")
    parser.add_argument("--version", action="version", version=f"workbench {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        if not info.name.startswith("_"):
            importlib.import_module(f"workbench.commands.{info.name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except UserError as exc:
        print(f"workbench {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"workbench {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # output piped into `head` and the like: not an error
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except OSError as exc:      # a path the command cannot read or write (the last safety net)
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"workbench {args.command}: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
