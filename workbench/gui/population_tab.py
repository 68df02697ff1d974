"""Population tab: a batch's results (`workbench batch ... --out RESULTS.parquet`) as the
distribution of each parameter per current across dampers, the outliers (median and MAD, see
workbench/batch/population.py) in red, and a table of the dampers, most outlying first.
Double-click a damper (or select it and press "Open session") to open its session for fitting.

A thin view over `workbench.batch.population`: the file is read and the session opened off the
GUI thread (workbench.gui.workers), the figures come from `population.strip_data`.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import Qt, Signal
from PySide6.QtGui import QBrush, QColor
from PySide6.QtWidgets import (
    QAbstractItemView,
    QComboBox,
    QFileDialog,
    QHBoxLayout,
    QHeaderView,
    QLabel,
    QMessageBox,
    QPushButton,
    QSplitter,
    QTableWidget,
    QTableWidgetItem,
    QVBoxLayout,
    QWidget,
)

from workbench.batch.population import K_DEFAULT, Population, load_population, strip_data
from workbench.gui import workers
from workbench.gui.signals import on_click
from workbench.gui.state import AppState

COLUMNS = (("damper", "damper_id"), ("session", "session_id"), ("status", "status"),
           ("outliers", "outliers"), ("worst", "worst"), ("max |z|", "max_abs_z"),
           ("verdict", "verdict"), ("held-out NRMSE", "validation_nrmse"),
           ("flagged", "flagged"), ("reason", "reason"), ("path", "session_path"))
NORMAL_BRUSH = (31, 119, 180, 170)
OUTLIER_BRUSH = (214, 39, 40, 230)
SELECTED_PEN = pg.mkPen((0, 0, 0), width=2)
OUTLIER_ROW = QColor(253, 232, 232)
FAILED_ROW = QColor(235, 235, 235)


def open_session_loaded(path):
    """Open a session and read its samples (off the GUI thread)."""
    from sessions.store import open_session

    s = open_session(path)
    _ = s.samples
    return s


def _text(value) -> str:
    if isinstance(value, float):
        return f"{value:.4g}" if math.isfinite(value) else ""
    return "" if value is None else str(value)


class PopulationTab(QWidget):
    results_loaded = Signal(object)       # workbench.batch.population.Population
    job_finished = Signal(str)            # "load" or "open", when it ended (done or failed)

    def __init__(self, state: AppState, parent: QWidget | None = None, *, k: float = K_DEFAULT,
                 judged=None):
        super().__init__(parent)
        self.state = state
        self.k = float(k)
        self.judged = None if judged is None else tuple(judged)   # parameters whose outliers count
        self.population: Population | None = None
        self._jobs: list = []
        self._busy = 0
        self._summary = "No results loaded."

        self.open_button = QPushButton("Open results…")
        self.open_button.setToolTip("a RESULTS.parquet written by `workbench batch`")
        self.parameter_box = QComboBox()
        self.parameter_box.setToolTip("parameter shown per current")
        self.session_button = QPushButton("Open session")
        self.session_button.setToolTip("open the selected damper's session for fitting")
        self.session_button.setEnabled(False)
        self.report_button = QPushButton("Save report…")
        self.report_button.setToolTip("the population as one HTML page")
        self.report_button.setEnabled(False)
        self.message = QLabel("No results loaded.")
        self.message.setWordWrap(True)

        bar = QHBoxLayout()
        bar.addWidget(self.open_button)
        bar.addWidget(QLabel("Parameter:"))
        bar.addWidget(self.parameter_box, 1)
        bar.addWidget(self.session_button)
        bar.addWidget(self.report_button)

        self.plot = pg.PlotWidget(background="w")
        self.plot.showGrid(y=True, alpha=0.3)
        self.plot.getAxis("left").enableAutoSIPrefix(False)     # the label carries the unit
        self.plot.setMinimumHeight(220)
        self.scatter = pg.ScatterPlotItem(size=9, pxMode=True, hoverable=True)
        self.plot.addItem(self.scatter)
        self._box_items: list = []

        self.table = QTableWidget(0, len(COLUMNS))
        self.table.setHorizontalHeaderLabels([c for c, _ in COLUMNS])
        self.table.setSelectionBehavior(QAbstractItemView.SelectRows)
        self.table.setSelectionMode(QAbstractItemView.SingleSelection)
        self.table.setEditTriggers(QAbstractItemView.NoEditTriggers)
        self.table.horizontalHeader().setSectionResizeMode(QHeaderView.ResizeToContents)
        self.table.horizontalHeader().setStretchLastSection(True)
        self.table.verticalHeader().setVisible(False)

        split = QSplitter(Qt.Vertical)
        split.addWidget(self.plot)
        split.addWidget(self.table)
        split.setStretchFactor(0, 3)
        split.setStretchFactor(1, 2)
        layout = QVBoxLayout(self)
        layout.addLayout(bar)
        layout.addWidget(self.message)
        layout.addWidget(split, 1)

        on_click(self.open_button.clicked, self.open_dialog)
        on_click(self.session_button.clicked, self.open_selected)
        on_click(self.report_button.clicked, self.save_report_dialog)
        self.parameter_box.currentIndexChanged.connect(lambda _i: self._draw())
        self.table.cellDoubleClicked.connect(lambda row, _c: self.open_row(row))
        self.table.itemSelectionChanged.connect(self._selection_changed)
        self.scatter.sigClicked.connect(self._point_clicked)

    # --- state ---------------------------------------------------------------------------------
    @property
    def idle(self) -> bool:
        return self._busy == 0

    def selected_row(self) -> int | None:
        rows = self.table.selectionModel().selectedRows() if self.table.selectionModel() else []
        return rows[0].row() if rows else None

    # --- loading -------------------------------------------------------------------------------
    def open_dialog(self) -> None:
        start = self.state.settings.value("population/dir", "") or str(Path.home())
        path, _ = QFileDialog.getOpenFileName(self, "Open batch results", str(start),
                                              "Batch results (*.parquet);;All files (*)")
        if path:
            self.state.settings.setValue("population/dir", str(Path(path).parent))
            self.load(path)

    def load(self, path) -> None:
        """Read a results file off the GUI thread, then show it."""
        self.message.setText(f"reading {path}…")
        self._run("load", load_population, str(path), on_done=self.show_population, k=self.k,
                  judged=self.judged)

    def show_population(self, pop: Population) -> None:
        self.population = pop
        n_ok = int((pop.results["status"] == "ok").sum())
        n_out = int((pop.dampers["outliers"] > 0).sum()) if len(pop.dampers) else 0
        other = f"; {len(pop.other_sets)} other result set(s) in the file not shown" \
            if pop.other_sets else ""
        self._summary = (
            f"{pop.source}: {pop.task}, settings {pop.settings_hash[:12]}: {n_ok} session(s), "
            f"{len(pop.results) - n_ok} failed; {n_out} damper(s) with outliers "
            f"(|x − median| > {pop.k:g} · 1.4826 · MAD; β, γ on log10){other}")
        self.message.setText(self._summary)
        self.parameter_box.blockSignals(True)
        self.parameter_box.clear()
        for p in pop.parameters:
            self.parameter_box.addItem(p if pop.varies(p) else f"{p} (held)", p)
        self.parameter_box.blockSignals(False)
        self._fill_table()
        self._draw()
        self.report_button.setEnabled(True)
        self.state.status.emit(f"population: {n_ok} session(s) from {pop.source}")
        self.results_loaded.emit(pop)

    def _fill_table(self) -> None:
        df = self.population.dampers
        self.table.setRowCount(len(df))
        for r, (_, row) in enumerate(df.iterrows()):
            colour = FAILED_ROW if row.get("status") != "ok" else (
                OUTLIER_ROW if row.get("outliers", 0) else None)
            for c, (_, key) in enumerate(COLUMNS):
                item = QTableWidgetItem(_text(row.get(key)) if key in df.columns else "")
                if colour is not None:
                    item.setBackground(QBrush(colour))
                self.table.setItem(r, c, item)
        self._selection_changed()

    # --- the plot ------------------------------------------------------------------------------
    def _draw(self) -> None:
        for item in self._box_items:
            self.plot.removeItem(item)
        self._box_items = []
        self.scatter.clear()
        parameter = self.parameter_box.currentData()
        if self.population is None or not parameter:
            return
        s = strip_data(self.population, parameter)
        for k, b in enumerate(s.boxes):
            if not math.isfinite(b["median"]):
                continue
            w = 0.3
            box = pg.PlotDataItem([k - w, k + w, k + w, k - w, k - w],
                                  [b["q1"], b["q1"], b["q3"], b["q3"], b["q1"]],
                                  pen=pg.mkPen((90, 90, 90), width=1))
            median = pg.PlotDataItem([k - w, k + w], [b["median"]] * 2,
                                     pen=pg.mkPen((30, 30, 30), width=2))
            whisk = pg.PlotDataItem([k, k, np.nan, k, k], [b["low"], b["q1"], np.nan, b["q3"],
                                                           b["high"]],
                                    pen=pg.mkPen((90, 90, 90), width=1), connect="finite")
            for item in (box, median, whisk):
                self.plot.addItem(item)
                self._box_items.append(item)
        spots = [{"pos": (x, y), "data": int(row), "brush": pg.mkBrush(*(
                  OUTLIER_BRUSH if out else NORMAL_BRUSH)), "size": 12 if out else 8}
                 for x, y, out, row in zip(s.x, s.y, s.outlier, s.damper_row)
                 if math.isfinite(y)]
        self.scatter.addPoints(spots)
        for x, y, out, label in zip(s.x, s.y, s.outlier, s.labels):
            if out and math.isfinite(y):
                text = pg.TextItem(label, color=OUTLIER_BRUSH[:3], anchor=(0, 1))
                text.setPos(x, y)
                self.plot.addItem(text)
                self._box_items.append(text)
        self.plot.getAxis("bottom").setTicks([[(k, f"{c:g} A") for k, c in enumerate(s.currents)]])
        self.plot.setLabel("bottom", "current")
        self.plot.setLabel("left", f"log10 {parameter} [{s.unit}]" if s.log else
                           f"{parameter} [{s.unit}]")
        self.plot.setXRange(-0.6, len(s.currents) - 0.4, padding=0)
        self.plot.enableAutoRange(axis="y")
        self._mark_selected()

    def _point_clicked(self, _item, points, *_ev) -> None:
        if len(points):
            row = int(points[0].data())
            if row >= 0:
                self.table.selectRow(row)
                self.table.scrollToItem(self.table.item(row, 0))

    def _mark_selected(self) -> None:
        row = self.selected_row()
        for p in self.scatter.points():
            p.setPen(SELECTED_PEN if row is not None and p.data() == row else pg.mkPen(None))

    def _selection_changed(self) -> None:
        row = self.selected_row()
        ok = (row is not None and self.population is not None
              and row < len(self.population.dampers)
              and self.population.dampers.iloc[row]["status"] == "ok")
        self.session_button.setEnabled(bool(ok) and self.idle)
        self._mark_selected()

    # --- opening a damper's session ------------------------------------------------------------
    def open_selected(self) -> None:
        row = self.selected_row()
        if row is not None:
            self.open_row(row)

    def open_row(self, row: int) -> None:
        if self.population is None or not 0 <= row < len(self.population.dampers):
            return
        path = self.population.path_of(row)

        def done(session):
            self.state.set_session(session)
            self.state.status.emit(f"opened {session.session_id} from the population")

        self.message.setText(f"opening {path}…")
        self._run("open", open_session_loaded, path, on_done=done)

    # --- the report ----------------------------------------------------------------------------
    def save_report_dialog(self) -> None:
        if self.population is None:
            return
        start = self.state.settings.value("population/dir", "") or str(Path.home())
        path, _ = QFileDialog.getSaveFileName(self, "Save population report",
                                              str(Path(start) / "population.html"),
                                              "HTML (*.html)")
        if path:
            from workbench.batch.population import write_report
            self._run("report", write_report, self.population, path,
                      on_done=lambda p: self.state.status.emit(f"population report: {p}"))

    # --- jobs ----------------------------------------------------------------------------------
    def _run(self, name: str, fn, *args, on_done, **kwargs) -> None:
        self._busy += 1
        self.open_button.setEnabled(False)
        self.session_button.setEnabled(False)

        def finish():
            self._busy -= 1
            self.open_button.setEnabled(self._busy == 0)
            self._selection_changed()
            self.job_finished.emit(name)

        def done(result):
            self.message.setText(self._summary)
            try:
                on_done(result)
            finally:
                finish()

        def failed(msg):
            text = msg.split(": ", 1)[-1]
            self.message.setText(f"{name} failed: {text}")
            self.state.status.emit(f"population: {name} failed: {text}")
            QMessageBox.warning(self, f"Population: {name}", text)
            finish()

        self._jobs = self._jobs[-8:]
        self._jobs.append(workers.start(fn, *args, on_done=done, on_error=failed, **kwargs))
