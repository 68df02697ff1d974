"""Crash-safe session writing while acquiring, and recovery after a crash.

While acquiring, a session directory looks like

    SESSION/
        metadata.json          written at start, status "acquiring"
        live/chunk-000000.arrows   Arrow IPC *stream* files; one record batch per flush
        live/segments.jsonl    one line per segment start / end
        live/events.jsonl      one line per event (limit breaches, current steps, faults)

Every flush (at least once per second of acquisition, by wall clock and by sample time) writes
a record batch and flushes it to the OS, so a `kill -9` loses at most the last second; an
optional fsync makes it survive a power cut too. A new chunk file starts at each segment and
every `rotate_s` seconds so no file grows without bound. `close()` compacts the chunks into
`samples.parquet` (row group by row group, constant memory), merges segments and events into
`metadata.json` (status "complete") and removes `live/`. `recover_session()` does the same for
a session whose writer died, keeping every complete record batch (a torn last batch is
dropped) and marking the session "recovered".
"""
from __future__ import annotations

import json
import os
import shutil
import time
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from sessions import schema
from sessions.store import (LIVE_DIR, METADATA_FILE, SAMPLES_FILE, Session, SessionError,
                            dump_json, normalise_metadata, open_session, read_metadata, utc_now)

SEGMENTS_LOG = "segments.jsonl"
EVENTS_LOG = "events.jsonl"
CHUNK_GLOB = "chunk-*.arrows"

BASE_COLUMNS = (schema.TIME, schema.DISPLACEMENT, schema.VELOCITY, schema.FORCE, schema.CURRENT,
                schema.COMMAND, schema.SEGMENT)


def _arrow_schema(columns: Iterable[str]) -> pa.Schema:
    return pa.schema([(c, pa.int32() if c == schema.SEGMENT else pa.float64()) for c in columns])


class LiveWriter:
    """Append blocks of samples to a session directory, crash-safely.

    `append(columns)` takes a dict of equal-length arrays (the writer's columns; `velocity_m_s`
    may be absent when the backend does not measure it: it is derived at compaction).
    """

    def __init__(self, path: str | os.PathLike, metadata: Mapping[str, Any], *,
                 has_velocity: bool = True, flush_interval_s: float = 0.5,
                 max_buffer_s: float = 1.0, rotate_s: float = 60.0, fsync: bool = True):
        self.path = Path(path)
        if self.path.exists():
            raise SessionError(f"{self.path} already exists; choose another --out or remove it")
        self.columns = tuple(c for c in BASE_COLUMNS if has_velocity or c != schema.VELOCITY)
        self.schema = _arrow_schema(self.columns)
        self.flush_interval_s = float(flush_interval_s)
        self.rotate_s = float(rotate_s)
        self.fsync = fsync
        self.live = self.path / LIVE_DIR
        self.live.mkdir(parents=True)
        self.metadata = normalise_metadata({**dict(metadata), "status": "acquiring",
                                            "live_columns": list(self.columns)})
        rate = float(self.metadata.get("sample_rate_Hz") or 1000.0)
        self.max_buffer_samples = max(1, int(max_buffer_s * rate))
        dump_json(self.metadata, self.path / METADATA_FILE)
        self._segments = open(self.live / SEGMENTS_LOG, "a", encoding="utf-8")
        self._events = open(self.live / EVENTS_LOG, "a", encoding="utf-8")
        self._buffer: list[dict[str, np.ndarray]] = []
        self._buffered = 0
        self._chunk_index = -1
        self._sink = None
        self._stream = None
        self._chunk_started = 0.0
        self._last_flush = time.monotonic()
        self.samples_written = 0
        self.flushes = 0
        self.closed = False

    # --- logs ---------------------------------------------------------------------------------
    def _log(self, fh, record: Mapping[str, Any]) -> None:
        fh.write(json.dumps(dict(record), default=float, allow_nan=False) + "\n")
        fh.flush()
        if self.fsync:
            os.fsync(fh.fileno())

    def event(self, time_s: float, kind: str, message: str, **extra) -> dict[str, Any]:
        rec = {"time_s": float(time_s), "kind": kind, "message": message, **extra}
        self._log(self._events, rec)
        return rec

    def begin_segment(self, segment: Mapping[str, Any]) -> None:
        self.flush()
        self._rotate()
        self._log(self._segments, {"phase": "start", **dict(segment)})

    def end_segment(self, segment: Mapping[str, Any]) -> None:
        self.flush()
        self._log(self._segments, {"phase": "end", **dict(segment)})

    # --- samples ------------------------------------------------------------------------------
    def append(self, columns: Mapping[str, np.ndarray]) -> None:
        block = {c: np.asarray(columns[c]) for c in self.columns}
        n = len(block[schema.TIME])
        if n == 0:
            return
        self._buffer.append(block)
        self._buffered += n
        if (self._buffered >= self.max_buffer_samples
                or time.monotonic() - self._last_flush >= self.flush_interval_s):
            self.flush()

    def _rotate(self) -> None:
        if self._stream is not None:
            self._stream.close()
            self._sink.close()
        self._chunk_index += 1
        self._sink = pa.OSFile(str(self.live / f"chunk-{self._chunk_index:06d}.arrows"), "wb")
        self._stream = pa.ipc.new_stream(self._sink, self.schema)
        self._chunk_started = time.monotonic()

    def flush(self) -> None:
        """Write buffered samples as one record batch and hand it to the OS (and the disk)."""
        self._last_flush = time.monotonic()
        if not self._buffer:
            return
        if self._stream is None or time.monotonic() - self._chunk_started >= self.rotate_s:
            self._rotate()
        arrays = [pa.array(np.concatenate([b[c] for b in self._buffer]),
                           type=self.schema.field(c).type) for c in self.columns]
        batch = pa.RecordBatch.from_arrays(arrays, schema=self.schema)
        self._stream.write_batch(batch)
        self._sink.flush()
        if self.fsync:
            os.fsync(self._sink.fileno())
        self.samples_written += self._buffered
        self.flushes += 1
        self._buffer.clear()
        self._buffered = 0

    def close(self, updates: Mapping[str, Any] | None = None) -> Session:
        """Flush, compact to Parquet, write the final metadata; returns the session."""
        if self.closed:
            return open_session(self.path)
        self.flush()
        if self._stream is not None:
            self._stream.close()
            self._sink.close()
        self._segments.close()
        self._events.close()
        self.closed = True
        return finalise(self.path, status="complete", updates=updates)

    def abandon(self) -> None:
        """Close the files without compacting (what a crash leaves, minus the torn batch)."""
        try:
            self.flush()
        finally:
            if self._stream is not None:
                self._stream.close()
                self._sink.close()
            self._segments.close()
            self._events.close()
            self.closed = True

    def discard(self) -> None:
        """Close and remove the whole session directory (nothing was recorded worth keeping)."""
        if not self.closed:
            self.abandon()
        shutil.rmtree(self.path, ignore_errors=True)


# --- reading what a writer left ---------------------------------------------------------------

def _read_jsonl(file: Path) -> list[dict[str, Any]]:
    out = []
    if not file.exists():
        return out
    for line in file.read_text(encoding="utf-8").splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:      # the torn last line of a killed writer
            break
    return out


def read_chunk(file: Path) -> tuple[list[pa.RecordBatch], bool]:
    """Complete record batches of one stream file; the flag says the file ended cleanly."""
    batches: list[pa.RecordBatch] = []
    try:
        reader = pa.ipc.open_stream(pa.memory_map(str(file), "r"))
    except (pa.ArrowInvalid, OSError):
        return batches, False
    while True:
        try:
            batches.append(reader.read_next_batch())
        except StopIteration:
            return batches, True
        except (pa.ArrowInvalid, OSError):
            return batches, False


def _chunk_files(path: Path) -> list[Path]:
    return sorted((path / LIVE_DIR).glob(CHUNK_GLOB))


def _segments_from_log(log: list[dict[str, Any]]) -> list[dict[str, Any]]:
    by_id: dict[int, dict[str, Any]] = {}
    for rec in log:
        rec = dict(rec)
        phase = rec.pop("phase", "start")
        seg = by_id.setdefault(int(rec["segment"]), {})
        seg.update(rec)
        seg["complete"] = phase == "end" or seg.get("complete", False)
    return [by_id[k] for k in sorted(by_id)]


def _derive_velocity(time_s: np.ndarray, displacement_m: np.ndarray) -> np.ndarray:
    from fits.signals import derivative

    if len(time_s) < 5:
        return np.gradient(displacement_m, time_s) if len(time_s) > 1 else np.zeros_like(time_s)
    return derivative(time_s, displacement_m)


def _compact(path: Path, out_file: Path) -> tuple[int, dict[int, tuple[float, float, int]]]:
    """Chunks → one Parquet file, batch by batch; returns the row count and, per segment,
    (first time, last time, rows). Velocity is derived per segment when it was not recorded."""
    files = _chunk_files(path)
    writer = None
    total = 0
    last_t = -np.inf
    spans: dict[int, tuple[float, float, int]] = {}
    target = _arrow_schema(schema.REQUIRED_COLUMNS + (schema.COMMAND,))
    pending: list[pa.Table] = []          # only used when velocity must be derived

    def emit(table: pa.Table):
        nonlocal writer, total, last_t
        t = table.column(schema.TIME).to_numpy()
        if len(t) == 0:
            return
        if t[0] <= last_t or np.any(np.diff(t) <= 0):
            raise SessionError(f"{path}: recorded time is not strictly increasing")
        last_t = t[-1]
        for name in table.column_names:
            if name != schema.SEGMENT:
                values = table.column(name).to_numpy()
                if not np.all(np.isfinite(values)):
                    raise SessionError(f"{path}: recorded {name} has a non-finite value")
        seg = table.column(schema.SEGMENT).to_numpy()
        for k in np.unique(seg):
            sel = t[seg == k]
            a, b, n = spans.get(int(k), (sel[0], sel[-1], 0))
            spans[int(k)] = (min(a, sel[0]), max(b, sel[-1]), n + len(sel))
        table = table.select([f.name for f in target]).cast(target)
        if writer is None:
            writer = pq.ParquetWriter(str(out_file), target, compression="zstd")
        writer.write_table(table)
        total += table.num_rows

    def flush_pending():
        if not pending:
            return
        table = pa.concat_tables(pending)
        pending.clear()
        t = table.column(schema.TIME).to_numpy()
        v = _derive_velocity(t, table.column(schema.DISPLACEMENT).to_numpy())
        emit(table.append_column(schema.VELOCITY, pa.array(v)))

    try:
        current_seg = None
        for f in files:
            batches, _ = read_chunk(f)
            for batch in batches:
                table = pa.Table.from_batches([batch])
                if schema.VELOCITY in table.column_names:
                    emit(table)
                    continue
                segs = table.column(schema.SEGMENT).to_numpy()
                # derive velocity over whole segments: gather until the segment changes
                for k in np.unique(segs):
                    part = table.filter(pa.array(segs == k))
                    if current_seg is not None and k != current_seg:
                        flush_pending()
                    current_seg = k
                    pending.append(part)
        flush_pending()
    finally:
        if writer is not None:
            writer.close()
    return total, spans


def finalise(path: str | os.PathLike, *, status: str,
             updates: Mapping[str, Any] | None = None) -> Session:
    """Compact `live/` into samples.parquet and metadata.json (both replaced atomically)."""
    path = Path(path)
    meta = read_metadata(path)
    tmp = path / f".{SAMPLES_FILE}.tmp"
    n, spans = _compact(path, tmp)
    if n < 2:
        tmp.unlink(missing_ok=True)
        raise SessionError(f"{path}: fewer than 2 samples were recorded; nothing to keep")
    seg_log = _segments_from_log(_read_jsonl(path / LIVE_DIR / SEGMENTS_LOG))
    events = meta.get("events", []) + _read_jsonl(path / LIVE_DIR / EVENTS_LOG)
    segments = []
    for seg in seg_log:
        k = int(seg["segment"])
        if k not in spans:
            continue                          # started, but no sample reached the disk
        a, b, rows = spans[k]
        seg.update(start_s=float(a), stop_s=float(b), n_samples=int(rows))
        if seg.get("settle_stop_s") is not None and seg["settle_stop_s"] > b:
            seg["settle_stop_s"] = float(b) + 1.0 / float(meta.get("sample_rate_Hz") or 1e3)
        segments.append(seg)
    meta.update(dict(updates or {}))
    meta.update(status=status, segments=segments, events=events, n_samples=int(n),
                finished_utc=utc_now())
    meta.pop("live_columns", None)
    os.replace(tmp, path / SAMPLES_FILE)
    dump_json(meta, path / METADATA_FILE)
    shutil.rmtree(path / LIVE_DIR, ignore_errors=True)
    # the chunks were checked while compacting (time strictly increasing, values finite), so
    # the table is not loaded here: a long session would cost its whole size in memory
    return open_session(path)


def needs_recovery(path: str | os.PathLike) -> bool:
    return (Path(path) / LIVE_DIR).is_dir()


def recover_session(path: str | os.PathLike) -> Session:
    """Restore a session whose acquisition died: every flushed sample, segment and event."""
    path = Path(path)
    if not (path / METADATA_FILE).exists():
        raise SessionError(f"{path} is not a session (no {METADATA_FILE})")
    if not needs_recovery(path):
        if (path / SAMPLES_FILE).exists():
            raise SessionError(f"{path} is complete; there is nothing to recover")
        raise SessionError(f"{path} has neither samples nor live segments to recover")
    meta = read_metadata(path)
    n_files = len(_chunk_files(path))
    note = {"time_s": None, "kind": "recovered",
            "message": f"recovered from {n_files} live chunk file(s) after an interrupted "
                       f"acquisition (status was {meta.get('status')!r})"}
    session = finalise(path, status="recovered", updates={"recovered_utc": utc_now()})
    last = float(session.samples[schema.TIME].iloc[-1])
    note["time_s"] = last
    session.metadata["events"].append(note)
    dump_json(session.metadata, path / METADATA_FILE)
    return session
