"""Population tab: a small batch results file opened through "Open results…" (the file dialog
answered), the outlying damper shown first and in red, and a damper's session opened by a
double-click on its row (AppState's session changes)."""
from __future__ import annotations

import pytest
from gui_helpers import click
from PySide6.QtCore import QSettings, Qt
from PySide6.QtWidgets import QFileDialog

from workbench.batch import columns as col
from workbench.batch.results import ResultsStore
from workbench.gui.population_tab import PopulationTab
from workbench.gui.state import AppState

pytestmark = pytest.mark.xdist_group("gui")


def tiny_sessions(folder, n):
    from drivers.simrig import simulate_session
    from sessions.store import write_session
    from workbench.protocol import Protocol, Step

    protocol = Protocol(steps=(Step(0.0, 2.0, 0.005, duration_s=1.0, settle_s=0.25),),
                        name="tiny", sample_rate_Hz=500.0, ramp_s=0.2)
    samples, meta = simulate_session(protocol, seed=1)
    out = []
    for k in range(n):
        out.append(write_session(folder / f"s{k}", samples, {**meta, "damper_id": f"D{k}"}))
    return out


def results_file(path, sessions):
    """Rows as `workbench batch fit` writes them; the last damper's c0 is far off."""
    with ResultsStore(path) as store:
        for k, s in enumerate(sessions):
            c0 = 2000.0 + 10.0 * k if k < len(sessions) - 1 else 6000.0
            row = {"session_id": s.session_id, "damper_id": f"D{k}", "session_path": str(s.path),
                   "task": "fit", "settings_hash": "abc123", "software_version": "0",
                   "status": "ok", "reason": "", "verdict": "ok", "validation_nrmse": 0.01}
            for current in (0.0, 0.5):
                row[col.param_column("c0", current)] = c0 * (1 + current)
                row[col.param_column("beta", current)] = 1e9 * (1 + 0.01 * k)
                row[col.param_column("n", current)] = 2.0
            store.append(row)
        store.append({"session_id": "", "damper_id": "", "session_path": str(path.parent / "bad"),
                      "task": "fit", "settings_hash": "abc123", "software_version": "0",
                      "status": "failed", "reason": "bad is not a session", "verdict": ""})
        store.consolidate()


@pytest.fixture
def tab(qtbot, tmp_path):
    state = AppState(QSettings(str(tmp_path / "settings.ini"), QSettings.IniFormat))
    t = PopulationTab(state)
    qtbot.addWidget(t)
    t.show()
    qtbot.waitExposed(t)
    return t


def test_open_results_then_double_click_a_damper(qtbot, tab, tmp_path, monkeypatch):
    sessions = tiny_sessions(tmp_path / "archive", 6)
    results = tmp_path / "results.parquet"
    results_file(results, sessions)
    monkeypatch.setattr(QFileDialog, "getOpenFileName",
                        staticmethod(lambda *a, **k: (str(results), "")))
    assert not tab.session_button.isEnabled()
    with qtbot.waitSignal(tab.results_loaded, timeout=60_000):
        click(qtbot, tab.open_button)
    qtbot.waitUntil(lambda: tab.idle, timeout=10_000)

    assert tab.table.rowCount() == 7
    assert tab.table.item(0, 0).text() == "D5"                 # the outlier first
    assert tab.table.item(0, 3).text() == "2"                  # c0 off at both currents
    assert tab.table.item(6, 2).text() == "failed"
    assert [tab.parameter_box.itemData(i) for i in range(tab.parameter_box.count())][:2] == \
        ["c0", "beta"]
    assert tab.parameter_box.itemText(2) == "n (held)"
    spots = tab.scatter.points()
    assert len(spots) == 12
    red = [p for p in spots if p.brush().color().red() > 200]
    assert {p.data() for p in red} == {0}                      # D5's points, row 0
    tab.parameter_box.setCurrentIndex(1)                       # beta: drawn on log10
    assert "log10" in tab.plot.getAxis("left").labelText

    row = 2
    target = tab.population.path_of(row)
    tab.table.scrollToItem(tab.table.item(row, 0))
    rect = tab.table.visualItemRect(tab.table.item(row, 0))
    with qtbot.waitSignal(tab.state.session_changed, timeout=60_000) as sig:
        qtbot.mouseClick(tab.table.viewport(), Qt.LeftButton, pos=rect.center())
        qtbot.mouseDClick(tab.table.viewport(), Qt.LeftButton, pos=rect.center())
    session = sig.args[0]
    assert str(session.path) == target and tab.state.session is session
    assert session._samples is not None                         # loaded off the GUI thread
    qtbot.waitUntil(lambda: tab.idle, timeout=10_000)
    assert tab.session_button.isEnabled()

    tab.table.selectRow(6)                                      # a failed row opens nothing
    assert not tab.session_button.isEnabled()


def test_a_file_that_is_not_results_says_so(qtbot, tab, tmp_path, monkeypatch):
    from PySide6.QtWidgets import QMessageBox

    bad = tmp_path / "junk.parquet"
    bad.write_text("junk")
    shown = []
    monkeypatch.setattr(QMessageBox, "warning", staticmethod(lambda *a, **k: shown.append(a[2])))
    monkeypatch.setattr(QFileDialog, "getOpenFileName", staticmethod(lambda *a, **k: (str(bad), "")))
    with qtbot.waitSignal(tab.job_finished, timeout=30_000):
        click(qtbot, tab.open_button)
    assert shown and "not a readable Parquet" in shown[0]
    assert "load failed" in tab.message.text() and tab.population is None
