"""Rig tab: a short run on the simulated rig end to end (live curves, progress, session in the
Sessions tab), a force-limit breach (red indicator with the reason, rig safe), tare, the NI
backend without its driver, the protocol editor's TOML round trip, and the event-loop latency
during a faster-than-real-time run of the standard protocol."""
from __future__ import annotations

import math

import pytest
from PySide6.QtCore import QSettings

from workbench.gui import rig_tab as rig_mod
from workbench.gui.main_window import MainWindow
from workbench.gui.state import AppState
from workbench.protocol import Protocol, Step, load_protocol, standard_protocol

pytestmark = pytest.mark.xdist_group("gui")

FORM = {"operator": "ana", "damper_id": "MR-7", "notes": "gui test"}


@pytest.fixture
def window(qtbot, tmp_path):
    state = AppState(QSettings(str(tmp_path / "settings.ini"), QSettings.IniFormat))
    state.settings.setValue("folders/sessions", str(tmp_path / "sessions"))
    w = MainWindow(state)
    qtbot.addWidget(w)
    w.show()
    yield w
    w.rig_tab.shutdown()


def short_protocol(seconds=1.0, **limits):
    return Protocol(steps=(Step(0.5, 2.0, 0.01, duration_s=seconds, settle_s=0.25),
                           Step(1.0, 2.0, 0.01, duration_s=seconds, settle_s=0.25)),
                    name="short", limits=limits)


def wait_done(qtbot, rig, timeout_ms=300_000):
    """Until the run has ended and its session (if any) is open in AppState."""
    qtbot.waitUntil(lambda: not rig.is_running() and rig._open_job is None, timeout=timeout_ms)


def test_run_on_sim_rig_shows_live_data_progress_and_session(qtbot, window):
    rig = window.rig_tab
    rig.pace.setCurrentIndex(0)                       # real time: ~2.5 s
    rig.editor.set_protocol(short_protocol())
    assert rig.start_acquisition(FORM)
    assert rig.is_running() and not rig.start_button.isEnabled()
    seen = []
    qtbot.waitUntil(lambda: seen.append(rig.progress.value()) or
                    0 < rig.progress.value() < rig.progress.maximum(), timeout=300_000)
    qtbot.waitUntil(lambda: min(rig.plot.curve_lengths()) > 0, timeout=300_000)
    wait_done(qtbot, rig)
    r = rig.result
    assert r.status == "complete" and r.samples == 2500
    assert rig.progress.value() == rig.progress.maximum() == 2500
    assert all(n > 100 for n in rig.plot.curve_lengths())     # traces and both loops drawn
    assert rig.plot.frames >= 2
    assert "complete" in rig.stop_reason.text()
    s = window.state.session
    assert s is not None and s.metadata["operator"] == "ana" and s.metadata["damper_id"] == "MR-7"
    assert s.path.name in window.sessions_tab.session_names()
    assert window.sessions_tab.selected_path() == s.path
    assert rig.start_button.isEnabled()


def test_force_limit_breach_turns_indicator_red_and_rig_safe(qtbot, window):
    rig = window.rig_tab
    rig.pace.setCurrentIndex(1)                       # as fast as possible
    rig.editor.set_protocol(short_protocol())
    rig.limit_force.setValue(300.0)                   # the damper reaches ~1 kN at 0.5 A
    assert rig.start_acquisition(FORM)
    wait_done(qtbot, rig)
    r = rig.result
    assert r.status == "breach" and r.breach.kind == "force"
    assert "force" in rig.stop_reason.text() and "exceeded the 300 N limit" in rig.stop_reason.text()
    assert "0 A" in rig.stop_reason.text()
    assert "#e53935" in rig.indicators["force"].styleSheet()
    assert all("#e53935" not in lab.styleSheet() for k, lab in rig.indicators.items() if k != "force")
    assert rig.backend.current_A == 0.0 and not rig.backend.moving     # safe state
    kinds = [e["kind"] for e in window.state.session.events]
    assert "limit_force" in kinds


def test_limits_in_the_window_cannot_loosen_the_rig(qtbot, window, monkeypatch):
    rig = window.rig_tab
    warnings = []
    monkeypatch.setattr(rig_mod.QMessageBox, "warning", lambda *a: warnings.append(a[2]))
    rig.editor.set_protocol(short_protocol())
    rig.limit_stroke.setValue(100.0)                  # mm: past the rig's 15 mm
    assert not rig.start_acquisition(FORM)
    assert warnings and "stroke_m" in warnings[0] and "loosen" in warnings[0]
    assert not rig.is_running() and not sessions_folder_has_runs(window)
    # a protocol's [limits] cannot loosen either
    rig.limit_stroke.setValue(15.0)
    rig.editor.set_protocol(short_protocol(force_N=1e6))
    assert not rig.start_acquisition(FORM)
    assert "force_N" in warnings[-1] and "loosen" in warnings[-1]


def sessions_folder_has_runs(window) -> bool:
    from workbench.gui.sessions_tab import sessions_folder
    folder = sessions_folder(window.state.settings)
    return folder.is_dir() and any(folder.iterdir())


def test_tare_zeroes_the_force_channel(qtbot, window):
    rig = window.rig_tab
    rig.tare()
    qtbot.waitUntil(lambda: rig._tare_job is None, timeout=300_000)
    zero = rig.corrections()["force_N"][1]
    from drivers.simbackend import SimBackend

    # at rest the simulated load cell reads its +3 N offset plus the accumulator preload
    at_rest = rig_mod.read_at_rest(SimBackend(1000.0), 0.3)["force_N"]
    assert abs(at_rest) > 10 and zero == pytest.approx(-at_rest, abs=1.0)
    # the correction is applied to the recorded data and noted in the channel metadata
    rig.pace.setCurrentIndex(1)
    rig.editor.set_protocol(short_protocol(0.5))
    assert rig.start_acquisition(FORM)
    wait_done(qtbot, rig)
    ch = window.state.session.metadata["channels"]["force_N"]
    assert ch["extra"]["software_zero"] == pytest.approx(zero)


def test_nidaq_without_driver_says_so_and_stays_safe(qtbot, window, monkeypatch):
    rig = window.rig_tab
    warnings = []
    monkeypatch.setattr(rig_mod.QMessageBox, "warning", lambda *a: warnings.append(a[2]))
    rig.set_backend("nidaqmx")
    msg = rig.backend_message.text()
    assert "NI-DAQmx driver is not installed" in msg or "nidaqmx Python package" in msg
    assert not rig.start_acquisition(FORM)          # no rig configuration chosen
    assert warnings and "rig configuration" in warnings[0]
    assert not rig.is_running()
    rig.set_backend("sim")
    assert rig.backend_message.text() == ""


def test_protocol_editor_round_trip(qtbot, window, tmp_path):
    ed = window.rig_tab.editor
    ed.set_protocol(standard_protocol())
    ed.add_step()
    ed.table.item(15, 0).setText("0.3")
    ed.table.item(15, 2).setText("5")                 # mm in the table
    path = tmp_path / "p.toml"
    ed.save(path)
    p = load_protocol(path)
    assert len(p.steps) == 16 and p.steps[15].current_A == 0.3 and p.steps[15].amplitude_m == 0.005
    ed.set_protocol(short_protocol())
    ed.load(path)
    assert ed.protocol() == p


def test_protocol_editor_keeps_the_step_keys_it_has_no_column_for(qtbot, window, tmp_path,
                                                                  monkeypatch):
    # a characterisation protocol's steps carry their test and warm-up cycles: loaded, edited
    # and saved through the editor's buttons, a step keeps them (the analyses find their
    # steps by the test label); an edited frequency drops the peak velocity it came from
    from PySide6.QtCore import Qt
    from PySide6.QtWidgets import QFileDialog, QPushButton

    from workbench.protocol import save_protocol
    steps = (Step(0.5, 1.0, 0.01, duration_s=3.0, settle_s=0.5, warmup_cycles=1.0,
                  test="characteristic", peak_velocity_m_s=0.02 * math.pi),
             Step(1.0, 2.0, 0.005, cycles=4.0, settle_s=0.5, test="current_step"))
    source, saved = tmp_path / "char.toml", tmp_path / "edited.toml"
    save_protocol(Protocol(steps=steps, name="char"), source)
    ed = window.rig_tab.editor
    button = {b.text(): b for b in ed.findChildren(QPushButton)}
    monkeypatch.setattr(QFileDialog, "getOpenFileName",
                        staticmethod(lambda *a, **k: (str(source), "")))
    qtbot.mouseClick(button["Load…"], Qt.LeftButton)
    ed.table.item(1, 1).setText("3")                  # the second step's frequency, as typed
    monkeypatch.setattr(QFileDialog, "getSaveFileName",
                        staticmethod(lambda *a, **k: (str(saved), "")))
    qtbot.mouseClick(button["Save…"], Qt.LeftButton)
    first, second = load_protocol(saved).steps
    assert first == steps[0]
    assert (second.test, second.warmup_cycles, second.frequency_Hz) == ("current_step", 0.0, 3.0)
    ed.table.item(0, 2).setText("20")                 # 20 mm: no longer the 0.0628 m/s record
    assert ed.protocol().steps[0].peak_velocity_m_s is None
    assert ed.protocol().steps[0].test == "characteristic"


def test_fast_standard_protocol_loses_no_block(qtbot, window, freeze_monitor):
    """The whole standard protocol, 20x faster than real time: every sample recorded and the
    live plot kept drawing. Its event-loop freeze is measured by `benchmarks.gui_freeze`."""
    rig = window.rig_tab
    rig.pace.setCurrentIndex(rig.pace.findData(20.0))   # 20x faster than real time
    rig.editor.set_protocol(standard_protocol())
    qtbot.waitUntil(lambda: rig._warm_job is None, timeout=300_000)   # start-up warm-up done
    freeze_monitor.start()
    assert rig.start_acquisition(FORM)
    wait_done(qtbot, rig, timeout_ms=600_000)
    assert rig.result.status == "complete"
    assert rig.result.samples == standard_protocol().n_samples()
    assert len(window.state.session.samples) == standard_protocol().n_samples()
    assert rig.plot.frames > 10                                  # the plot kept refreshing


def test_pause_resume_then_replay_the_session(qtbot, window):
    rig = window.rig_tab
    rig.pace.setCurrentIndex(0)                       # real time, so Pause lands mid-run
    rig.editor.set_protocol(short_protocol(0.5))
    assert rig.start_acquisition(FORM)
    qtbot.waitUntil(lambda: rig.progress.value() > 0, timeout=300_000)
    rig.toggle_pause()                                # honoured at the next step boundary
    assert rig.pause_button.text() == "Resume"
    qtbot.waitUntil(lambda: "paused" in rig.step_label.text(), timeout=300_000)
    assert rig.backend.current_A == 0.0               # the rig is safe while paused
    rig.toggle_pause()
    wait_done(qtbot, rig)
    recorded = window.state.session
    assert rig.result.status == "complete"
    assert {"paused", "resumed"} <= {e["kind"] for e in recorded.events}
    # play the recording back through the replay backend, as fast as possible
    rig.set_backend("replay")
    rig.replay_source.setText(str(recorded.path))
    rig.pace.setCurrentIndex(1)
    assert rig.start_acquisition(FORM)
    wait_done(qtbot, rig)
    assert rig.result.status in ("complete", "source_ended")
    replayed = window.state.session
    assert replayed.path != recorded.path and replayed.metadata["source"] == "replay"
    assert len(replayed.samples) == len(recorded.samples)
