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
    with qtbot.waitSignal(tab.job_finished, timeout=300_000) as sig:
        tab.import_files(opts)
    assert sig.args == ["import"]
    assert tab.session_names() == ["quiroz-10mm"]
    assert tab.selected_path().name == "quiroz-10mm"
    text = tab.details.toPlainText()
    assert "UTFSM" in text and "real data" in text and "Segments (5)" in text
    assert "10mm1Hz0x5A.txt" in text
    # each figure says where it came from, and the flagged transients are listed
    assert "0.5 A (file name)" in text and "1 Hz (file name)" in text and "10 mm (file name)" in text
    assert "run_in 0.00–" in text and "stop " in text
    with qtbot.waitSignal(tab.state.session_changed, timeout=300_000) as sig:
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
    with qtbot.waitSignal(tab.job_finished, timeout=300_000):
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


def _quiroz_like_files(folder, currents=(0.0, 0.5)):
    """Headerless text files named as the Quiroz rig names them (10mm1Hz0x5A.txt)."""
    folder.mkdir(parents=True, exist_ok=True)
    t = np.arange(3000) / 1000.0
    x_mm = 10 * np.sin(2 * np.pi * t)
    v_mm_s = 20 * np.pi * np.cos(2 * np.pi * t)
    paths = []
    for c in currents:
        name = f"10mm1Hz{str(c).replace('.', 'x')}A.txt".replace("x0A", "A")
        force = (200 + 800 * c) * np.tanh(v_mm_s / 20) + 3 * x_mm
        path = folder / name
        np.savetxt(path, np.column_stack([t, x_mm, v_mm_s, force]), fmt="%.6f", delimiter="\t")
        paths.append(str(path))
    return paths


def test_import_button_opens_the_dialog_and_imports(qtbot, tab, tmp_path, monkeypatch):
    """Through the button, as a user: Add files…, the current is read from the names (ticked
    on its own), Import. A failed import keeps every entry for the next try."""
    from gui_helpers import answer_next_dialog, click
    from PySide6.QtWidgets import QFileDialog

    from workbench.gui import sessions_tab as mod

    files = _quiroz_like_files(tmp_path / "raw")
    monkeypatch.setattr(QFileDialog, "getOpenFileNames", staticmethod(lambda *a, **k: (files, "")))
    warnings = []
    monkeypatch.setattr(mod.QMessageBox, "warning", staticmethod(lambda *a: warnings.append(a[2])))
    seen = {}

    def fill(dialog):
        click(qtbot, next(b for b in dialog.findChildren(mod.QPushButton)
                          if b.text() == "Add files…"))
        seen["ticked"] = dialog.current_from_name.isChecked()
        seen["columns"] = dialog.columns.text()
        dialog.operator.setText("tech")

    answer_next_dialog(qtbot, fill)
    with qtbot.waitSignal(tab.job_finished, timeout=300_000):
        click(qtbot, tab.import_button)
    assert seen == {"ticked": True, "columns": QUIROZ_COLUMNS}
    assert not warnings
    assert tab.session_names() == ["raw"]
    assert "Segments (2)" in tab.details.toPlainText()

    # the same files again fail (the session exists); the next dialog keeps the entries
    answer_next_dialog(qtbot, fill)
    with qtbot.waitSignal(tab.job_finished, timeout=300_000):
        click(qtbot, tab.import_button)
    assert warnings and "already exists" in warnings[0]
    kept = {}

    def look(dialog):
        kept["files"] = dialog.files.count()
        kept["operator"] = dialog.operator.text()

    answer_next_dialog(qtbot, look, button=mod.QDialogButtonBox.Cancel)
    click(qtbot, tab.import_button)
    assert kept == {"files": 2, "operator": "tech"}
