"""A session on disk: a directory holding `samples.parquet` and `metadata.json`.

    SESSION/
        metadata.json      what, who, how: protocol, channels + calibration, segments, events
        samples.parquet    the sample table of `sessions/schema.py`
        live/              only while acquiring (or after a crash): see `sessions/live.py`

Both files are readable with plain pandas/pyarrow and `json`. Writes are atomic: a session is
built in a hidden sibling directory and renamed into place, so a reader never sees half of one.
"""
from __future__ import annotations

import datetime as _dt
import json
import os
import shutil
import tempfile
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import pandas as pd

from sessions import schema
from sessions.textfiles import read_json

SAMPLES_FILE = "samples.parquet"
METADATA_FILE = "metadata.json"
LIVE_DIR = "live"

#: Keys every metadata dict has after `normalise_metadata` (missing ones get these defaults).
METADATA_DEFAULTS: dict[str, Any] = {
    "session_id": None, "created_utc": None, "status": "complete", "source": "",
    "protocol": None, "channels": {}, "operator": "", "damper_id": "", "notes": "",
    "software_version": None, "sample_rate_Hz": None, "segments": [], "events": [],
}


class SessionError(ValueError):
    """A directory that is not a readable session; the message is one sentence for the user."""


def software_version() -> str:
    try:
        from fits._version import __version__
        return __version__
    except Exception:  # the store must stay usable without the application layer
        return "unknown"


def new_session_id() -> str:
    """Sortable and unique: UTC time stamp plus 6 random hex digits."""
    now = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    return f"{now}-{uuid.uuid4().hex[:6]}"


def utc_now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def normalise_metadata(metadata: Mapping[str, Any] | None) -> dict[str, Any]:
    """Fill defaults (id, time stamp, version) without dropping unknown keys."""
    meta = {k: (v.copy() if isinstance(v, (list, dict)) else v) for k, v in METADATA_DEFAULTS.items()}
    meta.update(dict(metadata or {}))
    meta["session_id"] = meta["session_id"] or new_session_id()
    meta["created_utc"] = meta["created_utc"] or utc_now()
    meta["software_version"] = meta["software_version"] or software_version()
    meta["segments"] = [dict(s) for s in meta["segments"] or []]
    meta["events"] = [dict(e) for e in meta["events"] or []]
    return meta


def _json_default(obj):
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, (_dt.datetime, _dt.date)):
        return obj.isoformat()
    raise TypeError(f"metadata value of type {type(obj).__name__} is not JSON-serialisable")


def dump_json(obj, path: Path) -> None:
    """Write JSON atomically (temp file + rename) so a crash never leaves half a file."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w", encoding="utf-8") as fh:
        json.dump(obj, fh, indent=2, default=_json_default, allow_nan=False)
        fh.write("\n")
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


@dataclass
class Session:
    """One session directory. `samples` is loaded (and validated) on first use."""

    path: Path
    metadata: dict[str, Any]
    _samples: pd.DataFrame | None = field(default=None, repr=False)

    @property
    def session_id(self) -> str:
        return self.metadata["session_id"]

    @property
    def samples(self) -> pd.DataFrame:
        if self._samples is None:
            file = self.path / SAMPLES_FILE
            if not file.exists():
                raise SessionError(f"{self.path} has no {SAMPLES_FILE}; if acquisition was "
                                   f"interrupted, run `workbench sessions recover {self.path}`")
            try:
                table = pd.read_parquet(file)
            except Exception as exc:
                raise SessionError(f"{file} is not a readable Parquet file ({exc})") from None
            try:
                self._samples = schema.validate_samples(table)
            except schema.SampleTableError as exc:
                raise SessionError(f"{file}: {exc}") from None
        return self._samples

    @property
    def segments(self) -> list[dict[str, Any]]:
        return self.metadata.get("segments", [])

    @property
    def events(self) -> list[dict[str, Any]]:
        return self.metadata.get("events", [])

    def fit_mask(self) -> np.ndarray:
        """True for samples meant for fitting: everything except the settle intervals
        (see `fit_mask`)."""
        return fit_mask(self.samples, self.metadata)

    def segment_samples(self, segment: int, *, include_settle: bool = False) -> pd.DataFrame:
        """The rows of one segment, without its settle interval unless asked."""
        s = self.samples
        rows = (s[schema.SEGMENT] == segment).to_numpy()
        if not include_settle:
            rows = rows & self.fit_mask()
        return s.loc[rows]

    def fit_samples(self) -> pd.DataFrame:
        """All rows except settle intervals (what the fitters should use)."""
        return self.samples.loc[self.fit_mask()]


def fit_mask(samples: pd.DataFrame, metadata: Mapping[str, Any]) -> np.ndarray:
    """True for rows meant for fitting, for any (samples, metadata) pair.

    Acquired segments record their settle time (current/amplitude transients) but flag it in
    the segment metadata as `settle_start_s`..`settle_stop_s` (end exclusive); those rows are
    False. Imported files have no settle interval.
    """
    t = samples[schema.TIME].to_numpy()
    mask = np.ones(len(t), dtype=bool)
    for seg in metadata.get("segments") or []:
        a, b = seg.get("settle_start_s"), seg.get("settle_stop_s")
        if a is not None and b is not None and b > a:
            mask &= ~((t >= a) & (t < b))
    return mask


def read_metadata(path: Path) -> dict[str, Any]:
    file = Path(path) / METADATA_FILE
    if not file.exists():
        raise SessionError(f"{path} is not a session (no {METADATA_FILE})")
    return normalise_metadata(read_json(file, "session metadata", SessionError))


def open_session(path: str | os.PathLike) -> Session:
    """Open a session directory (samples load lazily, validated against the schema)."""
    path = Path(path)
    if not path.is_dir():
        raise SessionError(f"session {path} does not exist")
    return Session(path=path, metadata=read_metadata(path))


def write_samples_parquet(samples: pd.DataFrame, file: Path) -> None:
    samples.to_parquet(file, index=False, engine="pyarrow", compression="zstd")


def write_session(path: str | os.PathLike, samples: pd.DataFrame, metadata: Mapping[str, Any],
                  *, overwrite: bool = False) -> Session:
    """Validate and write a whole session atomically; returns it opened.

    The directory is built beside `path` and renamed into place at the end, so a failure
    leaves nothing behind. An existing session is replaced only with `overwrite=True`.
    """
    path = Path(path)
    try:
        table = schema.validate_samples(samples).reset_index(drop=True)
    except schema.SampleTableError as exc:
        raise SessionError(f"{path}: {exc}") from None
    meta = normalise_metadata(metadata)
    if meta.get("sample_rate_Hz") is None:
        dt = np.diff(table[schema.TIME].to_numpy())
        meta["sample_rate_Hz"] = float(1.0 / np.median(dt))
    meta["n_samples"] = int(len(table))
    if path.exists() and not overwrite:
        raise SessionError(f"{path} already exists; choose another --out or remove it")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent))
    try:
        write_samples_parquet(table, tmp / SAMPLES_FILE)
        dump_json(meta, tmp / METADATA_FILE)
        install_directory(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return Session(path=path, metadata=meta, _samples=table)


def install_directory(tmp: Path, path: Path) -> None:
    """Rename a finished directory into place, replacing an existing one last."""
    if path.exists():
        trash = path.with_name(f".{path.name}.old-{uuid.uuid4().hex[:6]}")
        os.replace(path, trash)
        os.replace(tmp, path)
        shutil.rmtree(trash, ignore_errors=True)
    else:
        os.replace(tmp, path)


def list_sessions(root: str | os.PathLike) -> list[Session]:
    """Sessions directly inside `root` (and `root` itself if it is one), oldest first."""
    root = Path(root)
    found = []
    candidates = [root] + (sorted(p for p in root.iterdir() if p.is_dir()) if root.is_dir() else [])
    for p in candidates:
        if (p / METADATA_FILE).exists() and not p.name.startswith("."):
            try:
                found.append(open_session(p))
            except SessionError:
                continue
    return sorted(found, key=lambda s: s.metadata.get("created_utc") or "")
