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
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sessions import schema
from sessions.textfiles import read_json
from sessions.version import __version__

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


# --- what a session folder is, and what may be written near one ---------------------------------

def is_session_dir(path: str | os.PathLike) -> bool:
    """True for a folder holding a session's files (metadata, samples, or a writer's live/)."""
    p = Path(path)
    if (p / METADATA_FILE).is_file() or (p / SAMPLES_FILE).is_file():
        return True
    live = p / LIVE_DIR
    return live.is_dir() and (any(live.glob("chunk-*.arrows")) or (live / "segments.jsonl").is_file())


def session_folder_of(path: str | os.PathLike) -> Path | None:
    """The session folder that is `path` or contains it (symbolic links resolved), else None."""
    p = Path(os.path.realpath(Path(path).expanduser()))
    for d in (p, *p.parents):
        if d.is_dir() and is_session_dir(d):
            return d
    return None


def refuse_inside_session(path: str | os.PathLike, what: str = "a new session") -> None:
    """SessionError when `path` lies inside another session's folder (its files belong to the
    session writer and `recover` alone)."""
    parent = Path(os.path.realpath(Path(path).expanduser())).parent
    owner = session_folder_of(parent)
    if owner is not None:
        raise SessionError(f"{path} is inside the session folder {owner}; {what} must not be "
                           "written into another session")


def software_version() -> str:
    return __version__


def new_session_id() -> str:
    """Sortable and unique: UTC time stamp plus 6 random hex digits."""
    now = _dt.datetime.now(_dt.UTC).strftime("%Y%m%dT%H%M%SZ")
    return f"{now}-{uuid.uuid4().hex[:6]}"


def utc_now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


# --- metadata checks: every way a metadata.json can be wrong is one sentence --------------------

_TEXT_KEYS = ("session_id", "created_utc", "status", "source", "operator", "damper_id", "notes",
              "software_version", "finished_utc", "recovered_utc")
_OBJECT_KEYS = ("channels", "result")
#: segment fields that are numbers (or null) wherever a segment has them
_SEGMENT_NUMBERS = ("current_A", "frequency_Hz", "amplitude_m", "record_s", "settle_s", "start_s",
                    "stop_s", "settle_start_s", "settle_stop_s", "record_start_s",
                    "sample_interval_s", "time_offset_s")
_SEGMENT_COUNTS = ("segment", "n_samples")


def _shown(value) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _kind(value) -> str:
    return {dict: "an object", list: "a list", str: "text", bool: "true/false",
            type(None): "null"}.get(type(value), "a number")


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _first_non_finite(obj, where: str) -> str | None:
    """Path of the first NaN/inf anywhere in a parsed JSON value (Python's json reads them)."""
    if isinstance(obj, float) and not np.isfinite(obj):
        return where or "a value"
    if isinstance(obj, dict):
        for k, v in obj.items():
            found = _first_non_finite(v, f"{where}.{k}" if where else str(k))
            if found:
                return found
    elif isinstance(obj, list):
        for k, v in enumerate(obj):
            found = _first_non_finite(v, f"{where}[{k}]")
            if found:
                return found
    return None


def check_metadata(data: Any, source: str = "metadata") -> dict[str, Any]:
    """`data` if it is a well-formed metadata object, else SessionError naming the field."""
    def bad(where: str, want: str, value) -> SessionError:
        return SessionError(f"{source}: {where} must be {want}, not {_kind(value)} "
                            f"({_shown(value)})")

    if not isinstance(data, dict):
        raise bad("the whole file", "a JSON object", data)
    nan = _first_non_finite(data, "")
    if nan:
        raise SessionError(f"{source}: {nan} is not a finite number")
    for key in _TEXT_KEYS:
        if data.get(key) is not None and not isinstance(data[key], str):
            raise bad(f"'{key}'", "text", data[key])
    for key in _OBJECT_KEYS:
        if data.get(key) is not None and not isinstance(data[key], dict):
            raise bad(f"'{key}'", "an object", data[key])
    rate = data.get("sample_rate_Hz")
    if rate is not None and not (_is_number(rate) and rate > 0):
        raise bad("'sample_rate_Hz'", "a positive number", rate)
    n = data.get("n_samples")
    if n is not None and not (isinstance(n, int) and not isinstance(n, bool) and n >= 0):
        raise bad("'n_samples'", "a whole number ≥ 0", n)
    for key in ("segments", "events"):
        items = data.get(key)
        if items is None:
            continue
        if not isinstance(items, list):
            raise bad(f"'{key}'", "a list", items)
        for k, item in enumerate(items):
            if not isinstance(item, dict):
                raise bad(f"{key}[{k}]", "an object", item)
    for k, seg in enumerate(data.get("segments") or []):
        for name in _SEGMENT_NUMBERS:
            if seg.get(name) is not None and not _is_number(seg[name]):
                raise bad(f"segments[{k}].{name}", "a number", seg[name])
        for name in _SEGMENT_COUNTS:
            v = seg.get(name)
            if v is not None and not (isinstance(v, int) and not isinstance(v, bool) and v >= 0):
                raise bad(f"segments[{k}].{name}", "a whole number ≥ 0", v)
        transients = seg.get("transients")
        if transients is not None and not isinstance(transients, list):
            raise bad(f"segments[{k}].transients", "a list", transients)
        for j, tr in enumerate(transients or []):
            if not isinstance(tr, dict):
                raise bad(f"segments[{k}].transients[{j}]", "an object", tr)
            for name in ("start_s", "stop_s"):
                if not _is_number(tr.get(name)):
                    raise bad(f"segments[{k}].transients[{j}].{name}", "a number", tr.get(name))
    for k, ev in enumerate(data.get("events") or []):
        if ev.get("time_s") is not None and not _is_number(ev["time_s"]):
            raise bad(f"events[{k}].time_s", "a number", ev["time_s"])
        for name in ("kind", "message"):
            if ev.get(name) is not None and not isinstance(ev[name], str):
                raise bad(f"events[{k}].{name}", "text", ev[name])
    return data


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
                raise SessionError(f"{file} is not a readable Parquet file "
                                   f"({_one_line(exc)})") from None
            if len(table) < 2:
                held = "no samples" if len(table) == 0 else "only 1 sample"
                raise SessionError(f"{self.path} holds {held} (the acquisition stopped before "
                                   "its samples reached the disk); nothing to use")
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


def fit_mask(samples: pd.DataFrame, metadata: Mapping[str, Any],
             scored_transient=None) -> np.ndarray:
    """True for rows meant for fitting and scoring, for any (samples, metadata) pair: every row
    outside `unscored_intervals(metadata, scored_transient)`."""
    return ~interval_mask(samples[schema.TIME].to_numpy(),
                          unscored_intervals(metadata, scored_transient))


def unscored_intervals(metadata: Mapping[str, Any] | None,
                       scored_transient=None) -> list[tuple[float, float]]:
    """The [start, stop) time intervals that fits, evaluation and diagnosis simulate but never
    score. The one rule for every consumer:

    - an acquired step's settle time (`settle_start_s`..`settle_stop_s`: the new current and
      amplitude taking hold);
    - a segment's flagged `transients` (the run-in from rest and the stop of an imported
      record), unless the metadata says `score_transients` (see `with_transients_scored`) or
      `scored_transient(transient)` is true for it (the diagnosis scores the transients after
      a current step inside one recording, where a lag shows).
    """
    metadata = metadata or {}
    keep_transients = bool(metadata.get("score_transients"))
    out = []
    for seg in metadata.get("segments") or []:
        out.append((seg.get("settle_start_s"), seg.get("settle_stop_s")))
        if not keep_transients:
            out.extend((tr.get("start_s"), tr.get("stop_s")) for tr in seg.get("transients") or []
                       if scored_transient is None or not scored_transient(tr))
    return out


def with_transients_scored(metadata: Mapping[str, Any], scored: bool = True) -> dict[str, Any]:
    """A copy of `metadata` whose flagged transients are scored like any other rows (the
    `--include-transients` option); the flags themselves stay."""
    return {**metadata, "score_transients": bool(scored)}


def interval_mask(t: np.ndarray, intervals) -> np.ndarray:
    """True where a <= t < b for some (a, b) in `intervals` (pairs with a None or b <= a are
    skipped). Sorted t (every validated table): one binary search per interval."""
    t = np.asarray(t, dtype=float)
    mask = np.zeros(len(t), dtype=bool)
    pairs = [(a, b) for a, b in intervals if a is not None and b is not None and b > a]
    if not pairs:
        return mask
    if t.size > 1 and np.all(t[1:] >= t[:-1]):
        lo = np.searchsorted(t, [a for a, _ in pairs], side="left")
        hi = np.searchsorted(t, [b for _, b in pairs], side="left")
        edges = np.zeros(len(t) + 1, dtype=np.int64)
        np.add.at(edges, lo, 1)
        np.add.at(edges, hi, -1)
        return np.cumsum(edges[:-1]) > 0
    for a, b in pairs:
        mask |= (t >= a) & (t < b)
    return mask


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def read_metadata(path: Path) -> dict[str, Any]:
    file = Path(path) / METADATA_FILE
    if not file.exists():
        raise SessionError(f"{path} is not a session (no {METADATA_FILE})")
    return normalise_metadata(check_metadata(read_json(file, "session metadata", SessionError),
                                             str(file)))


def open_session(path: str | os.PathLike) -> Session:
    """Open a session directory (samples load lazily, validated against the schema)."""
    path = Path(path)
    if not path.is_dir():
        raise SessionError(f"session {path} does not exist")
    return Session(path=path, metadata=read_metadata(path))


#: rows per Parquet row group: the writer converts one row group at a time (bounded memory
#: however long the record), and readers can take a long file a row group at a time.
ROW_GROUP_ROWS = 1_000_000


def write_samples_parquet(samples: pd.DataFrame, file: Path) -> None:
    """The sample table as Parquet (zstd), in row groups of `ROW_GROUP_ROWS` rows; the file
    reads back with plain `pandas.read_parquet` as the same table (dtypes, a fresh index)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    rows = max(1, int(ROW_GROUP_ROWS))
    schema = pa.Schema.from_pandas(samples.iloc[:0], preserve_index=False)
    with pq.ParquetWriter(file, schema, compression="zstd") as writer:
        for a in range(0, len(samples), rows):
            part = pa.Table.from_pandas(samples.iloc[a:a + rows], schema=schema,
                                        preserve_index=False)
            writer.write_table(part, row_group_size=rows)
            del part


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
    refuse_inside_session(path)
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


@dataclass
class UnreadableSession:
    """A folder that looks like a session but cannot be opened; `reason` is one sentence."""

    path: Path
    reason: str


def scan_sessions(root: str | os.PathLike) -> list[Session | UnreadableSession]:
    """Every session folder directly inside `root` (and `root` itself if it is one): readable
    ones oldest first, then the unreadable ones by name. One bad folder hides no other."""
    root = Path(root)
    found: list[Session] = []
    bad: list[UnreadableSession] = []
    try:
        inside = sorted(p for p in root.iterdir() if p.is_dir()) if root.is_dir() else []
    except OSError as exc:
        raise SessionError(f"cannot list {root}: {exc.strerror or exc}") from None
    for p in [root] + inside:
        if (p.name.startswith(".") and p != root) or not is_session_dir(p):
            continue
        try:
            found.append(open_session(p))
        except SessionError as exc:
            bad.append(UnreadableSession(p, str(exc)))
        except OSError as exc:
            bad.append(UnreadableSession(p, f"cannot read {p}: {exc.strerror or exc}"))
    found.sort(key=lambda s: str(s.metadata.get("created_utc") or ""))
    return [*found, *bad]


def list_sessions(root: str | os.PathLike) -> list[Session]:
    """Readable sessions directly inside `root` (and `root` itself if it is one), oldest first."""
    return [s for s in scan_sessions(root) if isinstance(s, Session)]
