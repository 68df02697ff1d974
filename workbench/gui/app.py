"""Application start-up: `main()` builds the QApplication, the shared state and the window."""
from __future__ import annotations

import sys
from pathlib import Path


def make_app(argv=None):
    from PySide6.QtWidgets import QApplication

    app = QApplication.instance() or QApplication(list(argv or sys.argv[:1]))
    app.setOrganizationName("damper-workbench")
    app.setApplicationName("workbench")
    return app


def screenshot_tabs(window, folder: str | Path) -> list[Path]:
    """Grab every tab of `window` into `folder/<tab>.png` (used by `workbench gui
    --screenshot-dir` and the docs)."""
    from PySide6.QtWidgets import QApplication

    from workbench.gui.main_window import TAB_NAMES

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for k, name in enumerate(TAB_NAMES):
        window.tabs.setCurrentIndex(k)
        for _ in range(5):
            QApplication.processEvents()
        path = folder / f"{name.lower()}.png"
        window.grab().save(str(path))
        out.append(path)
    return out


def main(argv=None, *, session: str | None = None, backend: str = "sim",
         screenshot_dir: str | None = None, settle_ms: int = 1500) -> int:
    """Run the GUI. With `screenshot_dir`, grab every tab after `settle_ms` and quit."""
    from PySide6.QtCore import QTimer

    from workbench.gui.main_window import MainWindow
    from workbench.gui.state import AppState

    app = make_app(argv)
    state = AppState()
    window = MainWindow(state, backend=backend)
    window.show()          # MainWindow has already loaded the heavy modules (workbench.warmup)
    if session:
        window.open_session(session)
    if screenshot_dir:
        def grab_and_quit():
            for p in screenshot_tabs(window, screenshot_dir):
                print(p)
            window.close()
            app.quit()

        QTimer.singleShot(settle_ms, grab_and_quit)
    return int(app.exec())


if __name__ == "__main__":
    sys.exit(main())
