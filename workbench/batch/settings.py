"""The settings of a batch task and their hash: the key under which a session's row is done.

    settings_hash("fit", {"mode": "per_level", ...}) -> 64 hex digits

The hash is the SHA-256 of the canonical JSON (sorted keys, no spaces, UTF-8) of the task's name,
its normalised settings and the software version (`sessions.version.__version__`): the same
request on the same software gives the same hash, and a new version reruns everything.
"""
from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from typing import Any

from sessions.version import __version__


def canonical_json(obj: Any) -> str:
    """One text per value: sorted keys, no spaces, no NaN (a non-finite number is refused)."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=False,
                      allow_nan=False)


def settings_document(task: str, settings: Mapping[str, Any], version: str = __version__) -> dict:
    return {"task": task, "settings": dict(settings), "software_version": version}


def settings_hash(task: str, settings: Mapping[str, Any], version: str = __version__) -> str:
    text = canonical_json(settings_document(task, settings, version))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()
