"""Checks every command makes before it starts working, and the one JSON writer.

- `check_output(path, option, kind)`: an output path (`--out`, `--report`) is refused, before
  any computing, when it lies in a session folder (those files belong to the session writer and
  `recover`), when it is the wrong kind of thing (a folder for a file), or when nothing can be
  written there. The test is a real write (a probe file), so read-only mounts are caught even
  for root, for whom permission bits say nothing.
- `check_finite(option=value, ...)`: argparse's float() accepts "nan" and "inf".
- `json_text(obj)`: JSON without NaN/inf. A non-finite number becomes null (JSON's "no value")
  and one warning line on stderr names where: a fit's undefined standard error or an R² over a
  constant force is a missing value, not a reason to throw away minutes of results, and the
  inputs that would make a whole result non-finite are refused before the work starts.
"""
from __future__ import annotations

import json
import math
import os
import sys
import tempfile
from pathlib import Path

from workbench.errors import UserError


def check_output(path, option: str, kind: str = "file") -> Path:
    """`path` as an absolute Path if the command may write there (`kind`: "file", "dir" or
    "session", a folder that must not exist yet); UserError otherwise."""
    from sessions.store import session_folder_of

    if path is None or not str(path).strip():
        raise UserError(f"{option}: an empty path")
    target = Path(os.path.abspath(Path(path).expanduser()))
    owner = session_folder_of(target)
    if owner is not None:
        where = "is the session folder" if owner == Path(os.path.realpath(target)) else \
            "is inside the session folder"
        raise UserError(f"{option} {path} {where} {owner}; a session's files are written only "
                        "by its recorder and `sessions recover`: choose a path outside it")
    if target.exists():
        if kind == "file" and target.is_dir():
            raise UserError(f"{option} {path} is a folder; give a file name")
        if kind == "dir" and not target.is_dir():
            raise UserError(f"{option} {path} exists and is not a folder")
        if kind == "session":
            raise UserError(f"{option} {path} already exists; choose another --out or remove it")
    base = target if kind == "dir" and target.is_dir() else target.parent
    while not base.exists() and base != base.parent:
        base = base.parent
    if not base.is_dir():
        raise UserError(f"{option} {path}: {base} is a file, not a folder")
    try:
        fd, probe = tempfile.mkstemp(prefix=".workbench-write-test-", dir=base)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise UserError(f"{option} {path}: cannot write in {base} "
                        f"({exc.strerror or exc})") from None
    return target


def check_finite(**values) -> None:
    """UserError for the first option whose value is NaN or infinite (None: not given)."""
    for name, value in values.items():
        if value is not None and not math.isfinite(float(value)):
            raise UserError(f"--{name.replace('_', '-')} {value}: not a finite number")


def warn(command: str, message: str) -> None:
    print(f"workbench {command}: warning: {' '.join(str(message).split())}", file=sys.stderr)


def _finite(obj, where: str, replaced: list[str]):
    if isinstance(obj, dict):
        return {str(k): _finite(v, f"{where}.{k}" if where else str(k), replaced)
                for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v, f"{where}[{k}]", replaced) for k, v in enumerate(obj)]
    if hasattr(obj, "tolist") and not isinstance(obj, (str, bytes)):     # numpy values
        return _finite(obj.tolist(), where, replaced)
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, float) and not math.isfinite(obj):
        replaced.append(where or "the value")
        return None
    if obj is None or isinstance(obj, (str, int, float, bool)):
        return obj
    return str(obj)


def json_text(obj, command: str, *, indent: int | None = None) -> str:
    """`obj` as strict JSON (non-finite numbers as null, with one warning line naming them)."""
    replaced: list[str] = []
    text = json.dumps(_finite(obj, "", replaced), indent=indent, allow_nan=False)
    if replaced:
        more = f" and {len(replaced) - 3} more" if len(replaced) > 3 else ""
        warn(command, f"{len(replaced)} value(s) not finite, written as null: "
                      f"{', '.join(replaced[:3])}{more}")
    return text


def print_json(obj, command: str, *, indent: int | None = None) -> None:
    print(json_text(obj, command, indent=indent))
