"""The start-up window: drawn within a second or two, it shows how far loading has got while
the heavy modules and compiled kernels load (10–20 s on a fresh install, when numba compiles
them), then gives way to the main window.

Loading runs on the GUI thread, one step per event-loop turn, because loading compiled code
holds Python's GIL: in a thread it would freeze this window just the same.
"""
from __future__ import annotations

import importlib
import time
from collections.abc import Callable

from PySide6.QtCore import Qt
from PySide6.QtWidgets import QApplication, QLabel, QProgressBar, QVBoxLayout, QWidget

#: (module to import, what the user reads while it loads), in import order
STEPS = (("pyqtgraph", "plotting library"),
         ("fits.spencer.kernel", "Spencer model kernel"),
         ("fits.model.damper", "damper model and effect catalogue"),
         ("fits.estimation.fit", "fitting engine"),
         ("fits.diagnosis.ranking", "diagnosis"),
         ("workbench.vehicle.simulator", "ride simulator"),
         ("workbench.gui.main_window", "window"))


class StartupWindow(QWidget):
    def __init__(self):
        super().__init__(None, Qt.Window)
        self.setWindowTitle("MR damper workbench — starting")
        layout = QVBoxLayout(self)
        title = QLabel("<h2>MR damper workbench</h2>")
        self.message = QLabel("starting…")
        self.progress = QProgressBar()
        self.progress.setRange(0, len(STEPS) + 1)
        self.elapsed = QLabel("")
        for w in (title, self.message, self.progress, self.elapsed):
            layout.addWidget(w)
        self.resize(480, 160)
        self._t0 = time.monotonic()
        self.messages: list[str] = []

    def show_step(self, k: int, text: str) -> None:
        self.messages.append(text)
        self.message.setText(text)
        self.progress.setValue(k)
        self.elapsed.setText(f"{time.monotonic() - self._t0:.0f} s; the first start after an "
                             "install compiles the kernels (about 20 s), later starts load "
                             "them from the cache")
        self.repaint()
        QApplication.processEvents()


def load_with_progress(window: StartupWindow, warm_up: Callable[[], None] | None = None) -> None:
    """Import every heavy module, then warm the kernels up, telling `window` each step."""
    for k, (module, what) in enumerate(STEPS):
        window.show_step(k, f"loading the {what}…")
        importlib.import_module(module)
    window.show_step(len(STEPS), "running each kernel once…")
    if warm_up is None:
        from workbench.warmup import warm_up
    warm_up()
    window.show_step(len(STEPS) + 1, "opening the window…")
