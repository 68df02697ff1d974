"""Characterise tab: what a damper dynamometer's software shows, for the open session.

It runs what `workbench characterise` runs (fits.characterise, in the job process) and shows
the peak force against peak velocity per current (rebound and compression), the
force–displacement loops with their energy, the MR figures (dynamic range, current-step
response), gas force, friction and temperature, and a spec's pass/fail rows, overlaid on the
characteristic. Spec files, comparison sessions, exported tables and the report are chosen
with file dialogs; every button is connected through `workbench.gui.signals.on_click`.

    tab = CharacteriseTab(state)          # state: workbench.gui.state.AppState
"""
from __future__ import annotations

import html
import math
from pathlib import Path

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import Qt
from PySide6.QtGui import QColor
from PySide6.QtWidgets import (
    QAbstractItemView,
    QCheckBox,
    QComboBox,
    QDoubleSpinBox,
    QFileDialog,
    QFormLayout,
    QGroupBox,
    QHBoxLayout,
    QHeaderView,
    QLabel,
    QProgressBar,
    QPushButton,
    QSpinBox,
    QSplitter,
    QTableWidget,
    QTableWidgetItem,
    QTabWidget,
    QTextBrowser,
    QVBoxLayout,
    QWidget,
)

import fits.characterise  # noqa: F401 - at start-up, not first in a job
from workbench.gui import workers
from workbench.gui.plots import styled_plot
from workbench.gui.signals import on_click
from workbench.gui.staged import Stages
from workbench.gui.state import AppState

VERDICT_COLOURS = {"PASS": (216, 245, 216), "FAIL": (249, 208, 208)}
MISSING_COLOUR = (232, 232, 232)
PASS_PEN = (44, 160, 44)
FAIL_PEN = (214, 39, 40)
GREY_PEN = (150, 150, 150)
STEP_COLOURS = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
                (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207)]
SPEC_COLUMNS = ("verdict", "item", "condition", "target", "measured", "note")
LOOP_COLUMNS = ("peak velocity [m/s]", "energy [J]", "c_eq [N·s/m]", "power [W]",
                "fullness", "δ [%]", "empty stroke [mm]")


def level_colours(n: int) -> list[tuple[int, int, int]]:
    """Distinct colours for n current levels, dark (low current) to light (high)."""
    cmap = pg.colormap.get("viridis")
    return [tuple(int(255 * c) for c in cmap.mapToFloat(0.05 + 0.8 * k / max(n - 1, 1))[:3])
            for k in range(n)]


def fmt(v, digits: int = 4) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    return f"{v:.{digits}g}" if isinstance(v, float) else str(v)


def summary_html(result) -> str:
    """The key figures as a short HTML list (what the technician reads first)."""
    row = result.summary_row()
    lines = [f"<b>{len(result.points)}</b> characteristic points from <b>{len(result.loops)}"
             f"</b> steps; forces {'net of the gas force' if result.gas_subtracted else 'as recorded'}"]
    if result.gas is not None:
        lines.append(f"gas force <b>{result.gas.gas_force_mid_N:.1f} N</b> at mid-stroke, "
                     f"{result.gas.stiffness_N_m:.0f} N/m")
    f = result.friction
    if f is not None:
        extra = (f" ({f.friction_zero_speed_N:.1f} N at zero speed)"
                 if f.friction_zero_speed_N is not None else "")
        lines.append(f"friction <b>{f.friction_N:.1f} N</b> at {f.speed_m_s * 1e3:.3g} mm/s{extra}")
    if row.get("fluctuation_max_pct") is not None:
        lines.append(f"largest fluctuation δ {row['fluctuation_max_pct']:.2f} %")
    if row.get("empty_stroke_max_m") is not None:
        lines.append(f"largest empty stroke {row['empty_stroke_max_m'] * 1e3:.3f} mm")
    if result.dynamic_range:
        lines.append(f"dynamic range {row['dynamic_range_min']:.2f}–{row['dynamic_range_max']:.2f}")
    if row.get("response_time_median_s") is not None:
        lines.append(f"step response t10→t90 <b>{row['response_time_median_s'] * 1e3:.1f} ms"
                     f"</b> (median of {sum(s.reliable for s in result.steps)})")
    if row.get("hysteresis_max_pct") is not None:
        lines.append(f"largest up/down hysteresis {row['hysteresis_max_pct']:.2f} % of range")
    if row.get("thermal_fade_pct_per_K") is not None:
        lines.append(f"thermal fade {row['thermal_fade_pct_per_K']:+.3f} %/K over "
                     f"{row['temperature_min_C']:.1f}–{row['temperature_max_C']:.1f} °C")
    elif row.get("temperature_min_C") is not None:
        lines.append(f"temperature {row['temperature_min_C']:.1f}–{row['temperature_max_C']:.1f} °C")
    notes = "".join(f'<p style="color:#a05000">⚠ {html.escape(n)}</p>' for n in result.notes)
    return "<p>" + "<br>".join(lines) + "</p>" + notes


class CharacteriseTab(QWidget):
    """The lab view of the open session (see the module docstring)."""

    def __init__(self, state: AppState, parent=None):
        super().__init__(parent)
        self.state = state
        self.job = None
        self._job_path = ""                  # the session a characterisation job runs on
        self.result = None
        self.others: list = []               # (label, result) of compared sessions
        self.spec_path: Path | None = None
        self.compare_paths: list[Path] = []
        self.stages = Stages(self)
        self._build()
        state.session_changed.connect(self.on_session)
        self.on_session(state.session)

    # -- layout ---------------------------------------------------------------------------
    def _build(self) -> None:
        controls = QWidget()
        form = QVBoxLayout(controls)
        rule = QGroupBox("Evaluation")
        rf = QFormLayout(rule)
        self.window = QDoubleSpinBox()
        self.window.setRange(0.5, 25.0)
        self.window.setSingleStep(0.5)
        self.window.setValue(5.0)
        self.window.setSuffix(" % of stroke")
        self.window.setToolTip("half-width of the window around mid-stroke where the force at "
                               "peak velocity is read")
        rf.addRow("window ±", self.window)
        self.warmup = QSpinBox()
        self.warmup.setRange(-1, 100)
        self.warmup.setValue(-1)
        self.warmup.setSpecialValueText("protocol's")
        self.warmup.setToolTip("cycles skipped at the start of every step")
        rf.addRow("warm-up cycles", self.warmup)
        self.compression = QComboBox()
        self.compression.addItem("negative velocity", "negative_velocity")
        self.compression.addItem("positive velocity", "positive_velocity")
        self.compression.setToolTip("the velocity sign of the compression stroke on this rig")
        rf.addRow("compression is", self.compression)
        self.subtract_gas = QCheckBox("subtract the measured gas force")
        self.subtract_gas.setChecked(True)
        rf.addRow(self.subtract_gas)
        form.addWidget(rule)
        row = QHBoxLayout()
        self.run_button = QPushButton("&Characterise")
        on_click(self.run_button.clicked, self.start)
        self.cancel_button = QPushButton("Cancel")
        self.cancel_button.setEnabled(False)
        on_click(self.cancel_button.clicked, self.cancel)
        row.addWidget(self.run_button)
        row.addWidget(self.cancel_button)
        form.addLayout(row)
        self.progress = QProgressBar()
        self.progress.setRange(0, 1000)
        form.addWidget(self.progress)
        self.message = QLabel("open a session to characterise")
        self.message.setWordWrap(True)
        form.addWidget(self.message)
        spec_box = QGroupBox("Spec")
        sl = QVBoxLayout(spec_box)
        self.spec_label = QLabel("no spec loaded")
        self.spec_label.setWordWrap(True)
        sl.addWidget(self.spec_label)
        row = QHBoxLayout()
        self.spec_button = QPushButton("Load spec…")
        on_click(self.spec_button.clicked, self.spec_dialog)
        self.clear_spec_button = QPushButton("Clear")
        self.clear_spec_button.setEnabled(False)
        on_click(self.clear_spec_button.clicked, self.clear_spec)
        row.addWidget(self.spec_button)
        row.addWidget(self.clear_spec_button)
        sl.addLayout(row)
        form.addWidget(spec_box)
        cmp_box = QGroupBox("Overlay other runs")
        cl = QVBoxLayout(cmp_box)
        self.compare_label = QLabel("none")
        self.compare_label.setWordWrap(True)
        cl.addWidget(self.compare_label)
        row = QHBoxLayout()
        self.compare_button = QPushButton("Add session…")
        on_click(self.compare_button.clicked, self.compare_dialog)
        self.clear_compare_button = QPushButton("Clear")
        self.clear_compare_button.setEnabled(False)
        on_click(self.clear_compare_button.clicked, self.clear_compare)
        row.addWidget(self.compare_button)
        row.addWidget(self.clear_compare_button)
        cl.addLayout(row)
        form.addWidget(cmp_box)
        row = QHBoxLayout()
        self.export_button = QPushButton("Export tables…")
        self.export_button.setToolTip("points.csv, damper_table.csv (a damper for the "
                                      "Simulator) and one .dpr file per current")
        on_click(self.export_button.clicked, self.export_dialog)
        self.report_button = QPushButton("Write report…")
        on_click(self.report_button.clicked, self.report_dialog)
        for b in (self.export_button, self.report_button):
            b.setEnabled(False)
            row.addWidget(b)
        form.addLayout(row)
        self.summary = QTextBrowser()
        self.summary.setOpenLinks(False)
        form.addWidget(self.summary, 1)

        self.pages = QTabWidget()
        self.pages.addTab(self._characteristic_page(), "Characteristic")
        self.pages.addTab(self._loops_page(), "Loops")
        self.pages.addTab(self._mr_page(), "MR response")
        self.pages.addTab(self._gas_page(), "Gas, friction, temperature")
        self.pages.addTab(self._spec_page(), "Spec")

        outer = QSplitter(Qt.Horizontal)
        controls.setMaximumWidth(340)
        outer.addWidget(controls)
        outer.addWidget(self.pages)
        outer.setSizes([320, 1280])
        layout = QHBoxLayout(self)
        layout.setContentsMargins(4, 4, 4, 4)
        layout.addWidget(outer)

    def _plot(self, left: str, bottom: str, title: str = "") -> pg.PlotWidget:
        w = pg.PlotWidget()
        styled_plot(w.getPlotItem(), left=left, bottom=bottom, title=title)
        return w

    def _characteristic_page(self) -> QWidget:
        page = QWidget()
        lay = QVBoxLayout(page)
        self.fv_plot = self._plot("force at peak velocity [N]", "peak velocity [m/s]",
                                  "rebound (solid, ●) and compression (dashed, ■)")
        self.fv_legend = self.fv_plot.getPlotItem().addLegend(offset=(10, 10),
                                                              brush=pg.mkBrush(255, 255, 255, 220))
        lay.addWidget(self.fv_plot)
        return page

    def _loops_page(self) -> QWidget:
        page = QWidget()
        lay = QVBoxLayout(page)
        top = QHBoxLayout()
        top.addWidget(QLabel("current"))
        self.loop_level = QComboBox()
        self.loop_level.currentIndexChanged.connect(lambda *_: self._draw_loops())
        top.addWidget(self.loop_level)
        top.addStretch(1)
        lay.addLayout(top)
        split = QSplitter(Qt.Vertical)
        self.loops_plot = self._plot("force [N]", "displacement [mm]",
                                     "last evaluated cycle of each step")
        self.loops_legend = self.loops_plot.getPlotItem().addLegend(
            offset=(10, 10), brush=pg.mkBrush(255, 255, 255, 220))
        split.addWidget(self.loops_plot)
        self.loops_table = QTableWidget(0, len(LOOP_COLUMNS))
        self.loops_table.setHorizontalHeaderLabels(LOOP_COLUMNS)
        self.loops_table.horizontalHeader().setSectionResizeMode(QHeaderView.Stretch)
        self.loops_table.setEditTriggers(QAbstractItemView.NoEditTriggers)
        self.loops_table.verticalHeader().setVisible(False)
        split.addWidget(self.loops_table)
        split.setSizes([620, 220])
        lay.addWidget(split)
        return page

    def _mr_page(self) -> QWidget:
        page = QWidget()
        lay = QHBoxLayout(page)
        self.range_plot = self._plot("F(I_max) / F(I_min)", "peak velocity [m/s]",
                                     "dynamic range")
        self.range_plot.getPlotItem().addLegend(offset=(-10, 10))
        self.step_plot = self._plot("force response (0 → 1)", "time from t10 of the current [ms]",
                                    "current-step response")
        self.step_legend = self.step_plot.getPlotItem().addLegend(
            offset=(-10, -10), brush=pg.mkBrush(255, 255, 255, 220))
        lay.addWidget(self.range_plot)
        lay.addWidget(self.step_plot)
        return page

    def _gas_page(self) -> QWidget:
        page = QWidget()
        lay = QHBoxLayout(page)
        self.gas_plot = self._plot("force [N]", "displacement [mm]", "gas force (pushing out)")
        self.gas_plot.getPlotItem().addLegend(offset=(10, 10))
        self.friction_plot = self._plot("(F_reb − F_comp) / 2 [N]", "peak velocity [mm/s]",
                                        "friction at low speed")
        self.thermal_plot = self._plot("|force| at peak velocity [N]", "temperature [°C]",
                                       "force against temperature")
        self.thermal_plot.getPlotItem().addLegend(offset=(-10, 10))
        for w in (self.gas_plot, self.friction_plot, self.thermal_plot):
            lay.addWidget(w)
        return page

    def _spec_page(self) -> QWidget:
        page = QWidget()
        lay = QVBoxLayout(page)
        self.verdict = QLabel("no spec")
        self.verdict.setStyleSheet("font-size: 16pt; padding: 4px;")
        lay.addWidget(self.verdict)
        self.spec_table = QTableWidget(0, len(SPEC_COLUMNS))
        self.spec_table.setHorizontalHeaderLabels(SPEC_COLUMNS)
        hh = self.spec_table.horizontalHeader()
        hh.setSectionResizeMode(QHeaderView.ResizeToContents)
        hh.setStretchLastSection(True)
        self.spec_table.setEditTriggers(QAbstractItemView.NoEditTriggers)
        self.spec_table.verticalHeader().setVisible(False)
        lay.addWidget(self.spec_table)
        return page

    # -- state ----------------------------------------------------------------------------
    def on_session(self, session) -> None:
        self.result = None
        self.others = []
        self.run_button.setEnabled(session is not None and self.job is None)
        self.export_button.setEnabled(False)
        self.report_button.setEnabled(False)
        if session is None:
            self.message.setText("open a session to characterise")
        else:
            self.message.setText(f"session {session.metadata.get('session_id', session.path)}: "
                                 "press Characterise")
        self.redraw()

    def settings(self) -> dict:
        """The evaluation settings the controls say (names of fits.characterise.Settings)."""
        s = {"window_fraction": self.window.value() / 100.0,
             "compression": self.compression.currentData(),
             "subtract_gas": self.subtract_gas.isChecked()}
        if self.warmup.value() >= 0:
            s["warmup_cycles"] = self.warmup.value()
        return s

    @property
    def idle(self) -> bool:
        """No job running and every view drawn."""
        return self.job is None and not self.stages.pending

    # -- jobs -----------------------------------------------------------------------------
    def start(self) -> None:
        session = self.state.session
        if session is None:
            self.message.setText("open a session first")
            return
        from fits.characterise.run import characterise_job
        self._busy("characterising…")
        self._job_path = str(session.path)
        self.job = workers.start(characterise_job, str(session.path),
                                 str(self.spec_path) if self.spec_path else None,
                                 self.settings(), tuple(str(p) for p in self.compare_paths),
                                 on_done=self._done, on_error=self._failed,
                                 on_progress=self._progress, on_cancel=self._cancelled,
                                 in_process=True)

    def _busy(self, message: str) -> None:
        for b in (self.run_button, self.export_button, self.report_button):
            b.setEnabled(False)
        self.cancel_button.setEnabled(True)
        self.progress.setValue(0)
        self.message.setText(message)
        self.state.status.emit(f"Characterise: {message}")

    def _done(self, out) -> None:
        session = self.state.session
        if session is None or str(session.path) != self._job_path:
            self._job_over("the session changed while it ran: press Characterise again")
            return
        self.result, self.others = out
        r = self.result
        verdict = f"; spec {r.spec.verdict}" if r.spec is not None else ""
        self._job_over(f"{len(r.points)} characteristic points from {len(r.loops)} steps"
                       f"{verdict}")
        self.export_button.setEnabled(bool(r.points))
        self.report_button.setEnabled(bool(r.points))
        self.redraw()

    def _progress(self, fraction: float, message: str) -> None:
        self.progress.setValue(int(1000 * max(0.0, min(fraction, 1.0))))
        if message:
            self.message.setText(message)

    def _failed(self, message: str) -> None:
        self._job_over(f"failed: {message}")

    def _cancelled(self) -> None:
        self._job_over("cancelled")

    def _job_over(self, message: str) -> None:
        self.job = None
        self.run_button.setEnabled(self.state.session is not None)
        has = self.result is not None and bool(self.result.points)
        self.export_button.setEnabled(has)
        self.report_button.setEnabled(has)
        self.cancel_button.setEnabled(False)
        self.progress.setValue(0 if message.startswith(("failed", "cancelled")) else 1000)
        self.message.setText(message)
        self.state.status.emit(f"Characterise: {message}")

    def cancel(self) -> None:
        if self.job is not None:
            self.job.cancel()
            self.message.setText("cancelling…")

    # -- spec, comparison, files -----------------------------------------------------------
    def load_spec(self, path) -> bool:
        """Check and keep a spec file (used at the next run); False and a message if bad."""
        from fits.characterise.spec import SpecError, load_spec
        try:
            spec = load_spec(path)
        except SpecError as exc:
            self.message.setText(str(exc))
            return False
        self.spec_path = Path(path)
        n = len(spec.targets)
        self.spec_label.setText(f"{spec.name} ({n} target force{'s' if n != 1 else ''}, "
                                f"{sum(len(v) for v in spec.limits.values())} limits)")
        self.clear_spec_button.setEnabled(True)
        self.message.setText("spec loaded: press Characterise")
        return True

    def clear_spec(self) -> None:
        self.spec_path = None
        self.spec_label.setText("no spec loaded")
        self.clear_spec_button.setEnabled(False)

    def add_compare(self, path) -> bool:
        from sessions.store import SessionError, open_session
        try:
            open_session(path)
        except SessionError as exc:
            self.message.setText(str(exc))
            return False
        self.compare_paths.append(Path(path))
        self.compare_label.setText(", ".join(p.name for p in self.compare_paths))
        self.clear_compare_button.setEnabled(True)
        self.message.setText("comparison added: press Characterise")
        return True

    def clear_compare(self) -> None:
        self.compare_paths = []
        self.others = []
        self.compare_label.setText("none")
        self.clear_compare_button.setEnabled(False)
        self.redraw()

    def _start_dir(self, key: str) -> str:
        session = self.state.session
        default = str(session.path.parent) if session is not None else str(Path.home())
        return str(self.state.settings.value(f"characterise/{key}", default))

    def spec_dialog(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Load damper spec", self._start_dir("spec"),
                                              "Spec files (*.toml)")
        if path:
            self.state.settings.setValue("characterise/spec", str(Path(path).parent))
            self.load_spec(path)

    def compare_dialog(self) -> None:
        path = QFileDialog.getExistingDirectory(self, "Session to overlay",
                                                self._start_dir("compare"))
        if path:
            self.state.settings.setValue("characterise/compare", str(Path(path).parent))
            self.add_compare(path)

    def _output_ok(self, folder) -> bool:
        from sessions.store import session_folder_of
        owner = session_folder_of(Path(folder))
        if owner is not None:
            self.message.setText(f"{folder} is inside the session folder {owner}; choose a "
                                 "folder outside it")
            return False
        return True

    def export_to(self, folder) -> list[Path]:
        """points.csv, damper_table.csv and the .dpr files in `folder`."""
        if self.result is None or not self._output_ok(folder):
            return []
        from fits.characterise.export import (
            DamperTableError,
            write_damper_table,
            write_points_csv,
            write_property_files,
        )
        out = Path(folder)
        out.mkdir(parents=True, exist_ok=True)
        files = [write_points_csv(self.result, out / "points.csv")]
        try:
            files.append(write_damper_table(self.result, out / "damper_table.csv"))
            files += write_property_files(self.result, out)
        except DamperTableError as exc:
            self.message.setText(f"points written; no damper table: {exc}")
            return files
        self.message.setText(f"{len(files)} files written to {out} (damper_table.csv is a "
                             "damper for the Simulator)")
        return files

    def report_to(self, folder) -> None:
        """Write the HTML and PDF report into `folder`, in the job process (the PDF takes
        seconds)."""
        if self.result is None or not self._output_ok(folder):
            return
        from fits.characterise.report import write_report
        self._busy(f"writing the report to {folder}…")
        self.job = workers.start(write_report, self.result, str(folder), others=self.others,
                                 pdf=True, on_done=self._reported, on_error=self._failed,
                                 on_cancel=self._cancelled, in_process=True)

    def _reported(self, files) -> None:
        page = next((Path(f) for f in files if Path(f).name == "index.html"), None)
        pdf = any(Path(f).name == "report.pdf" for f in files)
        self._job_over(f"report written to {page} "
                       + ("(and report.pdf)" if pdf else "(no PDF: no figure or table to put in it)"))

    def export_dialog(self) -> None:
        path = QFileDialog.getExistingDirectory(self, "Export tables to", self._start_dir("export"))
        if path:
            self.state.settings.setValue("characterise/export", path)
            self.export_to(path)

    def report_dialog(self) -> None:
        path = QFileDialog.getExistingDirectory(self, "Write the report to",
                                                self._start_dir("report"))
        if path:
            self.state.settings.setValue("characterise/report", path)
            self.report_to(path)

    # -- drawing ----------------------------------------------------------------------------
    def redraw(self) -> None:
        r = self.result
        self.summary.setHtml(summary_html(r) if r is not None else "")
        self.loop_level.blockSignals(True)
        self.loop_level.clear()
        if r is not None:
            from fits.characterise.figures import characteristic_loops
            for level in characteristic_loops(r):
                self.loop_level.addItem(f"{level:g} A", level)
        self.loop_level.blockSignals(False)
        # one view per event-loop turn
        self.stages.run([self._draw_fv, self._draw_loops, self._draw_mr, self._draw_gas,
                         self._fill_spec])

    def _levels(self):
        r = self.result
        levels = sorted({c.current_A for c in r.curves}) if r is not None else []
        return dict(zip(levels, level_colours(len(levels))))

    def _draw_fv(self) -> None:
        plot = self.fv_plot.getPlotItem()
        plot.clear()
        self.fv_legend.clear()
        r = self.result
        if r is None:
            return
        colours = self._levels()
        net = r.gas_subtracted
        for c in r.curves:
            f = np.abs(c.force_net_N if net else c.force_N)
            colour = colours[c.current_A]
            rebound = c.direction == "rebound"
            pen = pg.mkPen(colour, width=2, style=Qt.SolidLine if rebound else Qt.DashLine)
            plot.plot(c.speed_m_s, f, pen=pen, symbol="o" if rebound else "s", symbolSize=7,
                      symbolBrush=pg.mkBrush(*colour), symbolPen=pg.mkPen(colour),
                      name=f"{c.current_A:g} A {c.direction}")
        for label, other in self.others:
            for k, c in enumerate(other.curves):
                f = np.abs(c.force_net_N if other.gas_subtracted else c.force_N)
                style = Qt.SolidLine if c.direction == "rebound" else Qt.DashLine
                plot.plot(c.speed_m_s, f, pen=pg.mkPen(GREY_PEN, width=1.3, style=style),
                          name=None if k else label + ("" if other.gas_subtracted or not net
                                                       else " (no gas test: as recorded)"))
        if r.spec is not None:
            rows = [row for row in r.spec.rows if row.velocity_m_s is not None]
            for verdict, colour in (("PASS", PASS_PEN), ("FAIL", FAIL_PEN),
                                    ("NOT MEASURED", GREY_PEN)):
                sel = [row for row in rows if row.verdict == verdict]
                if not sel:
                    continue
                x = np.array([row.velocity_m_s for row in sel])
                mid = np.array([0.5 * (row.lower + row.upper) for row in sel])
                half = np.array([0.5 * (row.upper - row.lower) for row in sel])
                bars = pg.ErrorBarItem(x=x, y=mid, top=half, bottom=half,
                                       beam=0.012 * max(float(x.max()), 0.1),
                                       pen=pg.mkPen(colour, width=3))
                plot.addItem(bars)
                plot.plot([], [], pen=pg.mkPen(colour, width=3),
                          name=f"spec band ({verdict.lower()})")
                got = [row for row in sel if row.measured is not None]
                if got:
                    plot.plot([row.velocity_m_s for row in got], [row.measured for row in got],
                              pen=None, symbol="x", symbolSize=13,
                              symbolPen=pg.mkPen(colour, width=2.5), symbolBrush=None)
        plot.setLabel("left", "force at peak velocity [N]" + (" (gas subtracted)" if net else ""))
        # from zero, as dynamometer software draws it
        xs = [float(np.max(c.speed_m_s)) for c in r.curves]
        ys = [float(np.max(np.abs(c.force_N))) for c in r.curves]
        if r.spec is not None:
            xs += [row.velocity_m_s for row in r.spec.rows if row.velocity_m_s is not None]
            ys += [row.upper for row in r.spec.rows if row.velocity_m_s is not None]
        for _, other in self.others:
            ys += [float(np.max(np.abs(c.force_N))) for c in other.curves]
        if xs and ys:
            plot.setXRange(0.0, 1.05 * max(xs), padding=0)
            plot.setYRange(0.0, 1.08 * max(ys), padding=0)

    def _draw_loops(self) -> None:
        plot = self.loops_plot.getPlotItem()
        plot.clear()
        self.loops_legend.clear()
        self.loops_table.setRowCount(0)
        r = self.result
        if r is None or self.loop_level.count() == 0:
            return
        from fits.characterise.figures import characteristic_loops, closed
        level = self.loop_level.currentData()
        loops = characteristic_loops(r).get(level, [])
        quality = {q.segment: q for q in r.quality}
        colours = level_colours(len(loops))
        self.loops_table.setRowCount(len(loops))
        for k, (lp, colour) in enumerate(zip(loops, colours)):
            x, f = closed(lp.x_m * 1e3, lp.force_N)
            plot.plot(x, f, pen=pg.mkPen(colour, width=2),
                      name=f"{lp.peak_velocity_m_s:.3g} m/s: {lp.energy_J:.3g} J")
            q = quality.get(lp.segment)
            cells = (lp.peak_velocity_m_s, lp.energy_J, lp.c_eq_Ns_m, lp.power_W, lp.fullness,
                     q.fluctuation_pct if q else None,
                     q.empty_stroke_max_m * 1e3 if q else None)
            for j, v in enumerate(cells):
                item = QTableWidgetItem(fmt(v))
                item.setTextAlignment(Qt.AlignRight | Qt.AlignVCenter)
                if q is not None and ((j == 5 and q.fluctuation_flag)
                                      or (j == 6 and q.empty_stroke_flag)):
                    item.setBackground(QColor(*VERDICT_COLOURS["FAIL"]))
                self.loops_table.setItem(k, j, item)

    def _draw_mr(self) -> None:
        rp, sp = self.range_plot.getPlotItem(), self.step_plot.getPlotItem()
        rp.clear()
        sp.clear()
        self.step_legend.clear()
        r = self.result
        if r is None:
            return
        for direction, style, symbol, colour in (("rebound", Qt.SolidLine, "o", (31, 119, 180)),
                                                 ("compression", Qt.DashLine, "s",
                                                  (255, 127, 14))):
            ds = [d for d in r.dynamic_range if d.direction == direction]
            if ds:
                rp.plot([d.speed_m_s for d in ds], [d.ratio for d in ds],
                        pen=pg.mkPen(colour, width=2, style=style), symbol=symbol,
                        symbolBrush=pg.mkBrush(*colour), symbolSize=7, name=direction)
        for k, s in enumerate(r.steps):
            colour = STEP_COLOURS[k % len(STEP_COLOURS)]
            sp.plot(s.time_ms, s.fraction, connect="finite",
                    pen=pg.mkPen(colour, width=1.3,
                                 style=Qt.SolidLine if s.reliable else Qt.DotLine),
                    name=f"{s.current_from_A:g}→{s.current_to_A:g} A: "
                         f"{fmt(s.response_time_s * 1e3, 3)} ms"
                         + ("" if s.reliable else " (not reliable)"))
        if r.steps:
            sp.plot(r.steps[0].time_ms, r.steps[0].current_fraction,
                    pen=pg.mkPen((60, 60, 60), width=1), name="current (first step)")
            for level in (0.1, 0.9):
                sp.addLine(y=level, pen=pg.mkPen((150, 150, 150), style=Qt.DotLine))
            t90 = [s.response_time_s * 1e3 for s in r.steps if math.isfinite(s.response_time_s)]
            sp.setXRange(-10.0, 5.0 * float(np.median(t90)) if t90 else 300.0)
            sp.setYRange(-0.2, 1.3)

    def _draw_gas(self) -> None:
        gp, fp, tp = (w.getPlotItem() for w in (self.gas_plot, self.friction_plot,
                                                self.thermal_plot))
        for p in (gp, fp, tp):
            p.clear()
        r = self.result
        if r is None:
            return
        g = r.gas
        if g is not None:
            gp.plot(g.position_m * 1e3, g.gas_force_N, pen=pg.mkPen((31, 119, 180), width=2),
                    symbol="o", symbolSize=5, symbolBrush=pg.mkBrush(31, 119, 180),
                    name=f"gas {g.gas_force_mid_N:.1f} N at mid-stroke")
            gp.plot(g.position_m * 1e3, g.half_difference_N,
                    pen=pg.mkPen((255, 127, 14), width=2, style=Qt.DashLine),
                    name="half difference (friction)")
        f = r.friction
        if f is not None:
            sp = np.array([p.speed_m_s for p in f.points]) * 1e3
            ff = np.array([p.friction_N for p in f.points])
            fp.plot(sp, ff, pen=None, symbol="o", symbolSize=9, symbolBrush=pg.mkBrush(31, 119, 180))
            if f.friction_zero_speed_N is not None:
                xs = np.linspace(0.0, float(sp.max()) * 1.1, 20)
                fp.plot(xs, f.friction_zero_speed_N + f.viscous_Ns_m * xs * 1e-3,
                        pen=pg.mkPen((255, 127, 14), width=1.5, style=Qt.DotLine))
            fp.setXRange(0.0, 1.1 * float(sp.max()), padding=0)
            fp.setYRange(0.0, 1.1 * float(ff.max()), padding=0)
            fp.setTitle(f"friction {f.friction_N:.1f} N at {f.speed_m_s * 1e3:.3g} mm/s"
                        + (f"; {f.friction_zero_speed_N:.1f} N at zero speed"
                           if f.friction_zero_speed_N is not None else ""), size="10pt")
        colours = level_colours(max(len(r.thermal), 1))
        for t, colour in zip(r.thermal, colours):
            tp.plot(t.temperature_C, t.force_N, pen=None, symbol="o", symbolSize=4,
                    symbolPen=None, symbolBrush=pg.mkBrush(*colour),
                    name=f"{t.current_A:g} A {t.direction}: {t.fade_pct_per_K:+.2f} %/K")
        if r.thermal:
            tp.setTitle("force against temperature", size="10pt")
            tp.setLabel("left", "|force| at peak velocity [N]")
            tp.setLabel("bottom", "temperature [°C]")
        elif r.has_temperature:
            # no warm-up trend to fit: the temperature each step was measured at
            pts = [p for p in r.points if p.temperature_C is not None]
            tp.plot([p.start_s for p in pts], [p.temperature_C for p in pts], pen=None,
                    symbol="o", symbolSize=6, symbolBrush=pg.mkBrush(214, 39, 40))
            tp.setTitle("temperature at each step (no warm-up trend)", size="10pt")
            tp.setLabel("left", "temperature [°C]")
            tp.setLabel("bottom", "time of the step [s]")
        else:
            tp.setTitle("no temperature channel in this session", size="10pt")

    def _fill_spec(self) -> None:
        r = self.result
        rep = None if r is None else r.spec
        self.spec_table.setRowCount(0)
        if rep is None:
            self.verdict.setText("no spec" if self.spec_path is None else
                                 "spec loaded: press Characterise")
            self.verdict.setStyleSheet("font-size: 16pt; padding: 4px;")
            return
        c = rep.counts()
        colour = VERDICT_COLOURS.get(rep.verdict, MISSING_COLOUR)
        self.verdict.setText(f"{rep.name}: {rep.verdict}  ({c['PASS']} pass, {c['FAIL']} fail, "
                             f"{c['NOT MEASURED']} not measured)")
        self.verdict.setStyleSheet(f"font-size: 16pt; padding: 4px; background: rgb{colour};")
        self.spec_table.setRowCount(len(rep.rows))
        for k, row in enumerate(rep.rows):
            measured = "–" if row.measured is None else f"{row.measured:.4g} {row.unit}"
            for j, text in enumerate((row.verdict, row.item, row.condition, row.target, measured,
                                      row.note)):
                item = QTableWidgetItem(text)
                item.setBackground(QColor(*VERDICT_COLOURS.get(row.verdict, MISSING_COLOUR)))
                self.spec_table.setItem(k, j, item)
