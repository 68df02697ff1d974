"""Crash-safe writer: compaction, torn writes at any byte, torn logs, derived velocity."""
from __future__ import annotations

import numpy as np
import pytest

import sessions
from sessions.live import LiveWriter, needs_recovery, read_chunk, recover_session

pytestmark = pytest.mark.xdist_group("sessions")


def _block(k0, n, segment, rate=1000.0):
    t = (k0 + np.arange(n)) / rate
    return {"time_s": t, "displacement_m": 0.01 * np.sin(2 * np.pi * t),
            "velocity_m_s": 0.02 * np.pi * np.cos(2 * np.pi * t), "force_N": np.cos(t),
            "current_A": np.full(n, 0.1 * segment), "command_A": np.full(n, 0.1 * segment),
            "segment": np.full(n, segment, dtype=np.int32)}


def _write_batches(path, sizes):
    w = LiveWriter(path, {"sample_rate_Hz": 1000.0, "operator": "x"}, fsync=False,
                   flush_interval_s=1e9, max_buffer_s=1e9)
    w.begin_segment({"segment": 0, "settle_start_s": 0.0, "settle_stop_s": 0.1})
    k = 0
    for n in sizes:
        w.append(_block(k, n, 0))
        w.flush()                     # one record batch per block
        k += n
    w.event(0.05, "note", "hello")
    return w


def test_close_compacts_and_cleans_up(tmp_path):
    w = _write_batches(tmp_path / "s", [100, 250, 50])
    w.end_segment({"segment": 0})
    s = w.close({"extra": 1})
    assert not needs_recovery(tmp_path / "s")
    assert len(s.samples) == 400 and s.metadata["status"] == "complete"
    assert s.metadata["extra"] == 1 and s.metadata["operator"] == "x"
    assert s.segments[0]["complete"] and s.segments[0]["n_samples"] == 400
    assert [e["kind"] for e in s.events] == ["note"]


@pytest.mark.parametrize("cut_fraction", [0.0, 0.13, 0.5, 0.77, 0.999])
def test_torn_chunk_keeps_every_complete_batch(tmp_path, cut_fraction):
    sizes = [100, 200, 300, 400]
    w = _write_batches(tmp_path / "s", sizes)
    chunk = next((tmp_path / "s" / "live").glob("chunk-*.arrows"))
    w._sink.flush()
    data = chunk.read_bytes()
    # boundaries of the batches as written (each flush appended one message)
    batches, clean = read_chunk(chunk)
    assert [b.num_rows for b in batches] == sizes
    cut = int(len(data) * cut_fraction)
    chunk.write_bytes(data[:cut])
    survivors, _ = read_chunk(chunk)
    expect = sum(b.num_rows for b in survivors)
    # the cut keeps a prefix of whole batches, nothing torn
    assert [b.num_rows for b in survivors] == sizes[:len(survivors)]
    if expect < 2:       # killed before a whole batch reached the disk: recovered, empty
        s = recover_session(tmp_path / "s")
        assert s.metadata["status"] == "recovered" and s.metadata["n_samples"] == expect
        return
    s = recover_session(tmp_path / "s")
    assert len(s.samples) == expect
    np.testing.assert_array_equal(s.samples["time_s"], np.arange(expect) / 1000.0)
    assert s.metadata["status"] == "recovered"
    assert not s.segments[0]["complete"]


def test_torn_event_log_line_is_dropped(tmp_path):
    w = _write_batches(tmp_path / "s", [500])
    log = tmp_path / "s" / "live" / "events.jsonl"
    log.write_text(log.read_text() + '{"time_s": 0.3, "kind": "li')
    s = recover_session(tmp_path / "s")
    assert [e["kind"] for e in s.events] == ["note", "recovered"]
    assert w.samples_written == 500


def test_velocity_derived_per_segment_when_not_recorded(tmp_path):
    w = LiveWriter(tmp_path / "s", {"sample_rate_Hz": 1000.0}, has_velocity=False, fsync=False)
    for seg in range(2):
        w.begin_segment({"segment": seg})
        for j in range(5):
            b = _block(seg * 1000 + j * 200, 200, seg)
            b.pop("velocity_m_s")
            w.append(b)
        w.end_segment({"segment": seg})
    s = w.close()
    df = s.samples
    v = 0.02 * np.pi * np.cos(2 * np.pi * df["time_s"])
    np.testing.assert_allclose(df["velocity_m_s"], v, atol=1e-5)


def test_recover_refuses_complete_sessions(tmp_path):
    w = _write_batches(tmp_path / "s", [100])
    w.close()
    with pytest.raises(sessions.SessionError, match="nothing to recover"):
        recover_session(tmp_path / "s")


def test_writer_refuses_existing_directory(tmp_path):
    (tmp_path / "s").mkdir()
    with pytest.raises(sessions.SessionError, match="already exists"):
        LiveWriter(tmp_path / "s", {})
