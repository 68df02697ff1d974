"""Fit tab: choose levels, model and effects; fit off the GUI thread; compare; save or load.

It calls the same function as `workbench fit` (fits.estimation.fit.fit) and the same prediction as
`workbench evaluate` (FitResult.predict). The fit goes to `state.set_fit`, a saved or loaded
parameter file to `state.set_fit_file`; the tab redraws from `state.fit_changed`, so a fit
set by anyone (e.g. the Diagnose tab) shows here too.
"""
from __future__ import annotations

import html
import math
from pathlib import Path

import numpy as np
from PySide6.QtCore import Qt
from PySide6.QtGui import QColor
from PySide6.QtWidgets import (
    QAbstractItemView,
    QCheckBox,
    QComboBox,
    QFileDialog,
    QFormLayout,
    QGroupBox,
    QHBoxLayout,
    QHeaderView,
    QLabel,
    QListWidget,
    QListWidgetItem,
    QProgressBar,
    QPushButton,
    QSplitter,
    QTableWidget,
    QTableWidgetItem,
    QTextBrowser,
    QVBoxLayout,
    QWidget,
)

import fits.estimation.fit  # noqa: F401 - at start-up, not first in a worker (imports hold the GIL)
from fits.estimation.data import HOLDOUT_FRACTION
from workbench.gui import workers
from workbench.gui.plots import COMPARISON_KEY, ComparisonPanel
from workbench.gui.signals import on_click
from workbench.gui.staged import Stages
from workbench.gui.state import AppState

LEVEL_TOL_A = 0.05
PANELS = (("time", "time_s", "time [s]", 1.0),
          ("displacement", "displacement_m", "displacement [mm]", 1e3),
          ("velocity", "velocity_m_s", "velocity [mm/s]", 1e3))
CORRELATION_WARN = 0.95


# ---- glue (no Qt): what the tab fits and shows ---------------------------------------------
def session_levels(samples) -> list[float]:
    from fits.report.comparison import levels_of
    return levels_of(samples, LEVEL_TOL_A)


def select_levels(samples, levels):
    """Rows of `samples` at the chosen current levels (all rows when every level is chosen)."""
    cur = samples["current_A"].to_numpy()
    keep = np.zeros(len(samples), bool)
    for lv in levels:
        keep |= np.abs(cur - lv) <= LEVEL_TOL_A
    return samples if keep.all() else samples[keep].reset_index(drop=True)


def run_fit(samples, metadata, *, mode: str, effects, holdout: bool, context=None):
    """fits.estimation.fit.fit with the job's progress and cancel; returns (FitResult, samples)."""
    from fits.estimation.fit import fit
    result = fit(samples, mode=mode, effects=tuple(effects), metadata=metadata,
                 holdout="last_cycles" if holdout else None,
                 progress=context.progress if context else None,
                 should_stop=context.should_stop if context else None,
                 session_id=str((metadata or {}).get("session_id", "")))
    return result, samples


def predict_on(result, samples, metadata, context=None):
    """Model force of a (loaded) fit on `samples`, as `workbench evaluate` computes it."""
    if context:
        context.progress(0.1, "simulating the saved model on the session")
    pred = result.predict(samples)
    from sessions.store import fit_mask
    return pred, fit_mask(samples, metadata or {})


def parameter_rows(result, level_index: int) -> list[tuple[str, float, float, str]]:
    """(name, value, standard error, unit) for the table: the chosen level (per level) or the
    global law, then the fitted effects."""
    from fits.spencer import parameters as spencer
    units = dict(spencer.LEVEL_PARAM_UNITS)
    units.update({"alpha_a": "N/m", "alpha_b": "N/(m·A)", "c0a": "N·s/m", "c0b": "N·s/(m·A)",
                  "c1a": "N·s/m", "c1b": "N·s/(m·A)", "eta": "1/s"})
    rows = []
    if result.global_params is not None:
        d = result.global_params.to_dict()
        for k, v in d.items():
            if isinstance(v, (int, float)):
                rows.append((k, float(v), float(result.global_stderr.get(k, math.nan)),
                             units.get(k, "")))
    elif result.levels:
        lv = result.levels[min(level_index, len(result.levels) - 1)]
        for k in spencer.LEVEL_PARAM_NAMES:
            rows.append((k, float(lv.params.get(k, math.nan)),
                         float(lv.stderr.get(k, math.nan)), units.get(k, "")))
    for name, params in (result.effects or {}).items():
        from fits.model.effects import get_effect
        eff = get_effect(name)
        for p in eff.params:
            if p.name in params:
                se = math.nan
                for lv in result.levels:
                    se = lv.stderr.get(f"{name}.{p.name}", se)
                rows.append((f"{name}.{p.name}", float(params[p.name]), float(se), p.unit))
    return rows


#: a relative standard error above this means the data do not determine the parameter
UNDETERMINED_REL_ERROR = 1.0


def undetermined_warnings(rows) -> list[str]:
    """One warning per parameter whose standard error exceeds its value (or is unknown)."""
    out = []
    for name, val, se, _unit in rows:
        if not math.isfinite(val):
            continue
        if not math.isfinite(se):
            out.append(f"{name}: no standard error (at a bound, or the fit's covariance is "
                       "singular); treat its value as unconfirmed")
        elif val and se / abs(val) > UNDETERMINED_REL_ERROR:
            out.append(f"{name} is not determined by these data (standard error "
                       f"{100 * se / abs(val):.3g} % of its value): a wide range of values fits "
                       "equally well")
    return out


def table_caption(result, level_index: int) -> str:
    if result is None:
        return "Parameters"
    if result.global_params is not None:
        return "Parameters of the law across currents (all levels)"
    if result.levels:
        lv = result.levels[min(level_index, len(result.levels) - 1)]
        return f"Parameters at {level_label(lv.current_A)} A"
    return "Parameters"


def correlation_warnings(result, level_index: int) -> list[str]:
    """The fit's own warnings plus strongly correlated parameter pairs of the chosen level."""
    out = list(result.warnings)
    if result.levels:
        lv = result.levels[min(level_index, len(result.levels) - 1)]
        out += list(lv.warnings)
        seen = set()
        for a, row in (lv.correlations or {}).items():
            for b, r in row.items():
                # model parameters only (not the fitted initial states); pairs the fit has
                # already named are not repeated
                named = any(a in w and b in w for w in out)
                if a != b and "." not in a + b and abs(r) >= CORRELATION_WARN and \
                        (b, a) not in seen and not named:
                    seen.add((a, b))
                    msg = f"{a} and {b} correlated (r = {r:+.2f}): their values trade off"
                    if msg not in out:
                        out.append(msg)
    return out


def level_label(current_A: float) -> str:
    """A measured level's median current, rounded for people (−7.6e-05 A reads 0 A)."""
    return f"{round(float(current_A), 2) + 0.0:g}"


def fmt(v: float, digits: int = 4) -> str:
    if v is None or not isinstance(v, (int, float)) or not math.isfinite(v):
        return "–"
    return f"{v:.{digits}g}"


# ---- the tab -------------------------------------------------------------------------------
class FitTab(QWidget):
    def __init__(self, state: AppState, parent=None):
        super().__init__(parent)
        self.state = state
        self.job = None
        self.stages = Stages(self)
        self._samples = None          # the samples the current fit refers to
        self._pred = None             # model force per row of _samples
        self._scored = None           # rows scored (not settle)
        self._build()
        state.session_changed.connect(self.on_session)
        state.fit_changed.connect(self.on_fit)
        self.on_session(state.session)
        if state.fit is not None:
            self.on_fit(state.fit)

    # -- layout ---------------------------------------------------------------------------
    def _build(self) -> None:
        from fits.model.effects import EFFECTS
        controls = QWidget()
        form = QVBoxLayout(controls)
        form.addWidget(QLabel("Current levels to fit"))
        self.levels = QListWidget()
        self.levels.setMaximumHeight(130)
        form.addWidget(self.levels)
        box = QFormLayout()
        self.mode = QComboBox()
        self.mode.addItem("per level (one set per current)", "per_level")
        self.mode.addItem("global (α, c0, c1 linear in current)", "global")
        box.addRow("model", self.mode)
        form.addLayout(box)
        form.addWidget(QLabel("Physical effects to fit with it"))
        self.effects = QListWidget()
        for name, eff in EFFECTS.items():
            item = QListWidgetItem(name)
            item.setFlags(item.flags() | Qt.ItemIsUserCheckable)
            item.setCheckState(Qt.Unchecked)
            item.setToolTip(eff.explanation)
            self.effects.addItem(item)
        self.effects.setMaximumHeight(170)
        form.addWidget(self.effects)
        self.holdout = QCheckBox(f"hold out the last {100 * HOLDOUT_FRACTION:.0f} % of cycles")
        self.holdout.setToolTip("scored separately as validation, never fitted")
        self.holdout.setChecked(True)
        form.addWidget(self.holdout)
        row = QHBoxLayout()
        self.fit_button = QPushButton("&Fit")
        self.fit_button.setShortcut("Ctrl+Return")
        on_click(self.fit_button.clicked, self.start_fit)
        self.cancel_button = QPushButton("Cancel")
        self.cancel_button.setEnabled(False)
        on_click(self.cancel_button.clicked, self.cancel)
        row.addWidget(self.fit_button)
        row.addWidget(self.cancel_button)
        form.addLayout(row)
        self.progress = QProgressBar()
        self.progress.setRange(0, 1000)
        form.addWidget(self.progress)
        self.message = QLabel("open a session to fit")
        self.message.setWordWrap(True)
        form.addWidget(self.message)
        row = QHBoxLayout()
        self.save_button = QPushButton("Save parameters…")
        on_click(self.save_button.clicked, self.save_dialog)
        self.save_button.setEnabled(False)
        self.load_button = QPushButton("Load…")
        on_click(self.load_button.clicked, self.load_dialog)
        row.addWidget(self.save_button)
        row.addWidget(self.load_button)
        form.addLayout(row)
        form.addStretch(1)

        right = QWidget()
        rl = QVBoxLayout(right)
        top = QHBoxLayout()
        top.addWidget(QLabel("show level"))
        self.show_level = QComboBox()
        self.show_level.currentIndexChanged.connect(self.redraw)
        top.addWidget(self.show_level)
        top.addStretch(1)
        top.addWidget(QLabel(COMPARISON_KEY))       # one key for the three panels
        rl.addLayout(top)
        plots = QHBoxLayout()
        self.panels = {}
        for kind, _col, label, _scale in PANELS:
            p = ComparisonPanel(label)
            p.set_title(f"force vs {kind}")
            self.panels[kind] = p
            plots.addWidget(p)
        plot_box = QWidget()
        plot_box.setLayout(plots)
        self.table_caption = QLabel("Parameters")
        self.table_caption.setStyleSheet("font-weight: bold;")
        self.table = QTableWidget(0, 5)
        self.table.setHorizontalHeaderLabels(["parameter", "value", "std. error", "rel. %",
                                              "unit"])
        self.table.horizontalHeader().setSectionResizeMode(QHeaderView.Stretch)
        self.table.setEditTriggers(QAbstractItemView.NoEditTriggers)
        self.table.verticalHeader().setDefaultSectionSize(22)
        self.table.verticalHeader().setVisible(False)
        # metrics and warnings as one read-only HTML view (scrolls when the warnings are many)
        self.metrics = QTextBrowser()
        self.metrics.setOpenLinks(False)
        self._metrics_html = ""
        self._warnings_html = ""
        side = QGroupBox("Metrics")
        sl = QVBoxLayout(side)
        sl.addWidget(self.metrics)
        lower = QWidget()
        ll = QHBoxLayout(lower)
        ll.setContentsMargins(0, 0, 0, 0)
        table_box = QWidget()
        tl = QVBoxLayout(table_box)
        tl.setContentsMargins(0, 0, 0, 0)
        tl.addWidget(self.table_caption)
        tl.addWidget(self.table)
        ll.addWidget(table_box, 3)
        ll.addWidget(side, 2)
        split = QSplitter(Qt.Vertical)
        split.addWidget(plot_box)
        split.addWidget(lower)
        split.setSizes([560, 360])
        rl.addWidget(split, 1)

        outer = QSplitter(Qt.Horizontal)
        controls.setMaximumWidth(330)
        outer.addWidget(controls)
        outer.addWidget(right)
        outer.setSizes([300, 1300])
        layout = QHBoxLayout(self)
        layout.setContentsMargins(4, 4, 4, 4)
        layout.addWidget(outer)

    # -- model changes ----------------------------------------------------------------------
    def on_session(self, session) -> None:
        self.levels.clear()
        if session is None:
            self.message.setText("open a session to fit")
            return
        samples = session.samples
        for lv in session_levels(samples):
            item = QListWidgetItem(f"{level_label(lv)} A")
            item.setData(Qt.UserRole, lv)
            item.setFlags(item.flags() | Qt.ItemIsUserCheckable)
            item.setCheckState(Qt.Checked)
            self.levels.addItem(item)
        self.message.setText(f"session {session.metadata.get('session_id', session.path)}: "
                             f"{len(samples)} samples, {self.levels.count()} current levels")

    def chosen_levels(self) -> list[float]:
        return [self.levels.item(i).data(Qt.UserRole) for i in range(self.levels.count())
                if self.levels.item(i).checkState() == Qt.Checked]

    def chosen_effects(self) -> list[str]:
        return [self.effects.item(i).text() for i in range(self.effects.count())
                if self.effects.item(i).checkState() == Qt.Checked]

    def set_effects(self, names) -> None:
        for i in range(self.effects.count()):
            it = self.effects.item(i)
            it.setCheckState(Qt.Checked if it.text() in names else Qt.Unchecked)

    def on_fit(self, result) -> None:
        self.save_button.setEnabled(result is not None)
        if result is None:
            self._pred = None
            self.redraw()
            return
        pred = result.fitted_force
        session = self.state.session
        if pred is not None and self._samples is not None and len(pred) == len(self._samples):
            self._pred, self._scored = pred, result.scored_mask
            self._show_result(result)
        elif session is not None:
            # a loaded fit: simulate it on the open session (off the GUI thread)
            self._samples = session.samples
            self._pred = self._scored = None      # until the job delivers them
            self._show_result(result)
            self._start_job(predict_on, result, self._samples, session.metadata,
                            on_done=self._predicted, busy="simulating the fit on the session")
        else:
            self._pred = None
            self._show_result(result)

    def _predicted(self, out) -> None:
        self._pred, self._scored = out
        self._job_over("model simulated on the session")
        self.redraw()

    def _show_result(self, result) -> None:
        self.show_level.blockSignals(True)
        self.show_level.clear()
        for lv in result.levels:
            self.show_level.addItem(f"{level_label(lv.current_A)} A", lv.current_A)
        self.show_level.blockSignals(False)
        idx = self.mode.findData(result.mode)
        if idx >= 0:
            self.mode.setCurrentIndex(idx)
        self.set_effects(result.effects)
        self.redraw()

    # -- drawing ----------------------------------------------------------------------------
    def redraw(self, *_):
        result = self.state.fit
        k = max(self.show_level.currentIndex(), 0)
        self._fill_table(result, k)
        self._fill_metrics(result, k)
        if result is None or self._pred is None or self._samples is None:
            self.stages.run([])
            for p in self.panels.values():
                p.clear()
            return
        level = self.show_level.currentData()
        s = self._samples
        in_level = np.ones(len(s), bool) if level is None else (
            np.abs(s["current_A"].to_numpy() - level) <= LEVEL_TOL_A)
        scored = self._scored if self._scored is not None else np.ones(len(s), bool)
        idx = np.flatnonzero(in_level & scored & np.isfinite(self._pred))
        grey = np.flatnonzero(in_level & ~scored)          # transients and settle, drawn grey
        force, seg = s["force_N"].to_numpy(), s["segment"].to_numpy()
        meas, model = force[idx], self._pred[idx]

        def breaks_of(ii):
            # a new piece wherever rows were skipped or the segment changes
            if len(ii) == 0:
                return np.zeros(0, bool)
            return np.r_[False, (np.diff(ii) > 1) | (np.diff(seg[ii]) != 0)]
        breaks, grey_breaks = breaks_of(idx), breaks_of(grey)

        def panel(kind, col, scale):
            x = s[col].to_numpy() * scale
            return lambda: self.panels[kind].set_data(x[idx], meas, model, breaks,
                                                      unscored=(x[grey], force[grey], grey_breaks))
        # one panel per event-loop turn: painting all three in one pass freezes the window
        self.stages.run([panel(kind, col, scale) for kind, col, _label, scale in PANELS])

    @property
    def idle(self) -> bool:
        """No job running and the comparison plots fully drawn."""
        return self.job is None and not self.stages.pending

    def _fill_table(self, result, k: int) -> None:
        rows = parameter_rows(result, k) if result is not None else []
        self.table_caption.setText(table_caption(result, k))
        self.table.setRowCount(len(rows))
        for i, (name, val, se, unit) in enumerate(rows):
            rel = 100.0 * se / abs(val) if math.isfinite(se) and val else math.nan
            for j, text in enumerate((name, fmt(val, 5), fmt(se, 3), fmt(rel, 3), unit)):
                item = QTableWidgetItem(text)
                if j in (1, 2, 3):
                    item.setTextAlignment(Qt.AlignRight | Qt.AlignVCenter)
                if not (rel <= 100 * UNDETERMINED_REL_ERROR):
                    item.setBackground(QColor(255, 224, 178))
                self.table.setItem(i, j, item)
        warns = (correlation_warnings(result, k) + undetermined_warnings(rows)
                 if result is not None else [])
        self.warnings_list = warns
        self._warnings_html = "".join(f'<p style="color:#a05000">⚠ {html.escape(w)}</p>'
                                      for w in warns)
        self.metrics.setHtml(self._metrics_html + self._warnings_html)

    def _fill_metrics(self, result, k: int) -> None:
        if result is None:
            self._metrics_html = ""
            self.metrics.setHtml(self._warnings_html)
            return
        m, v = result.metrics or {}, result.validation or {}
        text = (f"<b>all levels</b><br>RMSE {fmt(m.get('rmse_N'))} N, NRMSE "
                f"{fmt(100 * m['nrmse'] if m.get('nrmse') is not None else None, 3)} %, "
                f"R² {fmt(m.get('r2'), 5)}")
        if v.get("rmse_N") is not None:
            text += (f"<br>validation RMSE {fmt(v.get('rmse_N'))} N, NRMSE "
                     f"{fmt(100 * v['nrmse'] if v.get('nrmse') is not None else None, 3)} %")
        if result.levels:
            lv = result.levels[min(k, len(result.levels) - 1)]
            text += (f"<br><br><b>{level_label(lv.current_A)} A</b><br>RMSE {fmt(lv.rmse_N)} N, NRMSE "
                     f"{fmt(100 * lv.nrmse, 3)} %, R² {fmt(lv.r2, 5)}")
            if lv.validation.get("rmse_N") is not None:
                text += f"<br>validation RMSE {fmt(lv.validation['rmse_N'])} N"
        self._metrics_html = f"<p>{text}</p>"
        self.metrics.setHtml(self._metrics_html + self._warnings_html)

    # -- jobs -------------------------------------------------------------------------------
    def _start_job(self, fn, *args, on_done, busy: str, **kw):
        self.fit_button.setEnabled(False)
        self.cancel_button.setEnabled(True)
        self.progress.setValue(0)
        self.message.setText(busy)
        self.state.status.emit(busy)
        self.job = workers.start(fn, *args, on_done=on_done, on_error=self._failed,
                                 on_progress=self._progress, on_cancel=self._cancelled,
                                 in_process=True, **kw)

    def start_fit(self) -> None:
        session = self.state.session
        if session is None:
            self.message.setText("open a session first")
            return
        levels = self.chosen_levels()
        if not levels:
            self.message.setText("choose at least one current level")
            return
        samples = select_levels(session.samples, levels)
        self._start_job(run_fit, samples, session.metadata, mode=self.mode.currentData(),
                        effects=self.chosen_effects(), holdout=self.holdout.isChecked(),
                        on_done=self._fitted, busy="fitting…")

    def _fitted(self, out) -> None:
        result, samples = out
        self._samples = samples
        self._job_over(f"fitted in {result.seconds:.1f} s")
        self.state.set_fit(result)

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
        self.fit_button.setEnabled(True)
        self.cancel_button.setEnabled(False)
        self.progress.setValue(1000 if not message.startswith(("failed", "cancelled")) else 0)
        self.message.setText(message)
        self.state.status.emit(f"Fit: {message}")

    def cancel(self) -> None:
        if self.job is not None:
            self.job.cancel()
            self.message.setText("cancelling…")

    # -- files ------------------------------------------------------------------------------
    def save_fit(self, path) -> Path:
        path = Path(path)
        self.state.fit.to_json(path)
        self.state.set_fit_file(path)
        self.message.setText(f"parameters saved to {path}")
        return path

    def load_fit(self, path) -> None:
        from fits.estimation.fit import FitResult
        result = FitResult.from_json(path)
        self._samples = None
        self.state.set_fit(result)
        self.state.set_fit_file(Path(path))

    def save_dialog(self) -> None:
        session = self.state.session
        if session is not None:        # beside the session, never inside its folder
            start, name = session.path.parent, f"{session.path.name}-fit.json"
        else:
            start, name = self.state.settings.value("fit/last_dir", str(Path.home())), "fit.json"
        path, _ = QFileDialog.getSaveFileName(self, "Save parameter set", str(Path(start) / name),
                                              "Fit files (*.json)")
        if path:
            self.state.settings.setValue("fit/last_dir", str(Path(path).parent))
            self.save_fit(path)

    def load_dialog(self) -> None:
        start = self.state.settings.value("fit/last_dir", str(Path.home()))
        path, _ = QFileDialog.getOpenFileName(self, "Load parameter set", str(start),
                                              "Fit files (*.json)")
        if path:
            from fits.estimation.fitfile import FitFileError
            try:
                self.load_fit(path)
            except FitFileError as exc:
                self.message.setText(str(exc))
