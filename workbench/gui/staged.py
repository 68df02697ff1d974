"""Drawing in steps, one per event-loop turn.

Filling several pyqtgraph views at once and painting them in one pass keeps the GUI thread busy
for longer than the window may freeze (100 ms). `Stages.run([...])` calls each step from its own
zero-delay timer, so Qt paints the views a step has changed, and handles input, before the next
step starts. A new `run` drops the steps of the previous one that have not run yet.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence

from PySide6.QtCore import QObject, QTimer


class Stages(QObject):
    def __init__(self, parent: QObject | None = None):
        super().__init__(parent)
        self._steps: list[Callable[[], None]] = []
        self._timer = QTimer(self)
        self._timer.setSingleShot(True)
        self._timer.setInterval(0)
        self._timer.timeout.connect(self._next)

    def run(self, steps: Sequence[Callable[[], None]]) -> None:
        self._steps = list(steps)
        self._timer.start()

    @property
    def pending(self) -> bool:
        return bool(self._steps)

    def _next(self) -> None:
        if not self._steps:
            return
        step = self._steps.pop(0)
        if self._steps:
            self._timer.start()
        step()
