"""Recorded data stays as recorded: output paths checked before any work, `recover` never
shrinks or replaces a session, one malformed session hides no other, short sessions refused.

Every case runs the real command line (`workbench.cli.main`) and checks the exit code 2, a
single stderr line without a traceback, and the session's files byte for byte (SHA-256 of
every file before and after). The property test tries 120 malformed metadata files
(hypothesis, `max_examples=120`).
"""
from __future__ import annotations

import hashlib
import json
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from benchmarks.fit_scaling import cycle_starts_quadratic
from fits.estimation import data as fd
from sessions.live import LiveWriter, read_chunk
from sessions.store import write_session
from workbench.cli import main

pytestmark = pytest.mark.xdist_group("sessions")


# --- helpers ------------------------------------------------------------------------------------

def samples(n=3000, rate=1000.0, segments=2):
    t = np.arange(n) / rate
    v = 0.02 * np.pi * np.cos(2 * np.pi * t)
    return pd.DataFrame({"time_s": t, "displacement_m": 0.01 * np.sin(2 * np.pi * t),
                         "velocity_m_s": v, "force_N": 800 * np.tanh(v / 0.01) + 300 * v,
                         "current_A": np.repeat(np.linspace(0, 1, segments), n // segments),
                         "segment": np.repeat(np.arange(segments), n // segments)})


def digest(folder: Path) -> dict[str, str]:
    """SHA-256 of every file under `folder`, by relative path (new or lost files show too)."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def refused(capsys, argv, *words) -> str:
    """Run the CLI; assert exit 2 and one stderr line holding `words`; return the line."""
    rc = main([str(a) for a in argv])
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert rc == 2, (rc, err)
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith("workbench "), err
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


def block(k0, n, segment, rate=1000.0):
    t = (k0 + np.arange(n)) / rate
    return {"time_s": t, "displacement_m": 0.01 * np.sin(2 * np.pi * t),
            "velocity_m_s": 0.02 * np.pi * np.cos(2 * np.pi * t), "force_N": np.cos(t),
            "current_A": np.full(n, 0.1 * segment), "command_A": np.full(n, 0.1 * segment),
            "segment": np.full(n, segment, dtype=np.int32)}


def live_session(path, segments=3, rows=7000, batch=1000, close=False):
    """A writer's folder: one chunk per segment, one record batch per `batch` rows."""
    w = LiveWriter(path, {"sample_rate_Hz": 1000.0, "operator": "kim"}, fsync=False,
                   flush_interval_s=1e9, max_buffer_s=1e9)
    k = 0
    for s in range(segments):
        w.begin_segment({"segment": s, "current_A": 0.1 * s})
        for _ in range(rows // batch):
            w.append(block(k, batch, s))
            w.flush()
            k += batch
        w.end_segment({"segment": s})
    if close:
        return w.close()
    w.abandon()
    return w


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    root = tmp_path_factory.mktemp("integrity")
    write_session(root / "S", samples(), {"source": "test", "operator": "ana"})
    spencer_fit = root / "fit.json"
    from fits.spencer.parameters import sim_rig_damper
    levels = [{"current_A": c, "params": sim_rig_damper().at(c).to_dict()} for c in (0.0, 1.0)]
    spencer_fit.write_text(json.dumps({"format": "damper-workbench-fit/1", "mode": "per_level",
                                       "levels": levels, "effects": {}}))
    return root


@pytest.fixture
def S(base, tmp_path):
    """A fresh copy of the small session, and the digest of its files."""
    shutil.copytree(base / "S", tmp_path / "S")
    shutil.copy(base / "fit.json", tmp_path / "fit.json")
    return tmp_path / "S", digest(tmp_path / "S")


# --- 2. outputs never go into a session folder ----------------------------------------------------

@pytest.mark.parametrize("argv", [
    ["fit", "{S}", "--out", "{S}/samples.parquet"],
    ["fit", "{S}", "--out", "{S}/metadata.json"],
    ["fit", "{S}", "--out", "{S}/fit.json", "--json"],
    ["fit", "{S}", "--out", "{S}"],
    ["plot", "{S}", "--fit", "{fit}", "--out", "{S}"],
    ["plot", "{S}", "--fit", "{fit}", "--out", "{S}/plots"],
    ["diagnose", "{S}", "--report", "{S}/report"],
    ["diagnose", "{S}", "--fit", "{fit}", "--report", "{S}"],
    ["simulate", "--damper", "{fit}", "--out", "{S}/ride"],
    ["simulate", "--table4", "--out", "{S}"],
    ["import", "{csv}", "--out", "{S}/imported"],
    ["demo", "--out", "{S}"],
    ["demo", "--out", "{S}/demo"],
])
def test_no_output_inside_a_session(S, capsys, no_work, argv):
    folder, before = S
    csv = folder.parent / "m.csv"
    csv.write_text("time_s,displacement_mm,force_N,current_A\n0,0,1,0\n0.001,0.1,2,0\n"
                   "0.002,0.2,3,0\n")
    args = [a.format(S=folder, fit=folder.parent / "fit.json", csv=csv) for a in argv]
    line = refused(capsys, args, "session folder", str(folder.resolve()))
    assert "\n" not in line
    assert digest(folder) == before


def test_symlinked_session_file_is_refused(S, capsys, no_work):
    folder, before = S
    link = folder.parent / "alias.parquet"
    link.symlink_to(folder / "samples.parquet")
    refused(capsys, ["fit", folder, "--out", link], "session folder")
    assert digest(folder) == before


def test_unwritable_outputs_refused_before_work(S, capsys, no_work):
    folder, before = S
    blocker = folder.parent / "a-file"
    blocker.write_text("x")
    refused(capsys, ["fit", folder, "--out", blocker / "fit.json"], "is a file, not a folder")
    refused(capsys, ["plot", folder, "--fit", folder.parent / "fit.json", "--out", blocker],
            "is not a folder")
    refused(capsys, ["fit", folder, "--out", folder.parent], "is a folder")
    sys_dir = Path("/sys")
    probe_ok = True
    try:
        tempfile.TemporaryFile(dir=sys_dir).close()
    except OSError:
        probe_ok = False
    if sys_dir.is_dir() and not probe_ok:       # a read-only place even for root
        refused(capsys, ["fit", folder, "--out", sys_dir / "fit.json"], "cannot write")
        refused(capsys, ["diagnose", folder, "--report", sys_dir / "rep"], "cannot write")
        refused(capsys, ["simulate", "--out", sys_dir / "ride"], "cannot write")
    assert digest(folder) == before
    assert not any(p.name.startswith(".workbench-write-test") for p in folder.parent.iterdir())


def test_evaluate_with_a_bad_fit_leaves_the_session(S, capsys):
    folder, before = S
    bad = folder.parent / "bad.json"
    data = json.loads((folder.parent / "fit.json").read_text())
    data["levels"][1]["params"]["c0"] = float("nan")
    bad.write_text(json.dumps(data))
    refused(capsys, ["evaluate", folder, "--fit", bad], "level 2 (1 A)", "c0")
    assert digest(folder) == before


def test_writers_refuse_a_session_inside_a_session(S):
    import sessions

    folder, before = S
    with pytest.raises(sessions.SessionError, match="inside the session folder"):
        write_session(folder / "inner", samples(), {})
    with pytest.raises(sessions.SessionError, match="inside the session folder"):
        LiveWriter(folder / "inner", {})
    assert digest(folder) == before


# --- 3. recover never loses samples ---------------------------------------------------------------

def test_recover_leaves_a_complete_session_with_a_leftover_live_folder(tmp_path, capsys):
    full = tmp_path / "full"
    live_session(full, close=True)                     # 21000 samples, complete
    live_session(tmp_path / "frag", segments=1, rows=2000)
    shutil.copytree(tmp_path / "frag" / "live", full / "live")   # the kill during clean-up
    before = digest(full)
    refused(capsys, ["sessions", "recover", full], "already complete", "21000 samples",
            "2000 readable", "nothing was changed")
    assert digest(full) == before
    assert main(["sessions", "list", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    row = next(r for r in out.splitlines() if r.startswith(str(full) + "\t"))
    assert "needs recover" not in row and "leftover live/" in row
    assert main(["sessions", "show", str(full)]) == 0
    assert "21000 rows" in capsys.readouterr().out


def test_recover_never_writes_fewer_samples_than_the_parquet_holds(tmp_path, capsys):
    """A kill after samples.parquet was replaced but before metadata said so; chunks then lost."""
    s = tmp_path / "s"
    live_session(s)
    keep = tmp_path / "keep"
    shutil.copytree(s / "live", keep)
    live_session(tmp_path / "t", close=True)
    shutil.copy(tmp_path / "t" / "samples.parquet", s / "samples.parquet")   # 21000 rows
    (s / "live" / "chunk-000002.arrows").unlink()                            # 14000 left
    before = digest(s)
    refused(capsys, ["sessions", "recover", s], "21000", "14000", "nothing was changed")
    assert digest(s) == before
    # with every chunk back the same recovery goes through and keeps all 21000
    shutil.copy(keep / "chunk-000002.arrows", s / "live")
    assert main(["sessions", "recover", str(s)]) == 0
    assert "recovered 21000 samples" in capsys.readouterr().out


def _message_starts(chunk: Path) -> list[int]:
    import pyarrow as pa

    buf = pa.py_buffer(chunk.read_bytes())
    reader, starts = pa.BufferReader(buf), []
    while reader.tell() < buf.size:
        starts.append(reader.tell())
        try:
            pa.ipc.read_message(reader)
        except EOFError:
            break
    return starts


def _corrupt(chunk: Path, start: int, stop: int) -> bytes:
    data = bytearray(chunk.read_bytes())
    data[start:stop] = b"\0" * (stop - start)
    chunk.write_bytes(bytes(data))
    return bytes(data)


def test_damaged_schema_of_a_middle_chunk_loses_no_segment(tmp_path, capsys):
    s = tmp_path / "s"
    live_session(s)
    chunk = s / "live" / "chunk-000001.arrows"
    assert read_chunk(chunk)[0] and sum(b.num_rows for b in read_chunk(chunk)[0]) == 7000
    damaged = _corrupt(chunk, 0, 200)                  # the stream's schema message
    assert main(["sessions", "recover", str(s)]) == 0
    out = capsys.readouterr().out
    assert "recovered 21000 samples, 3 segment(s)" in out and "damaged" in out
    m = json.loads((s / "metadata.json").read_text())
    assert [g["n_samples"] for g in m["segments"]] == [7000, 7000, 7000]
    assert (s / "damaged" / "chunk-000001.arrows").read_bytes() == damaged    # kept as it was
    np.testing.assert_array_equal(pd.read_parquet(s / "samples.parquet")["time_s"],
                                  np.arange(21000) / 1000.0)


def test_damaged_batch_inside_a_chunk_drops_only_that_batch(tmp_path, capsys):
    s = tmp_path / "s"
    live_session(s)
    chunk = s / "live" / "chunk-000001.arrows"
    starts = _message_starts(chunk)                    # schema, 7 batches, end marker
    assert len(starts) == 9
    damaged = _corrupt(chunk, starts[4], starts[4] + 64)     # the header of the 4th batch
    assert main(["sessions", "recover", str(s)]) == 0
    out = capsys.readouterr().out
    assert "recovered 20000 samples, 3 segment(s)" in out      # 6 of its 7 batches, not 3
    t = pd.read_parquet(s / "samples.parquet")["time_s"].to_numpy()
    np.testing.assert_array_equal(t, np.r_[np.arange(10000), np.arange(11000, 21000)] / 1000.0)
    assert (s / "damaged" / "chunk-000001.arrows").read_bytes() == damaged
    m = json.loads((s / "metadata.json").read_text())
    assert m["damaged_chunks"] and any(e["kind"] == "damaged_chunks" for e in m["events"])
    assert main(["sessions", "show", str(s)]) == 0 and "damaged" in capsys.readouterr().out


def test_killed_before_the_first_sample_recovers_to_an_empty_session(tmp_path, capsys):
    s = tmp_path / "s"
    w = LiveWriter(s, {"sample_rate_Hz": 1000.0}, fsync=False)
    w.begin_segment({"segment": 0, "current_A": 0.5})
    w.event(0.0, "limit_force", "force limit during ramp")
    w.abandon()
    assert main(["sessions", "list", str(tmp_path)]) == 0
    assert "needs recover" in capsys.readouterr().out
    assert main(["sessions", "recover", str(s)]) == 0
    assert "recovered, 0 samples" in capsys.readouterr().out
    assert main(["sessions", "list", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "needs recover" not in out and "empty: no samples" in out
    m = json.loads((s / "metadata.json").read_text())
    assert m["status"] == "recovered" and m["n_samples"] == 0
    assert any(e["kind"] == "limit_force" for e in m["events"])        # the reason is kept
    assert len(pd.read_parquet(s / "samples.parquet")) == 0
    before = digest(s)
    refused(capsys, ["sessions", "recover", s], "nothing to recover")
    refused(capsys, ["fit", s], "holds no samples")
    refused(capsys, ["diagnose", s], "holds no samples")
    assert main(["sessions", "show", str(s)]) == 0 and "none" in capsys.readouterr().out
    assert digest(s) == before


# --- 6. malformed metadata, short sessions --------------------------------------------------------

def test_one_malformed_session_hides_no_other(S, capsys):
    folder, _ = S
    root = folder.parent
    shutil.copytree(folder, root / "bad")
    meta = json.loads((root / "bad" / "metadata.json").read_text())
    meta["segments"] = 5
    (root / "bad" / "metadata.json").write_text(json.dumps(meta))
    before = digest(root / "bad")
    assert main(["sessions", "list", str(root)]) == 0
    out = capsys.readouterr().out
    assert f"{root / 'bad'}\tunreadable: " in out and "'segments' must be a list" in out
    assert any(r.startswith(f"{folder}\t") and "complete" in r for r in out.splitlines())
    for argv in (["fit", root / "bad"], ["diagnose", root / "bad"],
                 ["sessions", "show", root / "bad"], ["evaluate", root / "bad", "--fit",
                                                       root / "fit.json"]):
        refused(capsys, argv, "'segments' must be a list")
    assert digest(root / "bad") == before


def test_diagnose_refuses_a_three_row_session_in_one_line(tmp_path, capsys, no_work):
    write_session(tmp_path / "s", samples(n=3, segments=1), {})
    before = digest(tmp_path / "s")
    refused(capsys, ["diagnose", tmp_path / "s"], "only 3 samples")
    write_session(tmp_path / "short", samples(n=250, segments=1), {})     # < 200 for training
    refused(capsys, ["diagnose", tmp_path / "short"], "too short to diagnose")
    assert digest(tmp_path / "s") == before


JUNK = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6),
                 st.floats(allow_nan=True, allow_infinity=True),
                 st.text(max_size=8), st.lists(st.integers(), max_size=2),
                 st.dictionaries(st.text(max_size=3), st.integers(), max_size=2))
TOP_KEYS = ["segments", "events", "session_id", "status", "source", "sample_rate_Hz",
            "n_samples", "channels", "result", "created_utc", "operator", "notes"]
SEG_KEYS = ["segment", "start_s", "stop_s", "settle_start_s", "settle_stop_s", "current_A",
            "frequency_Hz", "amplitude_m", "n_samples"]
EVENT_KEYS = ["time_s", "kind", "message"]


@st.composite
def malformed_metadata(draw):
    """A valid metadata object with one part replaced by junk or removed; or no object at all."""
    meta = {"session_id": "x", "status": "complete", "source": "test", "sample_rate_Hz": 1000.0,
            "n_samples": 10, "segments": [{"segment": 0, "start_s": 0.0, "stop_s": 0.009,
                                           "settle_start_s": 0.0, "settle_stop_s": 0.001,
                                           "current_A": 0.5}],
            "events": [{"time_s": 0.0, "kind": "note", "message": "m"}], "channels": {}}
    where = draw(st.sampled_from(["top", "segment", "event", "whole"]))
    if where == "whole":
        return draw(st.one_of(st.lists(st.integers(), max_size=2), st.integers(), st.text(),
                              st.just("{not json")))
    target, keys = {"top": (meta, TOP_KEYS), "segment": (meta["segments"][0], SEG_KEYS),
                    "event": (meta["events"][0], EVENT_KEYS)}[where]
    key = draw(st.sampled_from(keys))
    if draw(st.booleans()):
        target.pop(key, None)
    else:
        target[key] = draw(JUNK)
    return meta


@pytest.fixture(scope="module")
def meta_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("metadata")
    write_session(root / "good", samples(n=10, segments=1), {"source": "test"})
    return root


@pytest.fixture
def one_parser(monkeypatch):
    """The CLI's parser built once (20 ms a call) for the many calls of a property test."""
    import workbench.cli as cli

    parser = cli.build_parser()
    monkeypatch.setattr(cli, "build_parser", lambda: parser)


@settings(max_examples=120, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(meta=malformed_metadata())
def test_property_malformed_metadata_gives_one_line_and_changes_nothing(meta_root, one_parser,
                                                                        meta):
    """120 cases: list shows every folder, show/fit/diagnose never trace back, files unchanged."""
    import contextlib
    import io

    root, good, bad = meta_root, meta_root / "good", meta_root / "bad"
    shutil.rmtree(bad, ignore_errors=True)
    bad.mkdir()
    shutil.copy(good / "samples.parquet", bad / "samples.parquet")
    (bad / "metadata.json").write_text(meta if isinstance(meta, str) else json.dumps(meta))
    before = {p: digest(p) for p in (good, bad)}
    for argv, ok_codes in ((["sessions", "list", root], (0,)), (["sessions", "show", bad], (0, 2)),
                           (["fit", bad], (2,)), (["diagnose", bad], (2,))):
        err, out = io.StringIO(), io.StringIO()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
            rc = main([str(a) for a in argv])
        assert rc in ok_codes, (argv, rc, err.getvalue())
        assert "Traceback" not in err.getvalue()
        assert len(err.getvalue().strip().splitlines()) == (1 if rc == 2 else 0), err.getvalue()
        if argv[1] == "list":
            rows = out.getvalue().splitlines()
            assert sum(r.startswith(f"{good}\t") for r in rows) == 1
            assert sum(r.startswith(f"{bad}\t") for r in rows) == 1
    assert {p: digest(p) for p in before} == before


# --- 7. cycle_starts is linear and unchanged --------------------------------------------------------

def _signals():
    rng = np.random.default_rng(3)
    t = np.arange(20_000) / 1000.0
    yield np.sin(2 * np.pi * 2 * t) + rng.normal(0, 0.05, t.size)                 # clean stroke
    yield np.sin(2 * np.pi * 7 * t) + rng.normal(0, 0.6, t.size)                  # noisy
    yield rng.normal(size=5000)                                                    # pure noise
    yield np.round(rng.normal(size=5000))                                          # ties at 0
    v = np.sin(2 * np.pi * 3 * t)
    v[rng.random(t.size) < 0.05] = np.nan                                          # gaps
    yield v
    yield np.r_[np.full(100, -1.0), np.full(100, 1.0)]                              # one step
    yield np.zeros(10)
    yield np.array([])


def test_cycle_starts_same_result_as_the_old_algorithm():
    for k, v in enumerate(_signals()):
        np.testing.assert_array_equal(fd.cycle_starts(v), cycle_starts_quadratic(v), err_msg=k)
        np.testing.assert_array_equal(fd.cycle_starts(v, 0.3), cycle_starts_quadratic(v, 0.3))


def test_fit_preparation_masks_match_a_plain_reference():
    """group_levels/holdout/settle work per segment in one sort now; same answers as masks."""
    rng = np.random.default_rng(5)
    n = 4000
    t = np.cumsum(rng.uniform(0.5e-3, 1.5e-3, n))
    seg = rng.integers(0, 7, n)
    cur = (seg % 3) * 0.4
    rec = fd.Record(t, np.sin(t), np.sin(40 * t), np.cos(t), cur, seg)
    levels = fd.group_levels(rec)
    for lv in levels:
        np.testing.assert_array_equal(lv.index, np.flatnonzero(np.isin(seg, lv.segments)))
        assert lv.current_A == float(np.median(cur[lv.index]))
    meta = {"segments": [{"settle_start_s": float(a), "settle_stop_s": float(a) + 0.2}
                         for a in rng.uniform(0, t[-1], 6)]}
    ref = np.zeros(n, bool)
    for g in meta["segments"]:
        ref |= (t >= g["settle_start_s"]) & (t < g["settle_stop_s"])
    guard = np.zeros(n, bool)                # segment changes: their STEP_GUARD_S before
    for k in np.flatnonzero(np.diff(seg)) + 1:
        guard |= (t >= t[k] - fd.STEP_GUARD_S) & (t < t[k])
    np.testing.assert_array_equal(fd.unscored_mask(rec, meta), ref | guard)
    idx = np.arange(n)
    held = fd.held_out_mask(rec, idx, fd.blocks_of(rec, idx), 0.25)
    for s in np.unique(seg):
        pos = np.flatnonzero(seg == s)
        assert held[pos].any()               # every segment holds some cycles out
