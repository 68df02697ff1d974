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

Recovery never loses what is on disk: a chunk with bytes it cannot read is resynchronised at the
next readable record batch (so one damaged stretch does not drop the rest of a segment) and is
copied, untouched, to `damaged/` before `live/` goes; a session that is already complete, or
whose samples.parquet holds more rows than the chunks, is refused and left as it is. A folder
killed before its first sample becomes a "recovered" session with 0 samples.
"""
from __future__ import annotations

import json
import mmap
import os
import shutil
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from sessions import schema
from sessions.store import (
    LIVE_DIR,
    METADATA_FILE,
    SAMPLES_FILE,
    Session,
    SessionError,
    dump_json,
    normalise_metadata,
    open_session,
    read_metadata,
    refuse_inside_session,
    utc_now,
)

SEGMENTS_LOG = "segments.jsonl"
EVENTS_LOG = "events.jsonl"
CHUNK_GLOB = "chunk-*.arrows"
DAMAGED_DIR = "damaged"
_MARKER = b"\xff\xff\xff\xff"      # Arrow IPC continuation token: where a message starts
_FINISHED = ("complete", "recovered")

BASE_COLUMNS = (schema.TIME, schema.DISPLACEMENT, schema.VELOCITY, schema.FORCE, schema.CURRENT,
                schema.COMMAND, schema.SEGMENT)
#: optional schema columns a writer may record beside those, kept through compaction
KEPT_OPTIONAL = (schema.TEMPERATURE,)


def _arrow_schema(columns: Iterable[str]) -> pa.Schema:
    return pa.schema([(c, pa.int32() if c == schema.SEGMENT else pa.float64()) for c in columns])


class LiveWriter:
    """Append blocks of samples to a session directory, crash-safely.

    `append(columns)` takes a dict of equal-length arrays (the writer's columns; `velocity_m_s`
    may be absent when the backend does not measure it: it is derived at compaction).
    """

    def __init__(self, path: str | os.PathLike, metadata: Mapping[str, Any], *,
                 has_velocity: bool = True, flush_interval_s: float = 0.5,
                 max_buffer_s: float = 1.0, rotate_s: float = 60.0, fsync: bool = True,
                 extra_columns: Iterable[str] = ()):
        self.path = Path(path)
        if self.path.exists():
            raise SessionError(f"{self.path} already exists; choose another --out or remove it")
        refuse_inside_session(self.path)
        extra = tuple(extra_columns)
        unknown = [c for c in extra if c not in KEPT_OPTIONAL]
        if unknown:
            raise ValueError(f"LiveWriter records no column(s) {', '.join(unknown)}; "
                             f"optional columns: {', '.join(KEPT_OPTIONAL)}")
        self.columns = tuple(c for c in BASE_COLUMNS if has_velocity or c != schema.VELOCITY) \
            + tuple(c for c in extra if c not in BASE_COLUMNS)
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
    for line in file.read_text(encoding="utf-8", errors="replace").splitlines():
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:      # the torn last line of a killed writer
            break
        if isinstance(rec, dict):
            out.append(rec)
    return out


def read_chunk(file: Path) -> tuple[list[pa.RecordBatch], bool]:
    """Complete record batches of one stream file; the flag says the file ended cleanly."""
    scan = scan_chunk(file)
    return scan.batches, scan.clean


@dataclass
class ChunkScan:
    """What one chunk file holds: its readable batches and the bytes that could not be read."""

    file: Path
    batches: list[pa.RecordBatch] = field(default_factory=list)
    clean: bool = False              # ended with the end-of-stream marker
    tail_bytes: int = 0              # an incomplete last message (what a kill leaves)
    bad_ranges: list[tuple[int, int]] = field(default_factory=list)   # unreadable, mid-file
    dropped: list[str] = field(default_factory=list)   # batches read but refused (compaction)

    @property
    def rows(self) -> int:
        return sum(b.num_rows for b in self.batches)

    def damaged(self, last: bool) -> bool:
        """Bytes were lost other than the torn last batch of the file a kill interrupted."""
        return bool(self.bad_ranges or self.dropped or (self.tail_bytes and not last))

    def problem(self, last: bool) -> str:
        parts = [f"bytes {a}-{b - 1} unreadable" for a, b in self.bad_ranges]
        if self.tail_bytes and not last:
            parts.append(f"last {self.tail_bytes} bytes unreadable")
        parts += self.dropped
        return f"{self.file.name}: {'; '.join(parts)}"


def _message_at(buf: pa.Buffer, pos: int):
    """(message, end position) of the IPC message at `pos`; EOFError at an end-of-stream mark."""
    reader = pa.BufferReader(buf.slice(pos))
    msg = pa.ipc.read_message(reader)
    return msg, pos + reader.tell()


def _batch_at(buf, pos, arrow_schema):
    msg, end = _message_at(buf, pos)
    if msg.type != "record batch" or arrow_schema is None:
        raise ValueError("not a record batch")
    return pa.ipc.read_record_batch(msg, arrow_schema), end


def scan_chunk(file: Path, fallback: pa.Schema | None = None) -> ChunkScan:
    """Read every record batch of an Arrow IPC stream file that can be read.

    Where bytes cannot be parsed, the scan resumes at the next continuation token that starts a
    valid record batch (decoded with the file's own schema, or `fallback` when the file's schema
    message is the damaged part). Unparsed bytes after the last valid message are the torn tail.
    """
    scan = ChunkScan(Path(file))
    try:
        size = os.path.getsize(file)
        if size == 0:
            return scan
        # batches stay zero-copy views of a memory map (a long session is not loaded at once);
        # a second, plain mmap serves the byte search and is closed here
        buf = pa.memory_map(str(file), "r").read_buffer()
        with open(file, "rb") as fh:
            mm = mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ)
    except (OSError, ValueError, pa.ArrowException) as exc:
        scan.dropped.append(f"cannot be opened ({' '.join(str(exc).split())})")
        return scan
    try:
        own_schema = None
        pos = 0
        while pos < size:
            try:
                msg, end = _message_at(buf, pos)
                if msg.type == "schema":
                    own_schema = pa.ipc.read_schema(msg)
                elif msg.type == "record batch":
                    scan.batches.append(pa.ipc.read_record_batch(msg, own_schema or fallback))
                else:
                    raise ValueError(f"unexpected {msg.type} message")
                pos = end
                continue
            except EOFError:                      # end-of-stream marker
                if size - pos <= 8:
                    scan.clean = True
                    break
            except Exception:                     # noqa: BLE001 - any parse error: resync
                pass
            nxt = _resync(mm, buf, pos + 1, own_schema or fallback)
            if nxt is None:
                scan.tail_bytes = size - pos
                break
            scan.bad_ranges.append((pos, nxt))
            pos = nxt
        if scan.tail_bytes and own_schema is None:
            # without the file's own schema the unread bytes may be whole batches: damaged
            scan.bad_ranges.append((size - scan.tail_bytes, size))
            scan.tail_bytes = 0
        return scan
    finally:
        mm.close()


def _resync(mm, buf, start: int, arrow_schema) -> int | None:
    """Position of the next message (a decodable record batch, or the end marker) after `start`."""
    while True:
        k = mm.find(_MARKER, start)
        if k < 0:
            return None
        try:
            _batch_at(buf, k, arrow_schema)
            return k
        except EOFError:
            if len(mm) - k <= 8:
                return k
        except Exception:                         # noqa: BLE001 - not a message start
            pass
        start = k + 1


def _chunk_files(path: Path) -> list[Path]:
    return sorted((path / LIVE_DIR).glob(CHUNK_GLOB))


def scan_live(path: str | os.PathLike) -> list[ChunkScan]:
    """Every chunk of a session's live/ folder, scanned (the writer's schema as fallback)."""
    path = Path(path)
    schema_ = None
    try:
        cols = read_metadata(path).get("live_columns")
        if isinstance(cols, list) and cols and all(isinstance(c, str) for c in cols):
            schema_ = _arrow_schema(cols)
    except SessionError:
        pass
    return [scan_chunk(f, schema_) for f in _chunk_files(path)]


def _segments_from_log(log: list[dict[str, Any]]) -> list[dict[str, Any]]:
    by_id: dict[int, dict[str, Any]] = {}
    for rec in log:
        rec = dict(rec)
        phase = rec.pop("phase", "start")
        try:
            k = int(rec["segment"])
        except (KeyError, TypeError, ValueError):
            continue                              # not a segment record
        seg = by_id.setdefault(k, {})
        seg.update(rec)
        seg["complete"] = phase == "end" or seg.get("complete", False)
    return [by_id[k] for k in sorted(by_id)]


def _derive_velocity(time_s: np.ndarray, displacement_m: np.ndarray) -> np.ndarray:
    from sessions.signals import derivative

    if len(time_s) < 5:
        return np.gradient(displacement_m, time_s) if len(time_s) > 1 else np.zeros_like(time_s)
    return derivative(time_s, displacement_m)


def _batch_problem(table: pa.Table, last_t: float) -> str | None:
    """Why a batch cannot join the session (garbled bytes that still parsed), or None."""
    names = set(table.column_names)
    missing = [c for c in (schema.TIME, schema.DISPLACEMENT, schema.FORCE, schema.CURRENT,
                           schema.COMMAND, schema.SEGMENT) if c not in names]
    if missing:
        return f"lacks {', '.join(missing)}"
    t = table.column(schema.TIME).to_numpy()
    for name in table.column_names:
        if name != schema.SEGMENT and not np.all(np.isfinite(table.column(name).to_numpy())):
            return f"non-finite {name}"
    if t[0] <= last_t or np.any(np.diff(t) <= 0):
        return "time not strictly increasing"
    return None


_TARGET = _arrow_schema(schema.REQUIRED_COLUMNS + (schema.COMMAND,))


def _kept_optional(scans: list[ChunkScan], live_columns) -> tuple[str, ...]:
    """The optional columns the writer recorded (`live_columns`) that every batch holds."""
    wanted = [c for c in (live_columns or []) if c in KEPT_OPTIONAL]
    batches = [b for sc in scans for b in sc.batches if b.num_rows]
    return tuple(c for c in wanted if all(c in b.schema.names for b in batches))


def _compact(scans: list[ChunkScan], out_file: Path, optional: tuple[str, ...] = ()
             ) -> tuple[int, dict[int, tuple[float, float, int]]]:
    """Scanned chunks → one Parquet file, batch by batch; returns the row count and, per segment,
    (first time, last time, rows). Velocity is derived per segment when it was not recorded.
    `optional` columns (held by every batch) are kept beside the required ones.
    A batch that fails the checks is left out and noted in its scan's `dropped`."""
    target = _arrow_schema(schema.REQUIRED_COLUMNS + (schema.COMMAND,) + tuple(optional)) \
        if optional else _TARGET
    writer = None
    total = 0
    spans: dict[int, tuple[float, float, int]] = {}
    pending: list[pa.Table] = []          # only used when velocity must be derived

    def emit(table: pa.Table):
        nonlocal writer, total
        t = table.column(schema.TIME).to_numpy()
        if len(t) == 0:
            return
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
        checked_t = -np.inf
        for scan in scans:
            for j, batch in enumerate(scan.batches):
                table = pa.Table.from_batches([batch])
                if table.num_rows == 0:
                    continue
                why = _batch_problem(table, checked_t)
                if why:
                    scan.dropped.append(f"batch {j + 1} ({table.num_rows} rows) left out: {why}")
                    continue
                checked_t = float(table.column(schema.TIME).to_numpy()[-1])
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
        if writer is None:                # no sample at all: a valid, empty table
            pq.write_table(target.empty_table(), str(out_file), compression="zstd")
    finally:
        if writer is not None:
            writer.close()
    return total, spans


def _parquet_rows(file: Path) -> int | None:
    """Rows of a readable Parquet file (from its footer), None when it is unreadable."""
    try:
        return int(pq.ParquetFile(str(file)).metadata.num_rows)
    except Exception:                     # noqa: BLE001 - any damage: unreadable
        return None


def finalise(path: str | os.PathLike, *, status: str,
             updates: Mapping[str, Any] | None = None, allow_empty: bool = False,
             scans: list[ChunkScan] | None = None) -> Session:
    """Compact `live/` into samples.parquet and metadata.json (both replaced atomically).

    Chunks with unreadable bytes are copied to `damaged/` (and named in the metadata) before
    `live/` is removed; nothing in them is deleted."""
    path = Path(path)
    meta = read_metadata(path)
    scans = scan_live(path) if scans is None else scans
    tmp = path / f".{SAMPLES_FILE}.tmp"
    n, spans = _compact(scans, tmp, _kept_optional(scans, meta.get("live_columns")))
    if n < 2 and not allow_empty:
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
        settle = seg.get("settle_stop_s")
        if isinstance(settle, (int, float)) and settle > b:
            seg["settle_stop_s"] = float(b) + 1.0 / float(meta.get("sample_rate_Hz") or 1e3)
        segments.append(seg)
    damaged = [(sc, sc.problem(k == len(scans) - 1)) for k, sc in enumerate(scans)
               if sc.damaged(k == len(scans) - 1)]
    meta.update(dict(updates or {}))
    meta.update(status=status, segments=segments, events=events, n_samples=int(n),
                finished_utc=utc_now())
    if damaged:
        meta["damaged_chunks"] = [f"{DAMAGED_DIR}/{p}" for _, p in damaged]
        events.append({"time_s": float(spans[max(spans)][1]) if spans else None,
                       "kind": "damaged_chunks",
                       "message": f"{len(damaged)} chunk file(s) had unreadable bytes; kept "
                                  f"in {DAMAGED_DIR}/: " + " | ".join(p for _, p in damaged)})
    meta.pop("live_columns", None)
    if damaged:
        # copied (not moved) before anything is replaced: a kill before the metadata says
        # "finished" leaves live/ whole, and recovering again finds the same chunks
        try:
            (path / DAMAGED_DIR).mkdir(exist_ok=True)
            for sc, _ in damaged:
                shutil.copy2(sc.file, path / DAMAGED_DIR / sc.file.name)
        except OSError as exc:
            tmp.unlink(missing_ok=True)
            raise SessionError(f"{path}: cannot keep the damaged chunk files in {DAMAGED_DIR}/ "
                               f"({exc.strerror or exc}); samples and metadata are unchanged"
                               ) from None
    os.replace(tmp, path / SAMPLES_FILE)
    dump_json(meta, path / METADATA_FILE)
    shutil.rmtree(path / LIVE_DIR, ignore_errors=True)
    # the chunks were checked while compacting (time strictly increasing, values finite), so
    # the table is not loaded here: a long session would cost its whole size in memory
    return open_session(path)


def needs_recovery(path: str | os.PathLike) -> bool:
    """live/ holds what a writer left and the session was never finished."""
    path = Path(path)
    if not (path / LIVE_DIR).is_dir():
        return False
    return not _finished_with_samples(path)


def leftover_live(path: str | os.PathLike) -> bool:
    """A finished session still has a live/ folder (a kill during the writer's clean-up)."""
    path = Path(path)
    return (path / LIVE_DIR).is_dir() and _finished_with_samples(path)


def _finished_with_samples(path: Path) -> bool:
    try:
        status = read_metadata(path).get("status")
    except SessionError:
        return False
    return status in _FINISHED and (path / SAMPLES_FILE).is_file()


def recover_session(path: str | os.PathLike) -> Session:
    """Restore a session whose acquisition died: every flushed sample, segment and event.

    Refused, with nothing changed: a finished session (its live/ folder is a leftover of an
    interrupted clean-up) and any recovery that would hold fewer samples than the session's
    samples.parquet already does."""
    path = Path(path)
    if not (path / METADATA_FILE).exists():
        raise SessionError(f"{path} is not a session (no {METADATA_FILE})")
    meta = read_metadata(path)
    samples_file = path / SAMPLES_FILE
    held = _parquet_rows(samples_file) if samples_file.exists() else None
    if not (path / LIVE_DIR).is_dir():
        if samples_file.exists():
            raise SessionError(f"{path} is complete; there is nothing to recover")
        raise SessionError(f"{path} has neither samples nor live segments to recover")
    scans = scan_live(path)
    readable = sum(sc.rows for sc in scans)
    if meta.get("status") in _FINISHED and samples_file.exists():
        rows = "an unreadable samples.parquet" if held is None else f"{held} samples"
        raise SessionError(
            f"{path} is already {meta['status']} ({rows}); its live/ folder ({len(scans)} "
            f"chunk file(s), {readable} readable samples) is a leftover of an interrupted "
            f"clean-up and was not used; nothing was changed (delete {path / LIVE_DIR} to tidy "
            "up)")
    if held is not None and readable < held:
        raise SessionError(
            f"{path}: its samples.parquet holds {held} samples but the live chunks only "
            f"{readable}; recovering would lose samples, so nothing was changed")
    n_files = len(scans)
    note = {"time_s": None, "kind": "recovered",
            "message": f"recovered from {n_files} live chunk file(s) after an interrupted "
                       f"acquisition (status was {meta.get('status')!r})"}
    session = finalise(path, status="recovered", updates={"recovered_utc": utc_now()},
                       allow_empty=True, scans=scans)
    n = int(session.metadata.get("n_samples") or 0)
    if n == 0:
        note["message"] += "; no sample had reached the disk"
    else:
        note["time_s"] = float(pq.read_table(path / SAMPLES_FILE, columns=[schema.TIME])
                               .column(0)[-1].as_py())
    session.metadata["events"].append(note)
    dump_json(session.metadata, path / METADATA_FILE)
    return session


def recovery_report(session: Session) -> str:
    """One line for the user: what `recover_session` restored and what it kept aside."""
    m = session.metadata
    n = int(m.get("n_samples") or 0)
    segs = m.get("segments") or []
    if n == 0:
        text = f"{session.path}: recovered, 0 samples (the acquisition stopped before the first " \
               "sample reached the disk)"
    else:
        stop = max((s.get("stop_s") or 0.0) for s in segs) if segs else 0.0
        text = f"{session.path}: recovered {n} samples, {len(segs)} segment(s), up to " \
               f"t = {stop:.3f} s"
    damaged = m.get("damaged_chunks") or []
    if damaged:
        text += f"; {len(damaged)} damaged chunk file(s) kept in {session.path / DAMAGED_DIR}: " \
                + " | ".join(str(d).split("/", 1)[-1] for d in damaged)
    return text
