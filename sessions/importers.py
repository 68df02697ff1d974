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
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from sessions import schema
from sessions.names import conditions_from_name
from sessions.store import Session, SessionError, write_session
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


def _fail(path: Path, message: str, line: int | None = None) -> ImportFileError:
    where = f"{path}" if line is None else f"{path}, line {line}"
    return ImportFileError(f"{where}: {message}")


# --- text files -------------------------------------------------------------------------------

def _data_lines(path: Path) -> list[tuple[int, str]]:
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError:
        raise _fail(path, "is not a text file (not UTF-8); TDMS files need the .tdms suffix") from None
    except OSError as exc:
        raise _fail(path, f"cannot be read ({exc.strerror})") from None
    lines = [(k + 1, ln) for k, ln in enumerate(text.splitlines())
             if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise _fail(path, "is empty")
    return lines


def _parse_rows(path: Path, rows: list[tuple[int, list[str]]], n_cols: int) -> np.ndarray:
    """Numbers of every row, or an error naming the first bad line."""
    for lineno, fields in rows:
        if len(fields) != n_cols:
            raise _fail(path, f"has {len(fields)} field(s), expected {n_cols}", lineno)
    try:
        values = np.array([f for _, f in rows], dtype=np.float64)
    except ValueError:
        for lineno, fields in rows:
            for f in fields:
                try:
                    float(f)
                except ValueError:
                    raise _fail(path, f"value {f.strip()!r} is not a number", lineno) from None
        raise
    bad = ~np.isfinite(values).all(axis=1)
    if bad.any():
        raise _fail(path, "has a missing or non-finite value (NaN row)", rows[int(np.argmax(bad))][0])
    return values


def _all_numbers(fields: Sequence[str]) -> bool:
    try:
        [float(f) for f in fields]
    except ValueError:
        return False
    return bool(fields)


def _delimiter(header: str) -> str | None:
    for d in (",", ";", "\t"):
        if d in header:
            return d
    return None


def read_csv(path: Path) -> FileTable:
    """CSV with a header of unit-suffixed names (`time_s, displacement_mm, force_kN, ...`)."""
    lines = _data_lines(path)
    header_no, header = lines[0]
    delim = _delimiter(header)
    if delim is None:
        if _all_numbers(header.split()):
            raise _fail(path, "has no header; give the column names with --columns "
                              "(e.g. time_s,displacement_mm,velocity_mm_s,force_N)", header_no)
        raise _fail(path, "header is not comma-separated", header_no)
    if delim != ",":
        raise _fail(path, f"uses {delim!r} as delimiter; expected ','", header_no)
    names = [h.strip() for h in header.split(",")]
    if _all_numbers(names):
        raise _fail(path, "has no header; give the column names with --columns", header_no)
    rows = [(k, ln.split(",")) for k, ln in lines[1:]]
    if not rows:
        raise _fail(path, "has a header but no data rows", header_no)
    for k, fields in rows:
        for f in fields:
            if not f.strip():
                raise _fail(path, "has an empty field (NaN row)", k)
    return _table(path, names, _parse_rows(path, rows, len(names)), header_no)


def read_columns(path: Path, columns: Sequence[str]) -> FileTable:
    """Headerless whitespace-separated numbers, columns named by the caller."""
    lines = _data_lines(path)
    first_no, first = lines[0]
    if "," in first or ";" in first:
        raise _fail(path, "uses ',' or ';' as delimiter; --columns expects whitespace-separated "
                          "numbers (a CSV needs a header instead of --columns)", first_no)
    if not _all_numbers(first.split()) and not any(f.lower() == "nan" for f in first.split()):
        raise _fail(path, "starts with a header line; drop --columns to read it as a header",
                    first_no)
    rows = [(k, ln.split()) for k, ln in lines]
    return _table(path, list(columns), _parse_rows(path, rows, len(columns)), None)


def _units_of(path: Path, names: Sequence[str], line: int | None) -> list[ColumnUnit | None]:
    out = []
    for name in names:
        try:
            out.append(parse_column(name))
        except UnknownUnitError as exc:
            raise _fail(path, str(exc), line) from None
    return out


def _table(path: Path, names: Sequence[str], values: np.ndarray, line: int | None) -> FileTable:
    units = _units_of(path, names, line)
    data: dict[str, np.ndarray] = {}
    sources: dict[str, str] = {}
    for k, u in enumerate(units):
        if u is None:
            continue
        if u.column in data:
            raise _fail(path, f"has two {u.quantity} columns ({sources[u.column]}, {u.name})", line)
        data[u.column] = values[:, k] * u.factor
        sources[u.column] = u.name
    return FileTable(path, data, sources, header_line=line)


# --- TDMS -------------------------------------------------------------------------------------

def read_tdms(path: Path) -> FileTable:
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
    if schema.TIME not in data:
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

def read_file(path: Path, columns: Sequence[str] | None = None) -> FileTable:
    if path.suffix.lower() in TDMS_SUFFIXES:
        return read_tdms(path)
    if columns:
        return read_columns(path, columns)
    return read_csv(path)


def _line_of_row(table: FileTable, row: int, has_header: bool) -> int | None:
    """Best-effort source line of a data row (text files only)."""
    if table.path.suffix.lower() in TDMS_SUFFIXES:
        return None
    lines = _data_lines(table.path)
    k = row + (1 if has_header else 0)
    return lines[k][0] if k < len(lines) else None


def _check_table(table: FileTable, has_header: bool) -> float:
    """Required columns present, time strictly increasing; returns the median interval."""
    path, data = table.path, table.data
    for col, hint in ((schema.TIME, "time_s"), (schema.DISPLACEMENT, "displacement_mm or _m"),
                      (schema.FORCE, "force_N or force_kN")):
        if col not in data:
            raise _fail(path, f"lacks a {col.split('_')[0]} column ({hint})", table.header_line)
    t = data[schema.TIME]
    if len(t) < 3:
        raise _fail(path, f"has only {len(t)} sample(s)")
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        row = int(bad[0]) + 1
        raise _fail(path, f"time is not strictly increasing ({t[row - 1]:g} s then {t[row]:g} s)",
                    _line_of_row(table, row, has_header))
    return float(np.round(np.median(np.diff(t)), 12))


def _check_current(table: FileTable, has_header: bool, source: str) -> None:
    """A current beyond what a damper coil carries is a unit mistake (mA) or garbage."""
    cur = table.data[schema.CURRENT]
    bad = np.flatnonzero(np.abs(cur) > schema.MAX_CURRENT_A)
    if bad.size:
        row = int(bad[0])
        raise _fail(table.path, f"current {cur[row]:g} A (from {source}) is beyond the "
                                f"±{schema.MAX_CURRENT_A:g} A a damper coil carries; is the "
                                "column in mA?", _line_of_row(table, row, has_header)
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


def import_files(paths: Sequence[str | os.PathLike], out: str | os.PathLike, *,
                 columns: Sequence[str] | str | None = None, current_A: float | None = None,
                 current_from_name: bool = False, metadata: dict | None = None,
                 overwrite: bool = False) -> Session:
    """Import files into one session at `out` (one segment per file, in the given order).

    Current per file: its `current_A` column if present; else the file name
    (`current_from_name`); else `current_A`. Amplitude and frequency read from the name also go
    into the segment metadata when the name carries them.
    """
    if not paths:
        raise ImportFileError("no input files given")
    if isinstance(columns, str):
        columns = [c.strip() for c in columns.split(",") if c.strip()]
    out = Path(out)
    if out.exists() and not overwrite:
        raise ImportFileError(f"{out} already exists; choose another --out or remove it")
    frames, segments = [], []
    next_start = 0.0
    for k, p in enumerate(Path(p) for p in paths):
        if not p.is_file():
            raise ImportFileError(f"{p}: no such file")
        table = read_file(p, columns)
        has_header = not columns
        dt = _check_table(table, has_header)
        if schema.VELOCITY not in table.data:
            _derive_velocity(table)
        named = conditions_from_name(p)
        n = len(table.data[schema.TIME])
        if schema.CURRENT in table.data:
            current_source = f"column {table.sources[schema.CURRENT]}"
        elif current_from_name:
            if "current_A" not in named:
                raise _fail(p, "name carries no current (expected e.g. 10mm1Hz0x5A.txt)")
            table.data[schema.CURRENT] = np.full(n, named["current_A"])
            current_source = "file name"
        elif current_A is not None:
            table.data[schema.CURRENT] = np.full(n, float(current_A))
            current_source = "--current"
        else:
            raise _fail(p, "has no current column; give --current A or --current-from-name")
        _check_current(table, has_header, current_source)
        t = table.data[schema.TIME]
        offset = next_start - t[0]
        frame = pd.DataFrame({col: table.data[col] for col in table.data})
        frame[schema.TIME] = t + offset
        frame[schema.SEGMENT] = np.int32(k)
        frames.append(frame)
        seg = {
            "segment": k, "file": p.name, "source_path": str(p.resolve()),
            "current_A": float(np.median(table.data[schema.CURRENT])),
            "current_source": current_source,
            "frequency_Hz": named.get("frequency_Hz"), "amplitude_m": named.get("amplitude_m"),
            "start_s": float(frame[schema.TIME].iloc[0]), "stop_s": float(frame[schema.TIME].iloc[-1]),
            "n_samples": n, "sample_interval_s": dt, "time_offset_s": float(offset),
            "velocity": "derived (Savitzky-Golay)" if table.velocity_derived else "measured",
            "columns": dict(table.sources),
        }
        segments.append(seg)
        next_start = float(frame[schema.TIME].iloc[-1]) + dt
    samples = pd.concat(frames, ignore_index=True)
    order = [c for c in schema.DTYPES if c in samples.columns]
    samples = samples[order]
    rates = sorted({round(1.0 / s["sample_interval_s"], 6) for s in segments})
    meta = {
        "source": "import", "protocol": None, "sample_rate_Hz": rates[0] if len(rates) == 1 else None,
        "sample_rates_Hz": rates,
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
    if meta["sample_rate_Hz"] is None:
        meta["sample_rate_Hz"] = max(rates)
    try:
        return write_session(out, samples, meta, overwrite=overwrite)
    except SessionError as exc:
        raise ImportFileError(str(exc)) from None
