"""Every button and menu action of the main window, fired through Qt as a user fires it.

Dialogs are stubbed (file dialogs return nothing, message boxes answer No, modal dialogs are
rejected), so each control runs its real slot in a safe state. pytest-qt turns an exception
raised inside any slot into a test failure; the first test checks that this capture is on, so
the walk cannot pass by swallowing errors. The walk runs twice: with no session open and with a
small simulated session open, so the controls a session enables are fired too."""
from __future__ import annotations

import pytest

pytest.importorskip("pytestqt")

from PySide6.QtCore import QSettings, Qt  # noqa: E402
from PySide6.QtGui import QAction  # noqa: E402
from PySide6.QtWidgets import QAbstractButton, QDialog, QFileDialog, QMessageBox, QPushButton  # noqa: E402

from workbench.gui.main_window import MainWindow  # noqa: E402
from workbench.gui.state import AppState  # noqa: E402

pytestmark = pytest.mark.xdist_group("gui")

# Quit closes the window: fired last, on its own.
LAST = "Quit"


@pytest.fixture
def stub_dialogs(monkeypatch):
    opened = []

    def file_dialog(*args, **kwargs):
        opened.append(args[1] if len(args) > 1 else "file dialog")
        return ("", "")

    for name in ("getOpenFileName", "getOpenFileNames", "getSaveFileName"):
        monkeypatch.setattr(QFileDialog, name, staticmethod(file_dialog))
    monkeypatch.setattr(QFileDialog, "getExistingDirectory",
                        staticmethod(lambda *a, **k: opened.append("folder") or ""))
    for name in ("warning", "information", "critical", "question"):
        monkeypatch.setattr(QMessageBox, name,
                            staticmethod(lambda *a, **k: opened.append("message") or
                                         QMessageBox.No))
    monkeypatch.setattr(QDialog, "exec",
                        lambda self: opened.append(type(self).__name__) or QDialog.Rejected)
    return opened


@pytest.fixture
def window(qtbot, tmp_path, stub_dialogs):
    state = AppState(QSettings(str(tmp_path / "settings.ini"), QSettings.IniFormat))
    state.settings.setValue("folders/sessions", str(tmp_path / "sessions"))
    state.settings.setValue("diagnose/dir", str(tmp_path))
    w = MainWindow(state)
    qtbot.addWidget(w)
    w.show()
    qtbot.waitExposed(w)
    yield w
    w.rig_tab.shutdown()


def tiny_session(folder):
    from drivers.simrig import simulate_session
    from sessions.store import write_session
    from workbench.protocol import Protocol, Step

    protocol = Protocol(steps=(Step(0.0, 2.0, 0.01, duration_s=1.0, settle_s=0.25),
                               Step(1.0, 2.0, 0.01, duration_s=1.0, settle_s=0.25)),
                        name="tiny", ramp_s=0.2)
    samples, meta = simulate_session(protocol, seed=3)
    return write_session(folder / "tiny", samples, meta)


def busy(w) -> bool:
    return (not w.fit_tab.idle or not w.diagnose_tab.idle or w.simulator_tab.job is not None
            or not w.characterise_tab.idle or not w.population_tab.idle
            or w.rig_tab.is_running() or w.rig_tab._tare_job is not None
            or w.sessions_tab.message.text().endswith("…"))        # import, recover or open


def wait_quiet(qtbot, w):
    """Let a started job end (or cancel it): the next control starts from a quiet window."""
    qtbot.wait(50)
    for cancel in (w.fit_tab.cancel_button, w.diagnose_tab.cancel_button):
        if cancel.isEnabled() and cancel.isVisible():
            qtbot.mouseClick(cancel, Qt.LeftButton)
    if w.rig_tab.abort_button.isEnabled():
        qtbot.mouseClick(w.rig_tab.abort_button, Qt.LeftButton)
    qtbot.waitUntil(lambda: not busy(w), timeout=180_000)


def click_every_button(qtbot, w) -> list[str]:
    fired = []
    for index in range(w.tabs.count()):
        w.tabs.setCurrentIndex(index)
        tab = w.tabs.widget(index)
        for button in tab.findChildren(QAbstractButton):
            if not (button.isVisible() and button.isEnabled()):
                continue
            if button in (w.rig_tab.abort_button,):
                continue                     # fired by wait_quiet whenever a run is going
            label = f"{w.tabs.tabText(index)}: {button.text() or button.toolTip()}"
            if button.isCheckable():
                qtbot.mouseClick(button, Qt.LeftButton)      # twice: back to how it was
            qtbot.mouseClick(button, Qt.LeftButton)
            fired.append(label)
            wait_quiet(qtbot, w)
    return fired


def menu_actions(w) -> list[QAction]:
    out = []

    def walk(menu):
        for action in menu.actions():
            if action.menu() is not None:
                walk(action.menu())
            elif action.text() and not action.isSeparator():
                out.append(action)

    for top in w.menuBar().actions():
        top.menu().aboutToShow.emit()            # fills Recent sessions as opening it does
        walk(top.menu())
    return out


def trigger_every_action(qtbot, w) -> list[str]:
    fired = []
    for action in menu_actions(w):
        name = action.text().replace("&", "")
        if name == LAST or not action.isEnabled():
            continue
        action.trigger()
        if action.isCheckable():
            action.trigger()
        fired.append(name)
        wait_quiet(qtbot, w)
    return fired


def test_exceptions_in_slots_are_captured(qtbot, request):
    """The walk below relies on pytest-qt's capture of exceptions raised in slots."""
    assert not request.config.getini("qt_no_exception_capture")
    button = QPushButton("boom")
    qtbot.addWidget(button)
    button.clicked.connect(lambda: 1 / 0)
    with qtbot.captureExceptions() as caught:
        qtbot.mouseClick(button, Qt.LeftButton)
    assert caught and caught[0][0] is ZeroDivisionError


def test_every_control_without_a_session(qtbot, window, stub_dialogs):
    fired = click_every_button(qtbot, window) + trigger_every_action(qtbot, window)
    assert len(fired) >= 20, fired
    # the import button opened its dialog (it was dead: clicked(bool) arrived as `files`)
    assert {"ImportDialog", "AboutDialog", "QuickStartDialog"} <= set(stub_dialogs)
    quit_action = next(a for a in menu_actions(window) if a.text().replace("&", "") == LAST)
    quit_action.trigger()
    assert not window.isVisible()


def test_every_control_with_a_session_open(qtbot, window, tmp_path, stub_dialogs):
    session = tiny_session(tmp_path / "sessions")
    window.sessions_tab.refresh()
    window.state.set_session(session)
    window.diagnose_tab.candidate_effects = ["coulomb_friction"]    # a quick ranking
    fired = click_every_button(qtbot, window) + trigger_every_action(qtbot, window)
    assert "Fit: Fit" in " | ".join(fired) or any(f.startswith("Fit: ") for f in fired), fired
    assert any(f.startswith("Diagnose: ") for f in fired), fired
    assert window.state.session is not None
