"""The results store of a batch: nothing finished is lost, and a rerun skips what is done.

    RESULTS.parquet           every row, consolidated (written at the end and on interrupt)
    RESULTS.parquet.parts/    one small file per finished row, written as it arrives
    RESULTS.parquet.lock      while a batch writes here (its pid and host)

`append(row)` writes the row to its own part (temporary name, fsync, rename, fsync of the
folder): once it returns, a Ctrl-C, a `kill -9` or a power cut keeps the row. Rows that finish
together go into one part (`append_rows`), so one fsync serves them all when rows arrive faster
than an fsync takes. A part is a JSON list of flat row objects (`*.rows.json`, a non-finite
number as null); not Parquet, because a one-row Parquet file took 8 ms to read here against
well under 1 ms for JSON, and a resume reads every part.

`consolidate()` merges the consolidated file and the parts into a new RESULTS.parquet
(temporary file, fsync, rename), then removes the parts it merged. Readers (`load_results`) read
both, so a batch killed before consolidating still shows every finished row.

A row's key is (session path, settings hash): the newest row of a key wins, so rerunning a
failed session replaces its old row and nothing is duplicated.
"""
from __future__ import annotations

import json
import math
import os
import socket
import time
import uuid
from collections.abc import Iterable
from pathlib import Path

import pandas as pd

from workbench.batch import columns as col
from workbench.errors import UserError

KEY = ("session_path", "settings_hash")
#: a part is a JSON list of row objects: one finished row, or the rows that finished together
PART_SUFFIX = ".rows.json"


class ResultsError(UserError):
    """A results file or folder that cannot be used; one sentence."""


def parts_dir_of(out: str | os.PathLike) -> Path:
    out = Path(out)
    return out.with_name(out.name + ".parts")


def lock_file_of(out: str | os.PathLike) -> Path:
    out = Path(out)
    return out.with_name(out.name + ".lock")


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _write_durably(table, target: Path) -> None:
    """A pyarrow Table to `target` (temporary file, fsync, rename, fsync of the folder)."""
    import pyarrow.parquet as pq

    tmp = target.with_name(f".{target.name}.{uuid.uuid4().hex[:6]}.tmp")
    try:
        with open(tmp, "wb") as fh:
            pq.write_table(table, fh, compression="zstd")
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_dir(target.parent)


def _read_table(file: Path):
    import pyarrow.parquet as pq

    try:
        return pq.read_table(file)
    except Exception as exc:   # noqa: BLE001 - any unreadable file is one sentence
        raise ResultsError(f"{file} is not a readable Parquet file "
                           f"({' '.join(str(exc).split())[:200]})") from None


def _read_frame(file: Path) -> pd.DataFrame:
    return _read_table(file).to_pandas()


def _plain(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if hasattr(value, "item") and not isinstance(value, (str, bytes)):     # numpy scalars
        return _plain(value.item())
    return value


def _write_rows_durably(rows: list[dict], target: Path) -> None:
    text = json.dumps([{str(k): _plain(v) for k, v in r.items()} for r in rows],
                      allow_nan=False, ensure_ascii=False, default=str)
    tmp = target.with_name(f".{target.name}.{uuid.uuid4().hex[:6]}.tmp")
    try:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_dir(target.parent)


def _read_rows(files: Iterable[Path]) -> list[dict]:
    rows: list[dict] = []
    for f in files:
        try:
            data = json.loads(f.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise ResultsError(f"{f} is not a readable rows file ({exc})") from None
        if not isinstance(data, list) or not all(isinstance(r, dict) for r in data):
            raise ResultsError(f"{f} is not a rows file (a JSON list of objects)")
        rows.extend(data)
    return rows


def tidy(df: pd.DataFrame) -> pd.DataFrame:
    """Readable column order (ids, metrics, parameters by name and current, JSON last) and
    numeric columns as numbers (rows that lack a column bring None into it)."""
    df = df.copy()
    for c in df.columns:
        if c in col.TEXT_COLUMNS:
            df[c] = df[c].astype(object).where(df[c].notna(), None)
            continue
        if df[c].dtype == object:
            try:
                df[c] = pd.to_numeric(df[c])
            except (ValueError, TypeError):
                pass
    first = [c for c in col.ID_COLUMNS if c in df.columns]
    json_cols = [c for c in ("settings_json", "fit_json", "result_json") if c in df.columns]
    params = sorted((c for c in df.columns if col.parse_param_column(c)),
                    key=lambda c: (col.LEVEL_PARAM_NAMES.index(col.parse_param_column(c)[0]),
                                   col.parse_param_column(c)[2]))
    rest = [c for c in df.columns if c not in set(first) | set(json_cols) | set(params)]
    return df[first + rest + params + json_cols].reset_index(drop=True)


def merge_rows(frame: pd.DataFrame | None, rows: list[dict] = ()) -> pd.DataFrame:
    """One table from a consolidated table and later rows (oldest first), the newest row of
    each key kept."""
    frames = [f for f in (frame, pd.DataFrame.from_records(list(rows)) if rows else None)
              if f is not None and len(f)]
    if not frames:
        return pd.DataFrame({c: pd.Series(dtype=object) for c in col.ID_COLUMNS})
    df = frames[0] if len(frames) == 1 else pd.concat(frames, ignore_index=True, sort=False)
    missing = [k for k in KEY if k not in df.columns]
    if missing:
        raise ResultsError(f"not a batch results table (no {', '.join(missing)} column)")
    df = df.drop_duplicates(subset=list(KEY), keep="last")
    df = df.sort_values(["task", "session_path"], kind="stable") if "task" in df.columns else df
    return tidy(df)


def _part_files(out: Path) -> list[Path]:
    folder = parts_dir_of(out)
    return sorted(folder.glob(f"*{PART_SUFFIX}")) if folder.is_dir() else []


def load_results(out: str | os.PathLike) -> pd.DataFrame:
    """Every row of a batch's results: RESULTS.parquet plus any parts not yet consolidated."""
    out = Path(out)
    parts = _part_files(out)
    if not out.exists() and not parts:
        raise ResultsError(f"{out}: no such results file (nor its .parts folder)")
    try:
        return merge_rows(_read_frame(out) if out.exists() else None, _read_rows(parts))
    except ResultsError as exc:
        raise ResultsError(f"{out}: {exc}") from None


class ResultsStore:
    """Rows of one batch output, appended durably as they arrive; use as a context manager
    (it holds the lock file while the batch writes)."""

    def __init__(self, out: str | os.PathLike):
        self.out = Path(os.path.abspath(Path(out).expanduser()))
        self.parts = parts_dir_of(self.out)
        self.lock = lock_file_of(self.out)
        self._locked = False
        self._seq = 0

    # -- the lock ------------------------------------------------------------------------------
    def __enter__(self) -> ResultsStore:
        self.acquire()
        return self

    def __exit__(self, *exc) -> None:
        self.release()

    def acquire(self) -> None:
        self.out.parent.mkdir(parents=True, exist_ok=True)
        me = {"pid": os.getpid(), "host": socket.gethostname()}
        for _ in range(2):
            try:
                fd = os.open(self.lock, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
            except FileExistsError:
                holder = _lock_holder(self.lock)
                if holder is not None:
                    raise ResultsError(f"{self.out} is being written by another batch "
                                       f"({holder}); wait for it or choose another --out") from None
                self.lock.unlink(missing_ok=True)      # left by a batch that died
                continue
            with os.fdopen(fd, "w") as fh:
                json.dump(me, fh)
            self._locked = True
            return
        raise ResultsError(f"cannot take the lock {self.lock}")

    def release(self) -> None:
        if self._locked:
            self.lock.unlink(missing_ok=True)
            self._locked = False

    # -- rows ----------------------------------------------------------------------------------
    def rows(self) -> pd.DataFrame:
        if not self.out.exists() and not _part_files(self.out):
            return merge_rows(None)
        return load_results(self.out)

    def done_keys(self, *, retry_failed: bool = False) -> set[tuple[str, str]]:
        """(session path, settings hash) of the rows already done (failed ones too, unless
        `retry_failed`)."""
        df = self.rows()
        if not len(df):
            return set()
        if retry_failed:
            df = df[df["status"] == "ok"]
        return set(zip(df["session_path"].astype(str), df["settings_hash"].astype(str)))

    def append(self, row: dict) -> Path:
        """Write one finished row to its own file; durable when this returns."""
        return self.append_rows([row])

    def append_rows(self, rows: list[dict]) -> Path:
        """Write rows that finished together to one file (one fsync for all); durable when
        this returns."""
        self.parts.mkdir(parents=True, exist_ok=True)
        self._seq += 1
        name = f"{time.time_ns()}-{os.getpid()}-{self._seq:06d}-{uuid.uuid4().hex[:6]}{PART_SUFFIX}"
        target = self.parts / name
        _write_rows_durably(list(rows), target)
        return target

    def consolidate(self) -> pd.DataFrame:
        """Merge the consolidated file and every part into RESULTS.parquet; remove the parts
        merged. Returns the table written."""
        import pyarrow as pa

        parts = _part_files(self.out)
        df = merge_rows(_read_frame(self.out) if self.out.exists() else None, _read_rows(parts))
        if not parts and self.out.exists():
            return df
        _write_durably(pa.Table.from_pandas(df, preserve_index=False), self.out)
        for p in parts:
            p.unlink(missing_ok=True)
        try:
            self.parts.rmdir()
        except OSError:
            pass
        return df


def _lock_holder(lock: Path) -> str | None:
    """Who holds the lock, or None when it was left by a process that no longer runs here."""
    try:
        data = json.loads(lock.read_text(encoding="utf-8") or "{}")
    except (OSError, ValueError):
        return None             # half-written by a batch that died as it started
    pid, host = data.get("pid"), data.get("host")
    if host != socket.gethostname():
        return f"pid {pid} on {host}"
    try:
        os.kill(int(pid), 0)
    except (ProcessLookupError, ValueError, TypeError):
        return None
    except PermissionError:
        pass
    return f"pid {pid}"
