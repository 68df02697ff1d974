"""Application start-up: `main()` builds the QApplication, the shared state and the window."""
from __future__ import annotations

import sys
import time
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
    import os

    from PySide6.QtCore import QTimer

    from workbench.gui.startup import StartupWindow, load_with_progress

    app = make_app(argv)
    startup = StartupWindow()
    startup.show()         # drawn before anything heavy loads
    startup.show_step(0, "starting…")
    report = os.environ.get("WORKBENCH_STARTUP_REPORT")      # benchmarks.startup reads it
    if report:
        print(f"startup-window-drawn {time.time():.3f}", flush=True)
    load_with_progress(startup)
    from workbench.gui.main_window import MainWindow
    from workbench.gui.state import AppState

    window = MainWindow(AppState(), backend=backend)
    window.show()
    startup.close()
    if report:
        def drawn_and_quit():
            print(f"main-window-drawn {time.time():.3f}", flush=True)
            window.close()
            app.quit()
        QTimer.singleShot(0, drawn_and_quit)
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
