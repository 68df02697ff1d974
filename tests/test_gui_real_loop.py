"""The whole loop on real lab files, by clicks and key presses only: import the shared Quiroz
10 mm / 1 Hz files through the Sessions tab's button, open them for fitting, fit, diagnose, add
the named effect (or the best candidate, answering the window's question), use the model, and
simulate. No tab method is called; dialogs are answered as a user answers them.

Needs ../shared/data (skipped with the reason when it is absent, as in CI's clean clones).
With WORKBENCH_SCREENSHOTS=DIR it saves each tab there as it goes (docs/screenshots is made so,
under Xvfb: `xvfb-run -a -s "-screen 0 1600x1000x24" env WORKBENCH_SCREENSHOTS=docs/screenshots
QT_QPA_PLATFORM=xcb .venv/bin/python -m pytest tests/test_gui_real_loop.py`).
"""
from __future__ import annotations

import os
from pathlib import Path

import pytest

pytest.importorskip("pytestqt")

from gui_helpers import answer_next_dialog, click, click_row, click_tab, type_into  # noqa: E402
from PySide6.QtCore import QSettings  # noqa: E402
from PySide6.QtWidgets import QFileDialog, QMessageBox, QPushButton  # noqa: E402

from workbench.gui.main_window import MainWindow  # noqa: E402
from workbench.gui.state import AppState  # noqa: E402

pytestmark = [pytest.mark.xdist_group("gui_analysis"), pytest.mark.realdata]
WAIT_MS = 900_000          # the real session's diagnosis takes minutes on a loaded machine


def shoot(qtbot, win, name: str) -> None:
    folder = os.environ.get("WORKBENCH_SCREENSHOTS")
    if folder:
        qtbot.wait(300)                      # staged drawing finishes
        Path(folder).mkdir(parents=True, exist_ok=True)
        win.grab().save(str(Path(folder) / f"{name}.png"))


def test_real_files_import_fit_diagnose_add_use_simulate(qtbot, tmp_path, quiroz_dir,
                                                         monkeypatch):
    files = sorted(str(p) for p in quiroz_dir.glob("10mm1Hz*.txt"))
    settings = QSettings(str(tmp_path / "settings.ini"), QSettings.IniFormat)
    settings.setValue("folders/sessions", str(tmp_path / "sessions"))
    settings.setValue("diagnose/dir", str(tmp_path))
    state = AppState(settings)
    win = MainWindow(state)
    qtbot.addWidget(win)
    win.resize(1600, 1000)
    win.show()
    qtbot.waitExposed(win)
    monkeypatch.setattr(QFileDialog, "getOpenFileNames", staticmethod(lambda *a, **k: (files, "")))
    asked = []
    monkeypatch.setattr(QMessageBox, "question",
                        staticmethod(lambda *a: asked.append(a[2]) or QMessageBox.Yes))

    # 1. import through the Sessions tab's button; the dialog guesses columns and currents
    click_tab(qtbot, win.tabs, "Sessions")
    sessions = win.sessions_tab

    def fill(dialog):
        click(qtbot, next(b for b in dialog.findChildren(QPushButton) if b.text() == "Add files…"))
        assert dialog.current_from_name.isChecked()
        type_into(qtbot, dialog.operator, "technician")

    answer_next_dialog(qtbot, fill)
    with qtbot.waitSignal(sessions.job_finished, timeout=WAIT_MS):
        click(qtbot, sessions.import_button)
    text = sessions.details.toPlainText()
    assert "Segments (5)" in text and "run_in" in text          # transients flagged
    shoot(qtbot, win, "sessions")

    # 2. open for fitting: the Fit tab comes up with the five levels
    with qtbot.waitSignal(state.session_changed, timeout=WAIT_MS):
        click(qtbot, sessions.open_button)
    qtbot.waitUntil(lambda: win.tabs.currentWidget() is win.fit_tab, timeout=WAIT_MS)
    fit_tab = win.fit_tab
    assert fit_tab.levels.count() == 5
    click(qtbot, fit_tab.fit_button)
    qtbot.waitUntil(lambda: fit_tab.idle and state.fit is not None, timeout=WAIT_MS)
    assert state.fit.metrics["nrmse"] < 0.03
    assert all(n > 100 for p in fit_tab.panels.values() for n in p.curve_lengths())
    assert len(fit_tab.panels["time"].unscored.getData()[0]) > 100      # transients, grey
    shoot(qtbot, win, "fit")

    # 3. diagnose
    click_tab(qtbot, win.tabs, "Diagnose")
    diag = win.diagnose_tab
    click(qtbot, diag.run_button)
    qtbot.waitUntil(lambda: diag.idle and diag.view is not None, timeout=WAIT_MS)
    assert diag.table.rowCount() >= 2
    verdict = diag.verdict_effect()
    if verdict is None:
        click_row(qtbot, diag.table, 1)                      # the best candidate
    chosen = diag.selected_effect()
    assert chosen and (verdict is None or chosen == verdict)
    shoot(qtbot, win, "diagnose")

    # 4. add it (the window asks first when it is not significant)
    click(qtbot, diag.add_button)
    qtbot.waitUntil(lambda: diag.idle and len(diag.history.values) == 2, timeout=WAIT_MS)
    assert bool(asked) == (verdict is None)                 # asked only for a non-significant one
    assert f"+{chosen}" in diag.message.text()
    shoot(qtbot, win, "diagnose-added")

    # 5. use the model, then simulate with it
    click(qtbot, diag.use_button)
    assert state.fit_file is not None and chosen in state.fit.effects
    qtbot.waitUntil(lambda: fit_tab.idle, timeout=WAIT_MS)
    click_tab(qtbot, win.tabs, "Simulator")
    sim = win.simulator_tab
    click(qtbot, sim.run_button)
    qtbot.waitUntil(lambda: sim.job is None and sim.run is not None, timeout=WAIT_MS)
    assert sim.run.mr is not None and sim.iso.rowCount() >= 4
    # a 10 mm / 1 Hz characterisation (≤ 63 mm/s) cannot cover a 10 m/s bump's strokes
    assert "extrapolation" in sim.extrapolation.text()
    shoot(qtbot, win, "simulator")
