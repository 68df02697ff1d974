"""`kill -9` during `workbench acquire`, then `workbench sessions recover`: every sample up to
the last flushed second comes back, identical to what the simulated rig produced."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import sessions
from drivers.signal_chain import SignalChain
from drivers.simrig import simulate_session
from sessions.live import read_chunk
from workbench.cli import main
from workbench.protocol import load_protocol

pytestmark = [pytest.mark.xdist_group("acquire"), pytest.mark.slow]

PROTOCOL = """name = "crash-test"
sample_rate_Hz = 1000.0
ramp_s = 0.5
[[steps]]
current_A = 0.5
frequency_Hz = 2.0
amplitude_m = 0.01
duration_s = 1.0
settle_s = 0.5
[[steps]]
current_A = 1.0
frequency_Hz = 2.0
amplitude_m = 0.01
duration_s = 20.0
settle_s = 0.5
"""


def _wait_for(predicate, timeout_s):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.01)
    return False


def test_kill_9_then_recover(tmp_path):
    proto_file = tmp_path / "p.toml"
    proto_file.write_text(PROTOCOL)
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "workbench.cli", "acquire", "--backend", "sim", "--realtime",
           "--protocol", str(proto_file), "--out", str(out), "--seed", "11", "--no-progress",
           "--operator", "kim", "--damper-id", "MR-1", "--notes", "crash test"]
    child = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        first_chunk = out / "live" / "chunk-000000.arrows"
        assert _wait_for(first_chunk.exists, 60), child.stderr.read1().decode() if child.poll() else ""
        # into the second step: its chunk file holds two flushed blocks
        second_segment = out / "live" / "chunk-000001.arrows"
        assert _wait_for(lambda: second_segment.exists() and
                         len(read_chunk(second_segment)[0]) >= 2, 300), "no second step"
        assert child.poll() is None, "acquisition ended before it was killed"
        os.kill(child.pid, signal.SIGKILL)
        child.wait(10)
    finally:
        if child.poll() is None:
            child.kill()
        child.stdout.close()
        child.stderr.close()
    assert child.returncode == -signal.SIGKILL
    assert not (out / "samples.parquet").exists()
    with pytest.raises(sessions.SessionError, match="recover"):
        _ = sessions.open_session(out).samples

    flushed = sum(b.num_rows for f in sorted((out / "live").glob("chunk-*.arrows"))
                  for b in read_chunk(f)[0])
    assert main(["sessions", "recover", str(out)]) == 0
    s = sessions.open_session(out)
    df = s.samples
    n = len(df)
    assert n == flushed                 # every flushed block recovered, nothing invented
    assert n > 1500                     # the whole first step (0.5 s ramp + 1 s) and more
    np.testing.assert_array_equal(df["time_s"].to_numpy(), np.arange(n) / 1000.0)
    # what was recovered is exactly what the rig produced
    ref, _ = simulate_session(load_protocol(proto_file), seed=11)
    np.testing.assert_array_equal(df["displacement_m"], ref["displacement_m"][:n])
    lsb = SignalChain().channels["force_N"].lsb
    assert np.max(np.abs(df["force_N"].to_numpy() - ref["force_N"][:n].to_numpy())) <= lsb
    m = s.metadata
    assert m["status"] == "recovered" and m["operator"] == "kim" and m["damper_id"] == "MR-1"
    assert [seg["segment"] for seg in m["segments"]] == [0, 1]
    assert m["segments"][0]["complete"] and not m["segments"][1]["complete"]
    assert m["segments"][1]["settle_stop_s"] == pytest.approx(2.0)
    assert any(e["kind"] == "recovered" for e in m["events"])
    assert sum(e["kind"] == "current_step" for e in m["events"]) == 2
    assert main(["sessions", "recover", str(out)]) == 2       # nothing left to recover
