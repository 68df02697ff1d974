"""Streaming reader for numeric text tables: a CSV with a header of column names, or headerless
whitespace-separated numbers with names given by the caller.

    table = read_csv_table(path)                       # names from the header line
    table = read_whitespace_table(path, ["time_s", "displacement_mm", "force_N"])
    table.values                                       # float64, shape (n_rows, n_cols)
    table.line_of_row(1203)                            # 1-based line of that data row in the file

The numbers are parsed by pandas' C reader in chunks straight into one preallocated float64 array
(sized from a count of the file's lines), so the peak memory is about the size of the final array
plus one chunk. Blank lines and comments (from '#' to the end of the line, also after numbers)
are skipped, as is a UTF-8 byte-order mark. Nothing is checked line by line while the file reads
well: only when pandas rejects a chunk, or a chunk holds a missing or non-finite value, is the
file scanned again in Python to name the first offending line. Every problem is a
`TextTableError` of one line that starts with the path (and the line where there is one).
"""
from __future__ import annotations

import csv
import io
import itertools
import math
import re
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

#: Rows per chunk handed over by pandas (measured: 2**18 is within a few % of the fastest and keeps
#: the chunk's own memory near 10 MB for 5 columns).
CHUNK_ROWS = 1 << 18
_BLOCK = 1 << 22                     # bytes per read of the raw file
_COMMENT = re.compile(rb"#[^\r\n]*")
_BLANK_START = frozenset(" \t\n\r\v\f")
_NOT_UTF8 = "is not a text file (not UTF-8); TDMS files need the .tdms suffix"


class TextTableError(ValueError):
    """One line naming the file (and line) that cannot be read as a numeric table."""


@dataclass
class TextTable:
    """A numeric table read from a text file.

    `values` is one float64 array of shape (n_rows, n_cols), C-contiguous (row-major), columns in
    the order of `names`. `header_line` is the 1-based line of the header (None when headerless).
    """

    names: list[str]
    values: np.ndarray
    header_line: int | None
    path: Path | None = None
    delimiter: str | None = field(default=None, repr=False)     # ',' or None for whitespace

    @property
    def n_rows(self) -> int:
        return int(self.values.shape[0])

    def line_of_row(self, row: int) -> int | None:
        """The 1-based file line of data row `row` (0-based), found by re-scanning the file; None
        when the row does not exist or the file can no longer be read."""
        if self.path is None or not 0 <= row < self.n_rows:
            return None
        try:
            found = next(itertools.islice(_data_lines(self.path, self.header_line or 0), row, None),
                         None)
        except (OSError, UnicodeDecodeError):
            return None
        return None if found is None else found[0]


def _fail(path: Path, message: str, line: int | None = None) -> TextTableError:
    where = f"{path}" if line is None else f"{path}, line {line}"
    return TextTableError(f"{where}: {message}")


# --- scanning the file in Python (header, and diagnosis when pandas reports a problem) --------

def _data_lines(path: Path, after: int = 0) -> Iterator[tuple[int, str]]:
    """(1-based line number, text without comment) of every line after line `after` that holds
    anything but a comment or blank space. Raises OSError / UnicodeDecodeError."""
    with open(path, encoding="utf-8-sig", newline=None) as f:
        for lineno, line in enumerate(itertools.islice(f, after, None), start=after + 1):
            if "#" in line:
                line = line.partition("#")[0]
            elif line[:1] not in _BLANK_START:       # a number (or junk): data, no need to strip
                yield lineno, line.rstrip("\n")
                continue
            if line.strip():
                yield lineno, line.rstrip("\n")


def _first_line(path: Path) -> tuple[int, str]:
    try:
        first = next(_data_lines(path), None)
    except UnicodeDecodeError:
        raise _fail(path, _NOT_UTF8) from None
    except OSError as exc:
        raise _fail(path, f"cannot be read ({exc.strerror or exc})") from None
    if first is None:
        raise _fail(path, "is empty")
    return first


def _number(text: str) -> float | None:
    """The value of a field as pandas reads it; None when it is not a number."""
    if "_" in text:                      # float() accepts '1_000', pandas does not
        return None
    try:
        return float(text)
    except ValueError:
        return None


def _all_numbers(fields: Sequence[str]) -> bool:
    return bool(fields) and all(_number(f) is not None for f in fields)


def _line_problem(text: str, n_cols: int, csv_file: bool) -> str | None:
    """What is wrong with one data line, in the order the importer has always checked."""
    fields = text.split(",") if csv_file else text.split()
    try:                                     # the common case first: a good line
        if (len(fields) == n_cols and "_" not in text
                and all(map(math.isfinite, map(float, fields)))):
            return None
    except ValueError:
        pass
    if csv_file and any(not f.strip() for f in fields):
        return "has an empty field (NaN row)"
    if len(fields) != n_cols:
        return f"has {len(fields)} field(s), expected {n_cols}"
    values = []
    for f in fields:
        v = _number(f)
        if v is None:
            return f"value {f.strip()!r} is not a number"
        values.append(v)
    if not all(map(math.isfinite, values)):
        return "has a missing or non-finite value (NaN row)"
    return None


def _diagnose(path: Path, after: int, n_cols: int, csv_file: bool, from_row: int,
              detail: str) -> TextTableError:
    """The error for the first bad data line at or after data row `from_row` (pandas has already
    read the rows before it without complaint)."""
    try:
        for lineno, text in itertools.islice(_data_lines(path, after), from_row, None):
            problem = _line_problem(text, n_cols, csv_file)
            if problem:
                return _fail(path, problem, lineno)
    except UnicodeDecodeError:
        return _fail(path, _NOT_UTF8)
    except OSError as exc:
        return _fail(path, f"cannot be read ({exc.strerror or exc})")
    detail = detail.strip().splitlines()[-1] if detail.strip() else "unknown reason"
    return _fail(path, f"cannot be read as a table of numbers ({detail})")


# --- the fast path ----------------------------------------------------------------------------

class _Uncommented(io.RawIOBase):
    """The file's bytes with every comment ('#' to the end of the line) blanked out, so that an
    indented comment line becomes a blank line (pandas' own `comment` keeps its indentation as a
    row). Blocks without '#' pass through untouched."""

    def __init__(self, raw: io.BufferedReader):
        self._raw = raw
        self._pending = memoryview(b"")
        self._carry = b""

    def readable(self) -> bool:
        return True

    def readinto(self, buffer) -> int:
        while not len(self._pending):
            block = self._raw.read(_BLOCK)
            final = not block
            block, self._carry = self._carry + block, b""
            if not block:
                return 0
            if b"#" in block:
                if not final:            # keep the unfinished last line for the next block,
                    cut = max(block.rfind(b"\n"), block.rfind(b"\r")) + 1  # so no comment is split
                    block, self._carry = block[:cut], block[cut:]
                block = _COMMENT.sub(b"", block)
            self._pending = memoryview(block)
        n = min(len(buffer), len(self._pending))
        buffer[:n] = self._pending[:n]
        self._pending = self._pending[n:]
        return n


def _count_lines(path: Path) -> int:
    """An upper bound on the number of lines in the file."""
    nl = cr = 0
    with open(path, "rb") as f:
        while block := f.read(_BLOCK):
            nl += block.count(b"\n")
            if not nl:
                cr += block.count(b"\r")
    return max(nl, cr) + 1


def _read_numbers(path: Path, skip_lines: int, n_cols: int, csv_file: bool) -> np.ndarray:
    """All data rows after line `skip_lines` as a (n_rows, n_cols) float64 array."""
    try:
        capacity = max(_count_lines(path) - skip_lines, 1)
    except OSError as exc:
        raise _fail(path, f"cannot be read ({exc.strerror or exc})") from None
    out = np.empty((capacity, n_cols), dtype=np.float64)
    n = 0
    bad: str | None = None                    # pandas' complaint, "" for a chunk we reject
    try:
        with open(path, "rb") as raw, pd.read_csv(
                io.BufferedReader(_Uncommented(raw), buffer_size=1 << 20),
                sep="," if csv_file else r"\s+", header=None, skiprows=skip_lines,
                dtype=np.float64, comment="#", skip_blank_lines=True, quoting=csv.QUOTE_NONE,
                engine="c", encoding="utf-8", chunksize=CHUNK_ROWS) as reader:
            for chunk in reader:
                if chunk.shape[1] != n_cols:
                    bad = ""
                    break
                block = chunk.to_numpy(dtype=np.float64, copy=False)
                finite = np.isfinite(block).all(axis=1)
                if not finite.all():
                    n += int(np.argmin(finite))
                    bad = ""
                    break
                m = len(block)
                if n + m > capacity:                          # only with unusual line endings
                    capacity = max(2 * capacity, n + m)
                    out.resize((capacity, n_cols), refcheck=False)
                out[n:n + m] = block
                n += m
    except pd.errors.EmptyDataError:
        pass                                                  # nothing after the header
    except UnicodeDecodeError:
        raise _fail(path, _NOT_UTF8) from None
    except OSError as exc:
        raise _fail(path, f"cannot be read ({exc.strerror or exc})") from None
    except ValueError as exc:                                 # pandas' ParserError is one
        bad = str(exc)
    if bad is not None:
        raise _diagnose(path, skip_lines, n_cols, csv_file, n, bad)
    out.resize((n, n_cols), refcheck=False)                   # shrinks in place
    return out


# --- public -----------------------------------------------------------------------------------

def _delimiter(header: str) -> str | None:
    for d in (",", ";", "\t"):
        if d in header:
            return d
    return None


def read_csv_table(path: str | Path) -> TextTable:
    """A comma-separated table whose first line (after comments and blank lines) names the
    columns."""
    path = Path(path)
    header_no, header = _first_line(path)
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
    values = _read_numbers(path, header_no, len(names), csv_file=True)
    if not len(values):
        raise _fail(path, "has a header but no data rows", header_no)
    return TextTable(names, values, header_no, path, ",")


def read_whitespace_table(path: str | Path, names: Sequence[str]) -> TextTable:
    """Headerless numbers separated by any run of spaces or tabs, one column per name."""
    path = Path(path)
    names = list(names)
    if not names:
        raise ValueError("read_whitespace_table needs at least one column name")
    first_no, first = _first_line(path)
    if "," in first or ";" in first:
        raise _fail(path, "uses ',' or ';' as delimiter; --columns expects whitespace-separated "
                          "numbers (a CSV needs a header instead of --columns)", first_no)
    fields = first.split()
    if not _all_numbers(fields) and not any(f.lower() == "nan" for f in fields):
        raise _fail(path, "starts with a header line; drop --columns to read it as a header",
                    first_no)
    values = _read_numbers(path, 0, len(names), csv_file=False)
    if not len(values):
        raise _fail(path, "is empty")
    return TextTable(names, values, None, path, None)
