"""The main window: five tabs (Rig, Sessions, Fit, Diagnose, Simulator), menus, shortcuts,
status bar, remembered geometry. Tabs talk only through `AppState`."""
from __future__ import annotations

import sys
from pathlib import Path

import pyqtgraph as pg
from PySide6.QtCore import QByteArray
from PySide6.QtGui import QAction, QKeySequence
from PySide6.QtWidgets import QFileDialog, QMainWindow, QMessageBox, QTabWidget, QWidget

from workbench.gui import workers
from workbench.gui.characterise_tab import CharacteriseTab
from workbench.gui.diagnose_tab import DiagnoseTab
from workbench.gui.dialogs import AboutDialog, QuickStartDialog
from workbench.gui.fit_tab import FitTab
from workbench.gui.plots import export_widget, use_qt_svg_export
from workbench.gui.population_tab import PopulationTab
from workbench.gui.rig_tab import RigTab
from workbench.gui.sessions_tab import SessionsTab
from workbench.gui.signals import on_click
from workbench.gui.simulator_tab import SimulatorTab
from workbench.gui.state import AppState
from workbench.warmup import warm_up

GUI_SWITCH_INTERVAL_S = 0.001

TAB_NAMES = ("Rig", "Sessions", "Fit", "Diagnose", "Characterise", "Simulator", "Population")

pg.setConfigOptions(antialias=False, background="w", foreground="k")


def plot_views(widget: QWidget) -> list[pg.GraphicsView]:
    """The visible pyqtgraph views inside a widget, in layout order."""
    return [v for v in widget.findChildren(pg.GraphicsView) if v.isVisibleTo(widget)]


class MainWindow(QMainWindow):
    def __init__(self, state: AppState | None = None, *, backend: str = "sim", parent=None):
        super().__init__(parent)
        # Worker threads (acquisition, fits) run Python between compiled calls; a short GIL
        # switch interval hands the GIL back to the GUI thread within a few ms (default 5 ms,
        # and a waiting thread may lose several rounds on a busy machine).
        sys.setswitchinterval(GUI_SWITCH_INTERVAL_S)
        warm_up()            # compiled kernels load here, not later in a thread while shown
        workers.job_process()     # spawns the fits' and diagnosis's process; it warms up alone
        use_qt_svg_export()
        self.state = state or AppState()
        self.settings = self.state.settings
        self.setWindowTitle("MR damper workbench")
        self.tabs = QTabWidget()
        self.rig_tab = RigTab(self.state, backend=backend)
        self.sessions_tab = SessionsTab(self.state)
        self.fit_tab = FitTab(self.state)
        self.diagnose_tab = DiagnoseTab(self.state)
        self.characterise_tab = CharacteriseTab(self.state)
        self.simulator_tab = SimulatorTab(self.state)
        self.population_tab = PopulationTab(self.state)
        for tab, name in zip((self.rig_tab, self.sessions_tab, self.fit_tab, self.diagnose_tab,
                              self.characterise_tab, self.simulator_tab, self.population_tab),
                             TAB_NAMES):
            self.tabs.addTab(tab, name)
        self.setCentralWidget(self.tabs)
        self.statusBar().showMessage("ready")
        self.state.status.connect(lambda text: self.statusBar().showMessage(text, 15000))
        self.state.session_changed.connect(self._session_changed)
        self.sessions_tab.opened_for_fitting.connect(
            lambda _session: self.tabs.setCurrentWidget(self.fit_tab))
        self._build_menus()
        self._restore()

    # --- menus ----------------------------------------------------------------------------------
    def _action(self, menu, text, slot, shortcut=None, checkable=False) -> QAction:
        a = QAction(text, self)
        if shortcut:
            a.setShortcut(QKeySequence(shortcut))
        a.setCheckable(checkable)
        if checkable:
            a.toggled.connect(slot)          # the slot takes the new checked state
        else:
            on_click(a.triggered, slot)
        menu.addAction(a)
        return a

    def _build_menus(self) -> None:
        bar = self.menuBar()
        file = bar.addMenu("&File")
        self.open_action = self._action(file, "&Open session…", self.open_session_dialog,
                                        "Ctrl+O")
        self.recent_menu = file.addMenu("Recent sessions")
        self.recent_menu.aboutToShow.connect(self._fill_recent)
        self._action(file, "&Import files…", lambda: self.sessions_tab.import_dialog(), "Ctrl+I")
        file.addSeparator()
        self.export_action = self._action(file, "&Export plot…", self.export_plot_dialog, "Ctrl+E")
        file.addSeparator()
        self._action(file, "&Quit", self.close, "Ctrl+Q")
        view = bar.addMenu("&View")
        self.tab_actions = []
        for k, name in enumerate(TAB_NAMES):
            self.tab_actions.append(self._action(view, f"&{k + 1} {name}",
                                                 lambda k=k: self.tabs.setCurrentIndex(k),
                                                 f"Ctrl+{k + 1}"))
        view.addSeparator()
        self.effects_action = self._action(view, "Simulator hidden effects (demo)",
                                           self.rig_tab.set_effects_visible, "Ctrl+Shift+E",
                                           checkable=True)
        self._action(view, "Auto-range plots", self._auto_range, "Ctrl+0")
        help_ = bar.addMenu("&Help")
        self._action(help_, "&Quick start", self.quick_start, "F1")
        self._action(help_, "&About", self.about)

    def _fill_recent(self) -> None:
        self.recent_menu.clear()
        recent = self.state.recent_sessions()
        if not recent:
            self.recent_menu.addAction("(none)").setEnabled(False)
        for path in recent:
            on_click(self.recent_menu.addAction(path).triggered,
                     lambda p=path: self.open_session(p))

    # --- actions --------------------------------------------------------------------------------
    def open_session_dialog(self) -> None:
        path = QFileDialog.getExistingDirectory(self, "Open session",
                                                str(self.sessions_tab.folder()))
        if path:
            self.open_session(path)

    def open_session(self, path) -> None:
        """Open a session (off-thread) and show it in the Sessions tab."""
        path = Path(path)
        if path.parent.is_dir() and path.parent.resolve() != self.sessions_tab.folder().resolve():
            self.sessions_tab.set_folder(path.parent)
        self.sessions_tab.select(path)
        self.sessions_tab.open_path(path)

    def _session_changed(self, session) -> None:
        if session is not None:
            self.setWindowTitle(f"MR damper workbench — {session.session_id}")

    def current_plot_view(self) -> pg.GraphicsView | None:
        views = plot_views(self.tabs.currentWidget())
        return views[0] if views else None

    def export_plot_dialog(self) -> None:
        view = self.current_plot_view()
        if view is None:
            QMessageBox.information(self, "Export plot", "this tab shows no plot")
            return
        folder = str(self.settings.value("folders/export", "") or "")
        name = TAB_NAMES[self.tabs.currentIndex()].lower()
        path, _ = QFileDialog.getSaveFileName(self, "Export plot", str(Path(folder) / f"{name}.png"),
                                              "PNG image (*.png);;SVG vector (*.svg)")
        if path:
            export_widget(view, path)
            self.settings.setValue("folders/export", str(Path(path).parent))
            self.state.status.emit(f"plot written to {path}")

    def _auto_range(self) -> None:
        from workbench.gui.live_plot import LivePlot

        for live in self.tabs.currentWidget().findChildren(LivePlot):
            live.follow()
        for view in plot_views(self.tabs.currentWidget()):
            if isinstance(view.parentWidget(), LivePlot):
                continue
            for item in view.scene().items():
                if isinstance(item, pg.ViewBox):
                    item.enableAutoRange()

    def about(self) -> None:
        AboutDialog(self).exec()

    def quick_start(self) -> None:
        QuickStartDialog(self).exec()

    # --- settings -------------------------------------------------------------------------------
    def _restore(self) -> None:
        geometry = self.settings.value("window/geometry")
        if isinstance(geometry, QByteArray) and not geometry.isEmpty():
            self.restoreGeometry(geometry)
        else:
            self.resize(1560, 960)
        try:
            self.tabs.setCurrentIndex(int(self.settings.value("window/tab", 0)))
        except (TypeError, ValueError):
            pass

    def closeEvent(self, event) -> None:
        if self.rig_tab.is_running():
            answer = QMessageBox.question(self, "Quit", "An acquisition is running. Stop it "
                                          "(the rig goes to its safe state) and quit?")
            if answer != QMessageBox.Yes:
                event.ignore()
                return
        self.rig_tab.shutdown()
        self.settings.setValue("window/geometry", self.saveGeometry())
        self.settings.setValue("window/tab", self.tabs.currentIndex())
        self.settings.sync()
        super().closeEvent(event)
