"""Import measurements into a session: CSV with unit-suffixed headers, headerless whitespace
text with named columns, and NI TDMS files.

Several files make one session, one segment per file in the given order. Each file's time is
shifted to start one sample interval after the previous file's end, so the session's time is
continuous and strictly increasing; the original name and the shift stay in the segment's
metadata. Bad input raises `ImportFileError` naming the file (and line where there is one), and
nothing is written: the session is built in a temporary directory and renamed at the end.
"""
from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from sessions import schema
from sessions.clock import ClockError, SampleClock, estimate_clock, uniform_clock
from sessions.names import conditions_from_name
from sessions.segmenting import (
    Span,
    Stroke,
    current_settling,
    find_segments,
    stroke_conditions,
    transients,
)
from sessions.store import Session, SessionError, write_session
from sessions.textread import TextTableError, read_csv_table, read_whitespace_table
from sessions.units import ColumnUnit, UnknownUnitError, parse_column

TDMS_SUFFIXES = {".tdms"}


class ImportFileError(ValueError):
    """One sentence naming the file (and line) that cannot be imported."""


@dataclass
class FileTable:
    """One file's data in SI, before it is placed in the session."""

    path: Path
    data: dict[str, np.ndarray]          # schema column → values
    sources: dict[str, str]              # schema column → column name in the file
    velocity_derived: bool = False
    header_line: int | None = None       # line of the header naming the columns (CSV)
    time_optional: bool = False          # the time axis comes from --sample-rate
    line_of_row: Callable[[int], int | None] | None = None   # data row → file line (text files)


def _fail(path: Path, message: str, line: int | None = None) -> ImportFileError:
    where = f"{path}" if line is None else f"{path}, line {line}"
    return ImportFileError(f"{where}: {message}")


# --- text files -------------------------------------------------------------------------------

def read_csv(path: Path) -> FileTable:
    """CSV with a header of unit-suffixed names (`time_s, displacement_mm, force_kN, ...`)."""
    try:
        text = read_csv_table(path)
    except TextTableError as exc:
        raise ImportFileError(str(exc)) from None
    return _table(path, text.names, text.values, text.header_line, text.line_of_row)


def read_columns(path: Path, columns: Sequence[str]) -> FileTable:
    """Headerless whitespace-separated numbers, columns named by the caller."""
    try:
        text = read_whitespace_table(path, list(columns))
    except TextTableError as exc:
        raise ImportFileError(str(exc)) from None
    return _table(path, list(columns), text.values, None, text.line_of_row)


def _units_of(path: Path, names: Sequence[str], line: int | None) -> list[ColumnUnit | None]:
    out = []
    for name in names:
        try:
            out.append(parse_column(name))
        except UnknownUnitError as exc:
            raise _fail(path, str(exc), line) from None
    return out


def _table(path: Path, names: Sequence[str], values: np.ndarray, line: int | None,
           line_of_row=None) -> FileTable:
    units = _units_of(path, names, line)
    data: dict[str, np.ndarray] = {}
    sources: dict[str, str] = {}
    for k, u in enumerate(units):
        if u is None:
            continue
        if u.column in data:
            raise _fail(path, f"has two {u.quantity} columns ({sources[u.column]}, {u.name})", line)
        # A view of the reader's array, scaled in place: a copy per column would double the
        # file's memory (the values are the same as `values[:, k] * factor`).
        column = values[:, k]
        if u.factor != 1.0:
            column *= u.factor
        data[u.column] = column
        sources[u.column] = u.name
    return FileTable(path, data, sources, header_line=line, line_of_row=line_of_row)


# --- TDMS -------------------------------------------------------------------------------------

def read_tdms(path: Path, *, time_optional: bool = False) -> FileTable:
    """TDMS: channels named with unit suffixes in any group; time from a `time_*` channel or
    from the waveform properties (wf_increment) of the force channel."""
    from nptdms import TdmsFile

    try:
        tdms = TdmsFile.read(path)
    except Exception as exc:
        raise _fail(path, f"is not a readable TDMS file ({exc})") from None
    data: dict[str, np.ndarray] = {}
    sources: dict[str, str] = {}
    channels = {}
    for group in tdms.groups():
        for ch in group.channels():
            try:
                u = parse_column(ch.name)
            except UnknownUnitError as exc:
                raise _fail(path, f"group {group.name!r}: {exc}") from None
            if u is None:
                continue
            if u.column in data:
                raise _fail(path, f"has two {u.quantity} channels ({sources[u.column]}, {ch.name})")
            values = np.asarray(ch[:], dtype=np.float64) * u.factor
            data[u.column] = values
            sources[u.column] = f"{group.name}/{ch.name}"
            channels[u.column] = ch
    if not data:
        raise _fail(path, "has no channel with a known unit-suffixed name (e.g. force_N)")
    if schema.TIME not in data and not (time_optional and "wf_increment" not in (
            (channels.get(schema.FORCE) or next(iter(channels.values()))).properties)):
        ref = channels.get(schema.FORCE) or next(iter(channels.values()))
        # Waveform timing: wf_increment (s per sample), wf_start_offset optional (nptdms's
        # time_track insists on both).
        props = ref.properties
        if "wf_increment" not in props:
            raise _fail(path, "has no time_s channel and no waveform timing (wf_increment)")
        dt = float(props["wf_increment"])
        start = float(props.get("wf_start_offset", 0.0))
        data[schema.TIME] = start + dt * np.arange(len(ref), dtype=np.float64)
        sources[schema.TIME] = f"{ref.path} wf_increment"
    lengths = {len(v) for v in data.values()}
    if len(lengths) != 1:
        raise _fail(path, f"channels have different lengths ({sorted(lengths)})")
    if lengths.pop() == 0:
        raise _fail(path, "is empty")
    for col, values in data.items():
        bad = ~np.isfinite(values)
        if bad.any():
            raise _fail(path, f"channel {sources[col]} has a non-finite value at sample "
                              f"{int(np.argmax(bad))}")
    return FileTable(path, data, sources)


# --- assembling a session ---------------------------------------------------------------------

def read_file(path: Path, columns: Sequence[str] | None = None, *,
              time_optional: bool = False) -> FileTable:
    """One file in SI. `time_optional`: the caller rebuilds the time axis (--sample-rate), so
    a file without time stamps is fine."""
    if path.suffix.lower() in TDMS_SUFFIXES:
        table = read_tdms(path, time_optional=time_optional)
    elif columns:
        table = read_columns(path, columns)
    else:
        table = read_csv(path)
    table.time_optional = time_optional
    return table


def _line_of_row(table: FileTable, row: int) -> int | None:
    """The source line of a data row (text files), found only when an error needs it."""
    return table.line_of_row(row) if table.line_of_row else None


def _check_columns(table: FileTable) -> None:
    for col, hint in ((schema.TIME, "time_s"), (schema.DISPLACEMENT, "displacement_mm or _m"),
                      (schema.FORCE, "force_N or force_kN")):
        if col not in table.data and not (col == schema.TIME and table.time_optional):
            raise _fail(table.path, f"lacks a {col.split('_')[0]} column ({hint})",
                        table.header_line)
    n = len(next(iter(table.data.values())))
    if n < 3:
        raise _fail(table.path, f"has only {n} sample(s)")


def _clock_of(table: FileTable, sample_rate_Hz: float | None) -> SampleClock:
    """The file's sample clock; rebuilds the time column unless the stamps are uniform (within
    1 %). `sample_rate_Hz` (from --sample-rate) replaces the file's time altogether."""
    n = len(table.data[schema.DISPLACEMENT])
    if sample_rate_Hz is not None:
        t0 = float(table.data[schema.TIME][0]) if schema.TIME in table.data else 0.0
        clock = uniform_clock(n, sample_rate_Hz, t0)
    else:
        try:
            clock = estimate_clock(table.data[schema.TIME])
        except ClockError as exc:
            line = None if exc.sample is None else _line_of_row(table, exc.sample)
            raise _fail(table.path, f"{exc}; if the rate is known, --sample-rate HZ rebuilds "
                                    "the time axis", line) from None
    if clock.kind != "uniform":
        table.data[schema.TIME] = clock.time_s(n)
        table.sources[schema.TIME] = f"{table.sources.get(schema.TIME, 'no time column')} " \
                                     f"(rebuilt at {clock.rate_Hz:.6g} Hz)"
    return clock


def _check_current(table: FileTable, source: str) -> None:
    """A current beyond what a damper coil carries is a unit mistake (mA) or garbage."""
    cur = table.data[schema.CURRENT]
    bad = np.flatnonzero((cur > schema.MAX_CURRENT_A) | (cur < -schema.MAX_CURRENT_A))
    if bad.size:
        row = int(bad[0])
        raise _fail(table.path, f"current {cur[row]:g} A (from {source}) is beyond the "
                                f"±{schema.MAX_CURRENT_A:g} A a damper coil carries; is the "
                                "column in mA?", _line_of_row(table, row)
                    if schema.CURRENT in table.sources else None)


def _derive_velocity(table: FileTable) -> None:
    from sessions.signals import derivative

    try:
        table.data[schema.VELOCITY] = derivative(table.data[schema.TIME],
                                                 table.data[schema.DISPLACEMENT])
    except ValueError as exc:
        raise _fail(table.path, f"velocity cannot be derived from displacement ({exc}); "
                                f"add a velocity column") from None
    table.velocity_derived = True


def _current_of(table: FileTable, named: dict, current_from_name: bool,
                current_A: float | None) -> str:
    """Fill the current column if the file has none; returns where the current came from."""
    n = len(table.data[schema.TIME])
    if schema.CURRENT in table.data:
        return f"column {table.sources[schema.CURRENT]}"
    if current_from_name:
        if "current_A" not in named:
            raise _fail(table.path, "name carries no current (expected e.g. 10mm1Hz0x5A.txt)")
        table.data[schema.CURRENT] = np.full(n, named["current_A"])
        return "file name"
    if current_A is not None:
        table.data[schema.CURRENT] = np.full(n, float(current_A))
        return "--current"
    if schema.COMMAND in table.data:
        table.data[schema.CURRENT] = table.data[schema.COMMAND].copy()
        return f"command column {table.sources[schema.COMMAND]}"
    raise _fail(table.path, "has no current column; give the coil current, or read it from "
                            "the file names")


def _spans_of(table: FileTable, current_source: str, split: bool) -> list[Span]:
    """Where the command (preferred) or the measured current steps; one span otherwise."""
    def whole() -> list[Span]:         # (a median over the whole file: only when it is used)
        n = len(table.data[schema.TIME])
        return [Span(0, n, float(np.median(table.data[schema.CURRENT])), current_source)]

    if not split:
        return whole()
    command = table.data.get(schema.COMMAND)
    if command is None and not current_source.startswith("column"):
        return whole()
    spans = find_segments(table.data[schema.TIME], table.data[schema.CURRENT], command)
    return spans or whole()


def _conditions(t, x, f, i, level_A: float, named: dict) -> dict:
    """Stroke frequency and amplitude (from the name where it says them, else from the
    displacement), the excitation kind, and the flagged transients (run-in from rest, a
    current still settling after a step, the stop), each with its source."""
    stroke = stroke_conditions(t, x)
    out = {"excitation": stroke.kind, "stroke_estimate": stroke.how,
           "frequency_Hz": stroke.frequency_Hz, "amplitude_m": stroke.amplitude_m,
           "frequency_source": "displacement" if stroke.frequency_Hz else None,
           "amplitude_source": "displacement" if stroke.amplitude_m else None}
    for key in ("frequency_Hz", "amplitude_m"):
        if key in named:
            out[key] = named[key]
            out[key.split("_")[0] + "_source"] = "file name"
    if stroke.kind != "sine" and "frequency_Hz" in named:
        stroke = Stroke("sine", named["frequency_Hz"], out["amplitude_m"], "from the file name")
        out["excitation"] = "sine"
    found = transients(t, x, f, stroke)
    rise = current_settling(t, i, level_A)
    out["transients"] = [{"kind": kind, "start_s": float(a), "stop_s": float(b)}
                         for kind, iv in (("run_in", found.run_in), ("current_step", rise),
                                          ("stop", found.stop))
                         if iv is not None for a, b in [iv]]
    out["transients_how"] = found.how + ("" if rise is None else
                                         f"; the current settles {rise[1] - rise[0]:.3f} s "
                                         "after the segment starts (rise and field lag)")
    return out


def _joined(frames: list[dict[str, np.ndarray]]) -> pd.DataFrame:
    """The files' columns as one table in the schema's column order, as `pd.concat` would
    join them (a column some file lacks is NaN in its rows), without holding two copies of the
    record: one file's columns are used as they are; several files are copied into the joined
    columns one file at a time, each file's arrays freed once copied (`frames` ends empty)."""
    names = [c for c in schema.DTYPES if any(c in f for f in frames)]
    if len(frames) == 1:
        return pd.DataFrame({c: frames[0][c] for c in names}, copy=False)
    total = sum(len(f[schema.SEGMENT]) for f in frames)
    dtypes = {c: np.result_type(*(f[c].dtype for f in frames if c in f)) for c in names}
    joined = {c: np.empty(total, dtype=dtypes[c]) for c in names}   # pages taken as filled
    at = 0
    while frames:
        frame = frames.pop(0)
        n = len(frame[schema.SEGMENT])
        for c in names:
            joined[c][at:at + n] = frame[c] if c in frame else np.nan
        at += n
        del frame
    return pd.DataFrame(joined, copy=False)


def import_files(paths: Sequence[str | os.PathLike], out: str | os.PathLike, *,
                 columns: Sequence[str] | str | None = None, current_A: float | None = None,
                 current_from_name: bool = False, metadata: dict | None = None,
                 overwrite: bool = False, sample_rate_Hz: float | None = None,
                 split: bool = True) -> Session:
    """Import files into one session at `out`, in the given order.

    Each file becomes one segment per current level: a file whose current (a `command_A` or
    `current_A` column) steps is split where it steps (`split=False` keeps one segment per
    file). Current per file: its column if present; else the file name (`current_from_name`);
    else `current_A`. Frequency and amplitude come from the name where it carries them, else
    from the displacement; every segment says where each figure came from. The run-in from rest
    and the stop of each segment are flagged as `transients` (never deleted). Time stamps that
    are rounded or jittered about a steady rate are accepted and the time axis rebuilt;
    `sample_rate_Hz` rebuilds it from a given rate.
    """
    if not paths:
        raise ImportFileError("no input files given")
    if sample_rate_Hz is not None and not (np.isfinite(sample_rate_Hz) and sample_rate_Hz > 0):
        raise ImportFileError(f"sample rate {sample_rate_Hz:g} Hz must be a positive number")
    if isinstance(columns, str):
        columns = [c.strip() for c in columns.split(",") if c.strip()]
    out = Path(out)
    if out.exists() and not overwrite:
        raise ImportFileError(f"{out} already exists; choose another --out or remove it")
    frames, segments, clocks = [], [], []
    next_start = 0.0
    for p in (Path(p) for p in paths):
        if not p.is_file():
            raise ImportFileError(f"{p}: no such file")
        table = read_file(p, columns, time_optional=sample_rate_Hz is not None)
        _check_columns(table)
        clock = _clock_of(table, sample_rate_Hz)
        dt = 1.0 / clock.rate_Hz
        if schema.VELOCITY not in table.data:
            _derive_velocity(table)
        named = conditions_from_name(p)
        current_source = _current_of(table, named, current_from_name, current_A)
        _check_current(table, current_source)
        t = table.data[schema.TIME]
        offset = next_start - t[0]
        t += offset                  # the session's time, in place (no second time column)
        spans = _spans_of(table, current_source, split)
        segment_of_row = np.empty(len(t), dtype=np.int32)
        for span in spans:
            k = len(segments)
            segment_of_row[span.start:span.stop] = k
            rows = slice(span.start, span.stop)
            level_A = span.current_A if len(spans) > 1 else float(
                np.median(table.data[schema.CURRENT]))
            cond = _conditions(t[rows], table.data[schema.DISPLACEMENT][rows],
                               table.data[schema.FORCE][rows], table.data[schema.CURRENT][rows],
                               level_A, named)
            segments.append({
                "segment": k, "file": p.name, "source_path": str(p.resolve()),
                "rows_in_file": [int(span.start), int(span.stop)],
                "current_A": level_A,
                "current_source": (f"{current_source}, split where the {span.source} steps"
                                   if len(spans) > 1 else current_source),
                **cond,
                "start_s": float(t[span.start]),
                "stop_s": float(t[span.stop - 1]),
                "n_samples": int(span.stop - span.start), "sample_interval_s": dt,
                "time_offset_s": float(offset), "sample_clock": clock.how,
                "velocity": "derived (Savitzky-Golay)" if table.velocity_derived else "measured",
                "columns": dict(table.sources),
            })
        # the file's columns as they are (views of the reader's array, no copy)
        frame = {col: table.data[col] for col in table.data}
        frame[schema.SEGMENT] = segment_of_row
        frames.append(frame)
        clocks.append(clock)
        del table
        next_start = float(t[-1]) + dt
        del t, segment_of_row, frame  # `frames` holds the file's arrays now, and nothing else
    samples = _joined(frames)
    rates = sorted({round(c.rate_Hz, 6) for c in clocks})
    meta = {
        "source": "import", "protocol": None, "sample_rate_Hz": max(rates),
        "sample_rates_Hz": rates,
        "sample_clock": sorted({c.how for c in clocks}),
        "channels": {"time_s": {"units": "s"}, "displacement_m": {"units": "m"},
                     "velocity_m_s": {"units": "m/s"}, "force_N": {"units": "N"},
                     "current_A": {"units": "A"}},
        "segments": segments,
        "events": [{"time_s": s["start_s"], "kind": "segment_start",
                    "message": f"segment {s['segment']} from {s['file']} at {s['current_A']:g} A"}
                   for s in segments],
        "imported_files": [str(Path(p)) for p in paths],
    }
    meta.update(metadata or {})
    try:
        return write_session(out, samples, meta, overwrite=overwrite)
    except SessionError as exc:
        raise ImportFileError(str(exc)) from None
