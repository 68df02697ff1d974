"""The acquisition loop: same record as the fast path, interlocks (safe state FIRST), faults,
subscribers, stop/pause, replay."""
from __future__ import annotations

import numpy as np
import pytest

import sessions
from drivers.replay import ReplayBackend
from drivers.signal_chain import SignalChain
from drivers.simbackend import SimBackend
from drivers.simrig import simulate_session
from workbench.acquire import AcquireContext, Acquisition, run_acquisition
from workbench.protocol import Protocol, ProtocolError, Step
from workbench.safety import Interlocks, Limits

pytestmark = pytest.mark.xdist_group("acquire")


def _proto(amplitude_m=0.01, current_A=(0.0, 1.0), **kw):
    return Protocol(steps=tuple(Step(c, 2.0, amplitude_m, duration_s=1.0, settle_s=0.5)
                                for c in current_A), ramp_s=0.4, **kw)


class Recorder(SimBackend):
    """The simulated rig, logging every command into a shared journal."""

    def __init__(self, journal, **kw):
        super().__init__(1000.0, **kw)
        self.journal = journal

    def set_current(self, current_A):
        self.journal.append(("set_current", current_A))
        super().set_current(current_A)

    def stop_motion(self):
        self.journal.append(("stop_motion",))
        super().stop_motion()


def test_acquisition_records_what_the_fast_path_computes(tmp_path):
    p = _proto()
    r = run_acquisition(SimBackend(1000.0, seed=7), p, tmp_path / "s", operator="ana",
                        damper_id="MR-7", notes="n", fsync=False)
    assert r.status == "complete" and r.samples == p.n_samples()
    s = sessions.open_session(tmp_path / "s")
    ref, _ = simulate_session(p, seed=7)
    got = s.samples
    assert np.array_equal(got["displacement_m"], ref["displacement_m"])
    assert np.max(np.abs(got["force_N"] - ref["force_N"])) <= SignalChain().channels["force_N"].lsb
    m = s.metadata
    assert (m["operator"], m["damper_id"], m["notes"]) == ("ana", "MR-7", "n")
    assert m["status"] == "complete" and m["protocol"]["steps"][1]["current_A"] == 1.0
    assert set(m["channels"]) >= {"force_N", "displacement_m", "current_A"}
    assert [e["kind"] for e in m["events"]].count("current_step") == 2
    assert s.fit_mask().sum() == p.n_samples(include_settle=False)
    assert not (tmp_path / "s" / "live").exists()


def test_stroke_breach_makes_safe_before_logging(tmp_path):
    journal = []

    def subscriber(kind, payload):
        if kind == "event":
            journal.append(("event", payload["kind"]))

    be = Recorder(journal)
    # 14.9 mm passes the pre-start check (≤ 15 mm), but the crank's rod adds r²/4L ≈ 0.2 mm
    r = run_acquisition(be, _proto(amplitude_m=0.0149), tmp_path / "s", subscribers=[subscriber],
                        fsync=False)
    assert r.status == "breach" and r.breach.kind == "stroke"
    assert "stroke" in r.message and "15 mm limit" in r.message
    i_event = journal.index(("event", "limit_stroke"))
    assert ("set_current", 0.0) in journal[:i_event] and ("stop_motion",) in journal[:i_event]
    s = sessions.open_session(tmp_path / "s")
    assert s.samples["time_s"].iloc[-1] <= r.breach.time_s + 1e-12
    assert any(e["kind"] == "limit_stroke" for e in s.events)
    assert s.metadata["result"]["status"] == "breach"


def test_force_limit(tmp_path):
    r = run_acquisition(SimBackend(1000.0), _proto(), tmp_path / "s",
                        limits=Limits(force_N=400.0), fsync=False)
    assert r.status == "breach" and r.breach.kind == "force"
    assert abs(r.breach.value) > 400.0


def test_current_command_over_rating_is_never_sent(tmp_path):
    journal = []
    with pytest.raises(ProtocolError, match="step 2: current_A = 2 A exceeds the 1.5 A"):
        run_acquisition(Recorder(journal), _proto(current_A=(0.5, 2.0)), tmp_path / "s",
                        fsync=False)
    assert journal == [] and not (tmp_path / "s").exists()       # refused before the rig moved
    # and the interlock behind that check still refuses the command itself
    b = Interlocks(Limits()).check_command(2.0, 0.0)
    assert b.kind == "current" and "was not sent" in b.message


def test_coil_temperature_model_trips_on_too_much_current_for_too_long():
    lim = Limits(coil_thermal_time_constant_s=5.0, coil_temperature_C=40.0)
    il = Interlocks(lim)
    t = np.arange(0, 20, 0.001)
    # 1 A → steady 25 + 1·3.5·8 = 53 °C > 40 °C: trips after τ·ln(28/13) ≈ 3.8 s
    b = il.check(t, {"current_A": np.full(t.size, 1.0)})
    assert b.kind == "coil_temperature"
    assert b.time_s == pytest.approx(5.0 * np.log(28.0 / 13.0), abs=0.01)
    il = Interlocks(lim)
    assert il.check(t, {"current_A": np.full(t.size, 0.5)}) is None     # 32 °C steady
    # state carries across blocks: two halves give the same trip time
    il = Interlocks(lim)
    assert il.check(t[:2000], {"current_A": np.ones(2000)}) is None
    assert il.check(t[2000:], {"current_A": np.ones(t.size - 2000)}).time_s == pytest.approx(
        b.time_s, abs=1e-3)


def test_time_limit(tmp_path):
    with pytest.raises(ProtocolError, match="runs 3 s, beyond the 0.7 s time limit"):
        run_acquisition(SimBackend(1000.0), _proto(), tmp_path / "s",
                        limits=Limits(max_duration_s=0.7), fsync=False)
    assert not (tmp_path / "s").exists()
    # a 3 s protocol fits a 3.5 s limit, but the sample clock runs on through a 0.6 s pause
    polls = []

    def is_paused():
        polls.append(1)
        return len(polls) <= 7                   # the first boundary, then 6 blocks

    r = run_acquisition(SimBackend(1000.0), _proto(), tmp_path / "s2",
                        limits=Limits(max_duration_s=3.5), fsync=False,
                        context=AcquireContext(is_paused=is_paused))
    assert r.status == "breach" and r.breach.kind == "time"


def test_fault_puts_rig_safe_and_keeps_data(tmp_path):
    journal = []
    be = Recorder(journal, fail_after_samples=1200)
    r = run_acquisition(be, _proto(), tmp_path / "s", fsync=False)
    assert r.status == "fault" and "stopped answering" in r.message
    assert journal[-1] in (("set_current", 0.0), ("stop_motion",))
    s = sessions.open_session(tmp_path / "s")
    assert len(s.samples) == 1200
    assert any(e["kind"] == "fault_fault" for e in s.events)


def test_failing_subscriber_never_stops_acquisition(tmp_path):
    def broken(kind, payload):
        raise RuntimeError("display crashed")

    r = run_acquisition(SimBackend(1000.0), _proto(), tmp_path / "s", subscribers=[broken],
                        fsync=False)
    assert r.status == "complete" and r.subscriber_errors > 10


def test_keyboard_interrupt_is_made_safe(tmp_path):
    journal = []
    seen = []

    def interrupter(kind, payload):
        seen.append(kind)
        if kind == "block" and payload["recorded"] >= 800:
            raise KeyboardInterrupt

    r = run_acquisition(Recorder(journal), _proto(), tmp_path / "s", subscribers=[interrupter],
                        fsync=False)
    assert r.status == "interrupted"
    assert ("set_current", 0.0) in journal and ("stop_motion",) in journal
    assert len(sessions.open_session(tmp_path / "s").samples) == 800


def test_should_stop_and_pause(tmp_path):
    blocks = []
    polls = []

    def watch(kind, payload):
        if kind == "block":
            blocks.append(payload["time_s"][0])

    def is_paused():                       # paused at the first step boundary, for 2 blocks
        polls.append(1)
        return len(polls) <= 3

    ctx = AcquireContext(should_stop=lambda: len(blocks) >= 25, is_paused=is_paused)
    acq = Acquisition(SimBackend(1000.0), _proto(), tmp_path / "s", context=ctx, fsync=False)
    acq.subscribe(watch)
    r = acq.run()
    assert r.status == "stopped"
    s = sessions.open_session(tmp_path / "s")
    kinds = [e["kind"] for e in s.events]
    assert kinds[:2] == ["paused", "resumed"]
    assert s.samples["time_s"].iloc[0] == pytest.approx(0.2)   # 2 paused blocks not recorded
    assert len(s.samples) == 2500


def test_replay_plays_a_session_back(tmp_path):
    p = _proto()
    run_acquisition(SimBackend(1000.0, seed=1), p, tmp_path / "orig", fsync=False)
    r = run_acquisition(ReplayBackend(tmp_path / "orig"), p, tmp_path / "again", fsync=False)
    assert r.status == "complete"
    a = sessions.open_session(tmp_path / "orig").samples
    b = sessions.open_session(tmp_path / "again").samples
    for col in ("time_s", "displacement_m", "force_N", "current_A", "segment"):
        np.testing.assert_array_equal(a[col], b[col])


def test_replay_in_real_time_takes_real_time(tmp_path):
    import time

    p = Protocol(steps=(Step(0.0, 2.0, 0.01, duration_s=0.5, settle_s=0.0),), ramp_s=0.1)
    run_acquisition(SimBackend(1000.0), p, tmp_path / "orig", fsync=False)
    t0 = time.monotonic()
    run_acquisition(ReplayBackend(tmp_path / "orig", speed=1.0), p, tmp_path / "rt", fsync=False)
    assert time.monotonic() - t0 >= 0.45


def test_background_acquisition_stops_on_request(tmp_path):
    import threading
    import time

    from workbench.acquire import BackgroundAcquisition

    first_block = threading.Event()
    p = Protocol(steps=(Step(0.5, 2.0, 0.01, duration_s=30.0, settle_s=0.5),), ramp_s=0.2)
    acq = Acquisition(SimBackend(1000.0, realtime=True), p, tmp_path / "s", fsync=False)
    acq.subscribe(lambda kind, payload: first_block.set() if kind == "block" else None)
    bg = BackgroundAcquisition(acq).start()
    assert first_block.wait(60)
    time.sleep(0.5)
    bg.stop()
    r = bg.join(30)
    assert r.status == "stopped" and 200 <= r.samples <= 20_000      # stopped long before 30 s
    assert len(sessions.open_session(tmp_path / "s").samples) == r.samples
