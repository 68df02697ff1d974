"""The sessions a batch runs on: each argument is a session folder or a folder holding
sessions, at any depth (an archive sorted by day, by line, ...).

Only folder names are looked at here (`sessions.store.is_session_dir`): reading each session is
the workers' job, so a broken session is found by its worker and gets its reason in its row.
Hidden folders (a writer's temporary ones) are skipped, and so is a session's inside.
"""
from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

from sessions.store import is_session_dir
from workbench.errors import UserError


def find_sessions(arguments: Iterable[str | os.PathLike]) -> list[Path]:
    """Absolute session paths, sorted, without repeats; UserError for a missing argument or
    one that holds no session."""
    found: dict[str, Path] = {}
    for arg in arguments:
        root = Path(os.path.abspath(Path(arg).expanduser()))
        if not root.exists():
            raise UserError(f"{arg}: no such session or folder")
        if not root.is_dir():
            raise UserError(f"{arg} is a file; give a session folder or a folder of sessions")
        inside = list(_walk(root))
        if not inside:
            raise UserError(f"{arg} holds no session (no folder with metadata.json or "
                            "samples.parquet)")
        found.update((str(p), p) for p in inside)
    return [found[k] for k in sorted(found)]


def _walk(root: Path):
    if is_session_dir(root):
        yield root
        return
    for top, dirs, _files in os.walk(root, followlinks=False):
        keep = []
        for d in sorted(dirs):
            if d.startswith("."):
                continue
            p = Path(top) / d
            if is_session_dir(p):
                yield p
            else:
                keep.append(d)
        dirs[:] = keep
