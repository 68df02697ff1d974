"""Sessions tab: the real Quiroz files imported with the options of `workbench import`, their
metadata and segments shown, opened for fitting (AppState), an interrupted session recovered,
and the folder remembered in the settings."""
from __future__ import annotations

import numpy as np
import pytest
from PySide6.QtCore import QSettings

from sessions.live import LiveWriter, needs_recovery
from workbench.gui.sessions_tab import QUIROZ_COLUMNS, SessionsTab, describe_html
from workbench.gui.state import AppState

pytestmark = pytest.mark.xdist_group("gui")


@pytest.fixture
def tab(qtbot, tmp_path):
    state = AppState(QSettings(str(tmp_path / "settings.ini"), QSettings.IniFormat))
    state.settings.setValue("folders/sessions", str(tmp_path / "sessions"))
    t = SessionsTab(state)
    qtbot.addWidget(t)
    t.show()
    return t


def test_import_real_files_then_open_for_fitting(qtbot, tab, quiroz_dir, tmp_path):
    files = sorted(str(p) for p in quiroz_dir.glob("10mm1Hz*.txt"))
    assert len(files) == 5
    opts = {"paths": files, "out": tmp_path / "sessions" / "quiroz-10mm", "columns": QUIROZ_COLUMNS,
            "current_A": None, "current_from_name": True,
            "metadata": {"operator": "lab", "damper_id": "UTFSM", "notes": "real data"}}
    with qtbot.waitSignal(tab.job_finished, timeout=60_000) as sig:
        tab.import_files(opts)
    assert sig.args == ["import"]
    assert tab.session_names() == ["quiroz-10mm"]
    assert tab.selected_path().name == "quiroz-10mm"
    text = tab.details.toPlainText()
    assert "UTFSM" in text and "real data" in text and "Segments (5)" in text
    assert "10mm1Hz0x5A.txt" in text
    with qtbot.waitSignal(tab.state.session_changed, timeout=60_000) as sig:
        tab.open_selected()
    s = sig.args[0]
    assert tab.state.session is s and s._samples is not None            # loaded off-thread
    assert sorted({round(seg["current_A"], 2) for seg in s.segments}) == [0.0, 0.25, 0.5, 0.75, 1.0]
    assert len(s.samples) > 1000
    assert str(s.path) in tab.state.recent_sessions()


def _interrupted(path):
    w = LiveWriter(path, {"sample_rate_Hz": 1000.0, "operator": "crash"}, fsync=False,
                   flush_interval_s=1e9, max_buffer_s=1e9)
    w.begin_segment({"segment": 0, "current_A": 0.5, "frequency_Hz": 1.0, "amplitude_m": 0.01,
                     "start_s": 0.0, "settle_start_s": 0.0, "settle_stop_s": 0.1})
    t = np.arange(500) / 1000.0
    w.append({"time_s": t, "displacement_m": 0.01 * np.sin(2 * np.pi * t),
              "velocity_m_s": 0.02 * np.pi * np.cos(2 * np.pi * t), "force_N": np.cos(t),
              "current_A": np.full(500, 0.5), "command_A": np.full(500, 0.5),
              "segment": np.zeros(500, dtype=np.int32)})
    w.flush()
    w.abandon()                   # what a killed acquisition leaves behind


def test_recover_interrupted_session(qtbot, tab, tmp_path):
    path = tmp_path / "sessions" / "crashed"
    _interrupted(path)
    tab.refresh()
    assert tab.session_names() == ["crashed"]
    assert "needs recover" in tab.tree.topLevelItem(0).text(1)
    assert tab.recover_button.isEnabled() and not tab.open_button.isEnabled()
    assert "Interrupted acquisition" in tab.details.toPlainText()
    with qtbot.waitSignal(tab.job_finished, timeout=30_000):
        tab.recover_selected()
    assert not needs_recovery(path)
    assert tab.tree.topLevelItem(0).text(1) == "recovered"
    assert "recovered" in tab.details.toPlainText() and tab.open_button.isEnabled()


def test_folder_is_remembered(qtbot, tab, tmp_path):
    other = tmp_path / "other"
    other.mkdir()
    tab.set_folder(other)
    again = SessionsTab(tab.state)
    qtbot.addWidget(again)
    assert again.folder() == other and again.folder_edit.text() == str(other)


def test_describe_marks_limit_events_red():
    meta = {"session_id": "x", "status": "complete", "notes": "",
            "events": [{"time_s": 1.0, "kind": "limit_force", "message": "force 6000 N"}]}
    html = describe_html(meta, __import__("pathlib").Path("/tmp/x"), False)
    assert "#b71c1c" in html and "limit_force" in html
