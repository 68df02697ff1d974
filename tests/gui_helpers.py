"""Driving the window as a person does: clicks, keys, and answers to modal dialogs."""
from __future__ import annotations

from PySide6.QtCore import Qt, QTimer
from PySide6.QtWidgets import QApplication, QDialogButtonBox, QLineEdit


def click(qtbot, button) -> None:
    """A left click on an enabled, visible button (a dead or hidden one fails here)."""
    assert button.isEnabled(), f"{button.text()!r} is disabled"
    assert button.isVisible(), f"{button.text()!r} is not on screen"
    qtbot.mouseClick(button, Qt.LeftButton)


def answer_next_dialog(qtbot, fill=None, *, button=QDialogButtonBox.Ok, timeout_ms=30_000):
    """When the next modal dialog opens, call `fill(dialog)` and press its `button`.

    Call before the click that opens the dialog; the dialog's own event loop runs the timer."""
    state = {"waited_ms": 0}

    def poll():
        dialog = QApplication.activeModalWidget()
        if dialog is None:
            state["waited_ms"] += 20
            if state["waited_ms"] < timeout_ms:
                QTimer.singleShot(20, poll)
            return
        if fill is not None:
            fill(dialog)
        box = dialog.findChild(QDialogButtonBox)
        qtbot.mouseClick(box.button(button), Qt.LeftButton)

    QTimer.singleShot(0, poll)


def type_into(qtbot, line_edit: QLineEdit, text: str) -> None:
    line_edit.setFocus()
    line_edit.selectAll()
    qtbot.keyClicks(line_edit, text)


def click_tab(qtbot, tabs, name: str) -> None:
    """A click on the tab bar's tab called `name`."""
    names = [tabs.tabText(k).replace("&", "") for k in range(tabs.count())]
    bar = tabs.tabBar()
    qtbot.mouseClick(bar, Qt.LeftButton, pos=bar.tabRect(names.index(name)).center())
    assert tabs.currentIndex() == names.index(name)


def click_row(qtbot, table, row: int) -> None:
    """A click on the first cell of `row` of a QTableWidget."""
    table.scrollToItem(table.item(row, 0))
    rect = table.visualItemRect(table.item(row, 0))
    qtbot.mouseClick(table.viewport(), Qt.LeftButton, pos=rect.center())
