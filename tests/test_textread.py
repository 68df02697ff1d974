"""Streaming text tables: exact values, comments / BOM / blank lines, and every importer error as
one line that starts with the path and names the line."""
from __future__ import annotations

import numpy as np
import pytest

import sessions.textread as textread
from sessions.textread import TextTableError, read_csv_table, read_whitespace_table

NAMES4 = ["time_s", "displacement_mm", "velocity_mm_s", "force_N"]


def _write(tmp_path, content, name="in.txt"):
    path = tmp_path / name
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content, encoding="utf-8")
    return path


def _error(read, path, *args) -> str:
    with pytest.raises(TextTableError) as info:
        read(path, *args)
    msg = str(info.value)
    assert msg.startswith(str(path)) and "\n" not in msg, msg
    return msg


def test_values_are_read_exactly(tmp_path):
    rng = np.random.default_rng(3)
    x = rng.standard_normal((500, 3)) * 10.0 ** rng.integers(-12, 12, (500, 3))
    lines = ["a,b,c"] + [",".join(repr(float(v)) for v in row) for row in x]
    table = read_csv_table(_write(tmp_path, "\n".join(lines) + "\n", "x.csv"))
    assert table.names == ["a", "b", "c"] and table.header_line == 1
    assert table.values.dtype == np.float64 and table.values.flags["C_CONTIGUOUS"]
    assert table.values.shape == (500, 3)
    assert np.array_equal(table.values, x)                       # bit for bit
    text = "\n".join(" \t ".join(f"{v:.6f}" for v in row) for row in x[:, :2] / 1e6) + "\n"
    table = read_whitespace_table(_write(tmp_path, text), ["p", "q"])
    expected = np.array([[float(f"{v:.6f}") for v in row] for row in x[:, :2] / 1e6])
    assert np.array_equal(table.values, expected) and table.header_line is None


def test_comments_bom_blank_lines_and_line_numbers(tmp_path):
    content = ("\ufeff# exported by the rig\n\n  # indented comment\ntime_s, force_N \n1,2\n"
               "   # between rows\n\n3,4 # trailing note\n\t\n5,6\r\n7,8\n")
    table = read_csv_table(_write(tmp_path, content, "c.csv"))
    assert table.names == ["time_s", "force_N"]
    assert table.header_line == 4
    assert table.values.tolist() == [[1, 2], [3, 4], [5, 6], [7, 8]]
    assert [table.line_of_row(k) for k in range(4)] == [5, 8, 10, 11]
    assert table.line_of_row(4) is None and table.line_of_row(-1) is None
    ws = read_whitespace_table(_write(tmp_path, "\ufeff# c\n  1  2\n\n  # c\n\t3\t4 # x\n"), ["a", "b"])
    assert ws.values.tolist() == [[1, 2], [3, 4]]
    assert [ws.line_of_row(k) for k in range(2)] == [2, 5]


def test_comments_cut_across_read_blocks(tmp_path, monkeypatch):
    monkeypatch.setattr(textread, "_BLOCK", 7)                    # every comment straddles blocks
    lines = ["a,b"] + [f"{k},{2 * k}   # note {k} with, commas" for k in range(40)]
    table = read_csv_table(_write(tmp_path, "\n".join(lines)))   # no newline at the end either
    assert table.values[:, 1].tolist() == [2 * k for k in range(40)]


def test_mixed_line_endings_grow_the_array(tmp_path):
    table = read_csv_table(_write(tmp_path, b"a,b\n1,2\r3,4\r5,6\r7,8\n9,10"))
    assert table.values.tolist() == [[1, 2], [3, 4], [5, 6], [7, 8], [9, 10]]
    assert table.values.flags["C_CONTIGUOUS"]


CSV_ERRORS = [
    (b"\xff\xfe\x00\x81 not text", "is not a text file (not UTF-8); TDMS files need the .tdms suffix",
     None),
    ("", "is empty", None),
    ("# only a comment\n\n   \n", "is empty", None),
    ("\n0,1,2,3\n0.001,1,2,3\n", "has no header; give the column names with --columns", 2),
    ("0 1 2 3\n0.001 1 2 3\n", "has no header; give the column names with --columns "
                               "(e.g. time_s,displacement_mm", 1),
    ("# c\ntime_s;force_N\n0;1\n", "uses ';' as delimiter; expected ','", 2),
    ("time_s\tforce_N\n0\t1\n", "uses '\\t' as delimiter; expected ','", 1),
    ("force_N\n1\n", "header is not comma-separated", 1),
    ("# c\n\ntime_s,force_N\n# no rows\n\n", "has a header but no data rows", 3),
    ("a,b,c,d\n0,1,2,3\n\n0,1,2\n", "has 3 field(s), expected 4", 4),
    ("a,b,c,d\n0,1,2,3\n0,1,2,3,4\n", "has 5 field(s), expected 4", 3),
    ("a,b\n0,1\n# c\n1,abc\n", "value 'abc' is not a number", 4),
    ("a,b\n0,1\n1,NA\n", "value 'NA' is not a number", 3),
    ("a,b\n0,1\n1,\"2\"\n", "value '\"2\"' is not a number", 3),
    ("a,b\n0,1\n1,1_0\n", "value '1_0' is not a number", 3),
    ("a,b\n0,1\n1,,\n", "has an empty field (NaN row)", 3),
    ("a,b\n0,1\n1, \n", "has an empty field (NaN row)", 3),
    ("a,b\n0,1\n1,nan\n", "has a missing or non-finite value (NaN row)", 3),
    ("a,b\n0,1\n1,-inf\n", "has a missing or non-finite value (NaN row)", 3),
]


@pytest.mark.parametrize("content, words, line", CSV_ERRORS)
def test_csv_errors(tmp_path, content, words, line):
    path = _write(tmp_path, content)
    msg = _error(read_csv_table, path)
    where = f"{path}: " if line is None else f"{path}, line {line}: "
    assert msg.startswith(where + words), msg


WS_ERRORS = [
    ("", "is empty", None),
    ("0,1,2,3\n0.001,1,2,3\n", "uses ',' or ';' as delimiter; --columns expects whitespace-separated "
                               "numbers (a CSV needs a header instead of --columns)", 1),
    ("# c\ntime_s displacement_mm velocity_mm_s force_N\n0 1 2 3\n",
     "starts with a header line; drop --columns to read it as a header", 2),
    ("0 1 2 3\n0.001 1 2\n", "has 3 field(s), expected 4", 2),
    ("0 1 2\n0.001 1 2\n", "has 3 field(s), expected 4", 1),
    ("0 1 2 3\n\n0.001 1 2 3 4\n", "has 5 field(s), expected 4", 3),
    ("0 1 2 3\n0.001 1 nan 3\n0.002 1 2 3\n", "has a missing or non-finite value (NaN row)", 2),
    ("nan 1 2 3\n", "has a missing or non-finite value (NaN row)", 1),
    ("0 1 2 3\n0.001 1 x 3\n", "value 'x' is not a number", 2),
]


@pytest.mark.parametrize("content, words, line", WS_ERRORS)
def test_whitespace_errors(tmp_path, content, words, line):
    path = _write(tmp_path, content)
    msg = _error(read_whitespace_table, path, NAMES4)
    where = f"{path}: " if line is None else f"{path}, line {line}: "
    assert msg.startswith(where + words), msg


def test_unreadable_paths(tmp_path):
    folder = tmp_path / "folder.csv"
    folder.mkdir()
    assert "cannot be read (" in _error(read_csv_table, folder)
    assert "cannot be read (" in _error(read_whitespace_table, folder, NAMES4)
    assert "cannot be read (" in _error(read_csv_table, tmp_path / "missing.csv")


def test_not_utf8_after_the_first_lines(tmp_path):
    path = _write(tmp_path, b"a,b\n" + b"1,2\n" * 5000 + b"3,\xff\n")
    assert "is not a text file (not UTF-8)" in _error(read_csv_table, path)


@pytest.mark.parametrize("bad, words", [
    ("7,8,9", "has 3 field(s), expected 2"),
    ("7", "has 1 field(s), expected 2"),
    ("7,x", "value 'x' is not a number"),
    ("7,", "has an empty field (NaN row)"),
    ("7,inf", "has a missing or non-finite value (NaN row)"),
])
def test_errors_beyond_the_first_chunks_name_their_line(tmp_path, monkeypatch, bad, words):
    monkeypatch.setattr(textread, "CHUNK_ROWS", 7)
    lines = ["# header follows", "a,b"]
    for k in range(60):
        lines += [f"{k},{k}"] + (["# every fifth row a comment", ""] if k % 5 == 0 else [])
    lines.insert(77, bad)                                         # file line 78
    path = _write(tmp_path, "\n".join(lines) + "\n")
    assert _error(read_csv_table, path).startswith(f"{path}, line 78: {words}")
    good = _write(tmp_path, "\n".join(lines[:77] + lines[78:]) + "\n", "good.csv")
    table = read_csv_table(good)
    assert table.values[:, 0].tolist() == list(range(60))
    assert table.line_of_row(59) == len(lines) - 1


def test_whitespace_error_beyond_the_first_chunks(tmp_path, monkeypatch):
    monkeypatch.setattr(textread, "CHUNK_ROWS", 4)
    rows = [f"{k} {k} {k} {k}" for k in range(30)]
    rows[21] = "21 21 21"
    path = _write(tmp_path, "# c\n" + "\n".join(rows) + "\n")
    assert _error(read_whitespace_table, path, NAMES4).startswith(f"{path}, line 23: has 3 field(s)")
