"""Simulator tab: the seated human on a quarter car over a road, passive vs MR damper.

Runs what `workbench simulate` runs (workbench.vehicle.simulate and ride_metrics) off the GUI
thread. The damper is passive only, the app's parameter set (state.fit_file, e.g. saved by the
Fit tab or sent by the Diagnose tab), a fit file picked here, or a preset. Shows head, upper
torso, lower torso and pelvis accelerations, a Table 4-style peak comparison (with the paper's
numbers beside it for reference) and the ISO 2631-1 metrics per body.
"""
from __future__ import annotations

import math
import shlex
from dataclasses import dataclass, replace
from pathlib import Path

import pyqtgraph as pg
from PySide6.QtCore import Qt
from PySide6.QtWidgets import (
    QAbstractItemView,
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
    QSplitter,
    QTableWidget,
    QTableWidgetItem,
    QVBoxLayout,
    QWidget,
)

import workbench.vehicle  # noqa: F401 - at start-up, not first in a worker (imports hold the GIL)
from workbench.gui import workers
from workbench.gui.plots import MR_PEN, PASSIVE_PEN, export_widget, styled_plot, thin
from workbench.gui.signals import on_click
from workbench.gui.spec_fields import CONTROL_KINDS, ROAD_KINDS, SpecFields
from workbench.gui.state import AppState

PANEL_BODIES = ("head", "upper_torso", "lower_torso", "pelvis")
PASSIVE, FIT_FILE, PICK = "passive", "fit file", "pick"
K1_PRESETS = (("paper (10000 N/m)", 10000.0), ("Boileau–Rakheja (310000 N/m)", 310000.0))


# ---- glue (no Qt) ----------------------------------------------------------------------------
@dataclass
class SimRun:
    road: str
    vehicle: object
    passive: object               # SimResult
    mr: object | None             # SimResult or None (passive only)
    passive_metrics: object       # RideMetrics
    mr_metrics: object | None
    damper: str
    notes: tuple = ()
    extrapolation: tuple = ()     # where the MR run leaves the fitted data (vehicle.domain)
    is_bump: bool = False         # the paper's Table 4 figures are for a bump only


def make_damper(source: str, fit_file=None, current_range=None):
    """(MRDamper or None, description) from the tab's choice: passive, a fit file, a preset."""
    from workbench.vehicle.control import damper_from_spec
    if source == PASSIVE:
        return None, "passive only"
    if source == FIT_FILE:
        if not fit_file:
            raise ValueError("no parameter set: save or load a fit, or pick a file")
        damper = damper_from_spec(str(fit_file))
        label = Path(fit_file).name
        # the fitted levels' medians (e.g. −7.6e-05 … 0.99998 A) read better rounded
        damper = replace(damper, name=label, i_min=round(damper.i_min, 3) + 0.0,
                         i_max=round(damper.i_max, 3) + 0.0)
    else:
        damper = damper_from_spec(source)
        label = source
    if current_range is not None:
        damper = damper.with_range(*current_range)
    return damper, label


def run_simulation(k1_N_m: float, road_spec: str, control_spec: str, source: str,
                   fit_file=None, context=None) -> SimRun:
    """Passive and (unless passive only) MR runs over one road, with ISO 2631 metrics."""
    from workbench.vehicle import VehicleParams, parse_control, parse_road, ride_metrics, simulate
    vehicle = VehicleParams(k1_N_m=float(k1_N_m))
    road = parse_road(road_spec)
    control = parse_control(control_spec)
    damper, label = make_damper(source, fit_file)
    if context:
        context.progress(0.1, "passive run")
    passive = simulate(vehicle, road, label="passive")
    pm = ride_metrics(passive)
    mr = mm = None
    if damper is not None:
        if context:
            context.progress(0.5, f"MR run ({label}, {control.describe()})")
        mr = simulate(vehicle, road, damper, control, label=f"MR {label}, {control.describe()}")
        mm = ride_metrics(mr)
    if context:
        context.progress(1.0, "done")
    beyond = ()
    if mr is not None and source == FIT_FILE:
        from fits.estimation.fitfile import read_dict
        from workbench.vehicle.domain import extrapolation_notes
        beyond = tuple(extrapolation_notes(read_dict(fit_file).get("data_range"), mr))
    return SimRun(road.describe(), vehicle, passive, mr, pm, mm,
                  damper.describe() if damper is not None else label,
                  tuple(damper.notes) if damper is not None else (), beyond,
                  road_spec.strip().lower().startswith(("bump", "haversine")))


def comparison_rows(run: SimRun) -> list[dict]:
    """Table 4-style rows per body: peak passive, peak MR, reduction, the paper's for reference."""
    from workbench.vehicle.table4 import PAPER_TABLE4
    rows = []
    for b in PANEL_BODIES:
        pp = run.passive_metrics.bodies[b].peak_m_s2
        pm = run.mr_metrics.bodies[b].peak_m_s2 if run.mr_metrics else math.nan
        paper = PAPER_TABLE4.get(b, (math.nan, math.nan))
        rows.append({"body": b, "passive_peak": pp, "mr_peak": pm,
                     "reduction_pct": 100.0 * (1.0 - pm / pp) if pp > 0 else math.nan,
                     "paper_passive": paper[0], "paper_mr": paper[1],
                     "paper_reduction_pct": 100.0 * (1.0 - paper[1] / paper[0])})
    return rows


def _f(v, d=3):
    return "–" if v is None or not math.isfinite(v) else f"{v:.{d}f}"


# ---- the tab -------------------------------------------------------------------------------
class SimulatorTab(QWidget):
    def __init__(self, state: AppState, parent=None):
        super().__init__(parent)
        self.state = state
        self.job = None
        self.run: SimRun | None = None
        self._picked = None
        self._build()
        state.fit_file_changed.connect(self.on_fit_file)
        self.on_fit_file(state.fit_file)

    def _build(self) -> None:
        from fits.spencer.parameters import PRESETS
        left = QWidget()
        ll = QVBoxLayout(left)
        form = QFormLayout()
        self.damper = QComboBox()
        self.damper.addItem("passive only", PASSIVE)
        self.damper.addItem("the app's parameter set", FIT_FILE)
        self.damper.addItem("a fit file…", PICK)
        for name in PRESETS:
            self.damper.addItem(f"preset {name}", name)
        self.damper.setCurrentIndex(self.damper.findData("sim-rig"))
        self.damper.activated.connect(self._damper_chosen)
        form.addRow("damper", self.damper)
        self.fit_label = QLabel("no parameter set yet")
        self.fit_label.setWordWrap(True)
        form.addRow("", self.fit_label)
        self.control = SpecFields(CONTROL_KINDS)
        self.control.set_kind("skyhook")
        form.addRow("control", self.control)
        self.road = SpecFields(ROAD_KINDS)
        form.addRow("road", self.road)
        self.as_cli = QLabel("")
        self.as_cli.setWordWrap(True)
        self.as_cli.setTextInteractionFlags(Qt.TextSelectableByMouse)
        self.as_cli.setStyleSheet("color: #555")
        form.addRow("as CLI", self.as_cli)
        for w in (self.control, self.road):
            w.changed.connect(self._show_cli)
        self._show_cli()
        k1row = QHBoxLayout()
        self.k1 = QDoubleSpinBox()
        self.k1.setRange(100.0, 1e7)
        self.k1.setDecimals(0)
        self.k1.setSingleStep(1000.0)
        self.k1.setSuffix(" N/m")
        self.k1.setValue(float(self.state.settings.value("simulator/k1", 10000.0)))
        k1row.addWidget(self.k1, 1)
        self.k1_preset = QComboBox()
        for label, value in K1_PRESETS:
            self.k1_preset.addItem(label, value)
        self.k1_preset.activated.connect(lambda i: self.k1.setValue(self.k1_preset.itemData(i)))
        k1row.addWidget(self.k1_preset)
        form.addRow("k1 head–neck", k1row)
        ll.addLayout(form)
        self.damper.currentIndexChanged.connect(self._show_cli)
        self.k1.valueChanged.connect(self._show_cli)
        self._show_cli()
        self.run_button = QPushButton("&Run")
        self.run_button.setShortcut("Ctrl+R")
        on_click(self.run_button.clicked, self.start)
        ll.addWidget(self.run_button)
        self.progress = QProgressBar()
        self.progress.setRange(0, 1000)
        ll.addWidget(self.progress)
        self.message = QLabel("choose a damper, a control and a road, then Run")
        self.message.setWordWrap(True)
        self.message.setMinimumHeight(80)
        self.message.setAlignment(Qt.AlignTop | Qt.AlignLeft)
        ll.addWidget(self.message)
        row = QHBoxLayout()
        self.png_button = QPushButton("Export PNG…")
        on_click(self.png_button.clicked, lambda: self.export_dialog("png"))
        self.svg_button = QPushButton("Export SVG…")
        on_click(self.svg_button.clicked, lambda: self.export_dialog("svg"))
        row.addWidget(self.png_button)
        row.addWidget(self.svg_button)
        ll.addLayout(row)
        ll.addStretch(1)

        self.plots = pg.GraphicsLayoutWidget()
        self.curves = {}
        for k, body in enumerate(PANEL_BODIES):
            p = styled_plot(self.plots.addPlot(row=k // 2, col=k % 2),
                            left="acceleration [m/s²]", bottom="time [s]",
                            title=body.replace("_", " "))
            self.curves[body] = (p.plot([], [], pen=PASSIVE_PEN), p.plot([], [], pen=MR_PEN))
            if k:
                p.setXLink(self.plots.getItem(0, 0))

        self.table = QTableWidget(0, 7)
        self.table.setHorizontalHeaderLabels(
            ["peak acceleration m/s²", "passive", "MR", "reduction %", "paper passive",
             "paper semi-active", "paper reduction %"])
        self.table.setToolTip("paper: Table 4 of the source paper, for its (unstated) bump; "
                              "compare only on the Table 4 bump with k1 = 10000 N/m")
        self.iso = QTableWidget(0, 9)
        self.iso.setHorizontalHeaderLabels(
            ["body", "a_w passive\nm/s²", "a_w MR\nm/s²", "MTVV passive\nm/s²",
             "MTVV MR\nm/s²", "VDV passive\nm/s^1.75", "VDV MR\nm/s^1.75", "comfort passive",
             "comfort MR"])
        self.table.horizontalHeader().setSectionResizeMode(QHeaderView.Stretch)
        self.iso.horizontalHeader().setSectionResizeMode(QHeaderView.ResizeToContents)
        self.iso.horizontalHeader().setStretchLastSection(True)
        for t, rows in ((self.table, 4), (self.iso, 5)):
            t.setFixedHeight(30 + 22 * rows + (18 if t is self.iso else 0))
            t.verticalHeader().setVisible(False)
            t.verticalHeader().setDefaultSectionSize(22)
            t.setVerticalScrollBarPolicy(Qt.ScrollBarAlwaysOff)
            t.setEditTriggers(QAbstractItemView.NoEditTriggers)
        # both tables at once, each just tall enough for its rows
        tables = QWidget()
        tl = QVBoxLayout(tables)
        tl.setContentsMargins(0, 0, 0, 0)
        for title, t in (("Table 4-style comparison (peak |a|), for bump roads: the paper's "
                          "figures are for its bump", self.table),
                         ("ISO 2631-1 comfort (Wk-weighted)", self.iso)):
            box = QGroupBox(title)
            bl = QVBoxLayout(box)
            bl.setContentsMargins(2, 2, 2, 2)
            bl.addWidget(t)
            tl.addWidget(box)
            if t is self.table:
                self.table4_box = box
        self.iso.setToolTip("Wk-weighted: a_w and MTVV in m/s², VDV in m/s^1.75; comfort from "
                            "a_w (ISO 2631-1 Annex C)")
        self.tables = tables
        self.summary = QLabel("")
        self.summary.setWordWrap(True)
        self.extrapolation = QLabel("")
        self.extrapolation.setWordWrap(True)
        self.extrapolation.setStyleSheet("color: #b71c1c")
        lower = QWidget()
        lo = QVBoxLayout(lower)
        lo.setContentsMargins(0, 0, 0, 0)
        lo.addWidget(self.summary)
        lo.addWidget(self.extrapolation)
        lo.addWidget(tables)
        # one key for all four panels: a legend inside each covered the traces
        key = QLabel("<span style='color:#5a5a5a'>━━ passive</span> &nbsp;&nbsp; "
                     "<span style='color:#d62728'>━━ MR</span>")
        top = QWidget()
        kl = QVBoxLayout(top)
        kl.setContentsMargins(0, 0, 0, 0)
        kl.addWidget(key)
        kl.addWidget(self.plots, 1)
        right = QSplitter(Qt.Vertical)
        right.addWidget(top)
        right.addWidget(lower)
        right.setSizes([540, 360])
        outer = QSplitter(Qt.Horizontal)
        left.setMaximumWidth(460)
        outer.addWidget(left)
        outer.addWidget(right)
        outer.setSizes([430, 1170])
        layout = QHBoxLayout(self)
        layout.setContentsMargins(4, 4, 4, 4)
        layout.addWidget(outer)

    # -- state ----------------------------------------------------------------------------
    def on_fit_file(self, path) -> None:
        if path:
            self.fit_label.setText(f"parameter set: {path}")
            self.damper.setCurrentIndex(self.damper.findData(FIT_FILE))
        else:
            self.fit_label.setText("no parameter set yet (Fit tab: save one, or pick a file)")
        self._show_cli()

    def _damper_chosen(self, index: int) -> None:
        if self.damper.itemData(index) == PICK:
            start = self.state.settings.value("fit/last_dir", str(Path.home()))
            path, _ = QFileDialog.getOpenFileName(self, "Damper fit file", str(start),
                                                  "Fit files (*.json)")
            if path:
                self._picked = path
                self.fit_label.setText(f"fit file: {path}")
            else:
                self.damper.setCurrentIndex(self.damper.findData(FIT_FILE))
        self._show_cli()

    def damper_choice(self) -> tuple[str, str | None]:
        data = self.damper.currentData()
        if data == PICK:
            return FIT_FILE, self._picked
        if data == FIT_FILE:
            return FIT_FILE, str(self.state.fit_file) if self.state.fit_file else None
        return data, None

    # -- running ----------------------------------------------------------------------------
    def start(self) -> None:
        source, fit_file = self.damper_choice()
        self.state.settings.setValue("simulator/k1", self.k1.value())
        self.run_button.setEnabled(False)
        self.progress.setValue(0)
        self.message.setText("simulating…")
        self.job = workers.start(run_simulation, self.k1.value(), self.road.spec(),
                                 self.control.spec(), source, fit_file,
                                 on_done=self._done, on_error=self._failed,
                                 on_progress=self._progress, on_cancel=self._failed)

    def _show_cli(self, *_) -> None:
        """The command line that runs what Run runs (`workbench simulate`)."""
        if not hasattr(self, "k1"):          # still building the form
            return
        source, path = self.damper_choice()
        damper = {PASSIVE: "passive", FIT_FILE: path or "FIT.json"}.get(source, source)
        self.as_cli.setText(f"workbench simulate --damper {shlex.quote(str(damper))} "
                            f"--road {self.road.spec()} --control {self.control.spec()} "
                            f"--set k1_N_m={self.k1.value():g}")

    def _progress(self, fraction: float, message: str) -> None:
        self.progress.setValue(int(1000 * fraction))
        if message:
            self.message.setText(message)

    def _failed(self, message: str = "cancelled") -> None:
        self.job = None
        self.run_button.setEnabled(True)
        self.progress.setValue(0)
        self.message.setText(f"failed: {message}")
        self.state.status.emit(f"Simulator: failed: {message}")

    def _done(self, run: SimRun) -> None:
        self.job = None
        self.run = run
        self.run_button.setEnabled(True)
        self.progress.setValue(1000)
        self.message.setText(f"damper {run.damper}" + "".join(f"\n{n}" for n in run.notes))
        self.state.status.emit("Simulator: run finished")
        self._draw()

    def _draw(self) -> None:
        run = self.run
        for body in PANEL_BODIES:
            passive, mr = self.curves[body]
            t, a = thin(run.passive.time_s, run.passive.accel(body))
            passive.setData(t, a)
            if run.mr is not None:
                t, a = thin(run.mr.time_s, run.mr.accel(body))
                mr.setData(t, a)
            else:
                mr.setData([], [])
        rows = comparison_rows(run)
        self.table.setRowCount(len(rows))
        for i, r in enumerate(rows):
            vals = (r["body"].replace("_", " "), _f(r["passive_peak"], 2), _f(r["mr_peak"], 2),
                    _f(r["reduction_pct"], 1), f"{r['paper_passive']:g}", f"{r['paper_mr']:g}",
                    _f(r["paper_reduction_pct"], 1))
            for j, text in enumerate(vals):
                item = QTableWidgetItem(text)
                if j:
                    item.setTextAlignment(Qt.AlignRight | Qt.AlignVCenter)
                self.table.setItem(i, j, item)
        bodies = PANEL_BODIES + ("seat",)
        self.iso.setRowCount(len(bodies))
        for i, b in enumerate(bodies):
            p = run.passive_metrics.bodies[b]
            m = run.mr_metrics.bodies[b] if run.mr_metrics else None
            vals = (b.replace("_", " "), _f(p.a_w_m_s2), _f(m.a_w_m_s2 if m else None),
                    _f(p.mtvv_m_s2), _f(m.mtvv_m_s2 if m else None), _f(p.vdv_m_s175),
                    _f(m.vdv_m_s175 if m else None), p.comfort, m.comfort if m else "–")
            for j, text in enumerate(vals):
                item = QTableWidgetItem(text)
                if 0 < j < 7:
                    item.setTextAlignment(Qt.AlignRight | Qt.AlignVCenter)
                self.iso.setItem(i, j, item)
        self.table4_box.setVisible(run.is_bump)
        self.extrapolation.setText("<br>".join(f"⚠ {n}" for n in run.extrapolation))
        pm, mm = run.passive_metrics, run.mr_metrics
        text = (f"<b>{run.road}</b>, k1 = {run.vehicle.k1_N_m:g} N/m. Damper force peak: passive "
                f"{pm.damper_force_peak_N:.0f} N")
        if mm is not None:
            text += (f", MR {mm.damper_force_peak_N:.0f} N; suspension travel MR "
                     f"{mm.travel_min_m * 1e3:+.1f} … {mm.travel_max_m * 1e3:+.1f} mm"
                     f"{'; WHEEL LIFTS' if mm.wheel_lift else ''}.")
        self.summary.setText(text)

    # -- export -----------------------------------------------------------------------------
    def export(self, path) -> Path:
        return export_widget(self.plots, path)

    def export_dialog(self, kind: str) -> None:
        start = self.state.settings.value("simulator/export_dir", str(Path.home()))
        path, _ = QFileDialog.getSaveFileName(self, f"Export plots as {kind.upper()}",
                                              str(Path(start) / f"accelerations.{kind}"),
                                              f"{kind.upper()} (*.{kind})")
        if path:
            self.state.settings.setValue("simulator/export_dir", str(Path(path).parent))
            self.export(path)
            self.message.setText(f"plots written to {path}")
