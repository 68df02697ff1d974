"""Diagnose tab: where the model misses, which physical effect explains it, add it, iterate.

Runs what `workbench diagnose` runs (fits.diagnosis.ranking via workbench/gui/diagnose_model.py), every
step off the GUI thread. The diagnosis object goes to `state.set_diagnosis`; "Use this model"
turns the current model into a fit (state.set_fit) and a fit file (state.set_fit_file) so the
Simulator tab can drive it.
"""
from __future__ import annotations

import html
import math
import tempfile
import time
from pathlib import Path

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import Qt, QTimer
from PySide6.QtWidgets import (
    QAbstractItemView,
    QCheckBox,
    QComboBox,
    QFormLayout,
    QGroupBox,
    QHBoxLayout,
    QHeaderView,
    QLabel,
    QMessageBox,
    QProgressBar,
    QPushButton,
    QSplitter,
    QTableWidget,
    QTableWidgetItem,
    QTabWidget,
    QTextBrowser,
    QVBoxLayout,
    QWidget,
)

from fits.diagnosis.diagnosed_fit import fit_result_of
from fits.diagnosis.ranking import candidate_note, ranked_for_display, size_text
from workbench.gui import diagnose_model as dm
from workbench.gui import workers
from workbench.gui.plots import HistoryChart, MapImage, PointCloud, styled_plot, thin
from workbench.gui.signals import on_click
from workbench.gui.staged import Stages
from workbench.gui.state import AppState

VS_VIEWS = (("time", "time_s", "time_s", "time [s]", 1.0),
            ("displacement", "displacement_m", "displacement_m", "displacement [mm]", 1e3),
            ("velocity", "velocity_m_s", "velocity_m_s", "velocity [mm/s]", 1e3),
            ("acceleration", "acceleration_m_s2", "acceleration_m_s2", "acceleration [m/s²]",
             1.0))
CANDIDATE_COLUMNS = ("effect", "size", "held-out [N]", "ΔBIC", "gain %", "signif.")
REFERENCE_LABEL = "(base, refitted alike)"


class ResidualVsPlot(pg.PlotWidget):
    """Residual samples (grey dots) and their binned mean ± spread (blue) against a variable."""

    def __init__(self, xlabel: str, parent=None):
        super().__init__(parent)
        styled_plot(self.getPlotItem(), left="residual (measured − model) [N]", bottom=xlabel)
        self.dots = PointCloud()
        self.addItem(self.dots)
        self.mean = self.plot([], [], pen=pg.mkPen((31, 119, 180), width=2.5), name="mean")
        self.upper = self.plot([], [], pen=pg.mkPen((31, 119, 180), width=1, style=Qt.DashLine))
        self.lower = self.plot([], [], pen=pg.mkPen((31, 119, 180), width=1, style=Qt.DashLine))
        self.addLine(y=0, pen=pg.mkPen((150, 150, 150)))

    def set_data(self, x, r, binned, scale: float) -> None:
        x, r = thin(np.asarray(x) * scale, np.asarray(r), max_points=6000)
        self.dots.setData(x, r)
        c = binned.centers * scale
        ok = binned.count > 0
        self.mean.setData(c[ok], binned.mean[ok])
        self.upper.setData(c[ok], (binned.mean + binned.std)[ok])
        self.lower.setData(c[ok], (binned.mean - binned.std)[ok])


class DiagnoseTab(QWidget):
    def __init__(self, state: AppState, parent=None):
        super().__init__(parent)
        self.state = state
        self.job = None
        self.stages = Stages(self)
        self.view: dm.DiagnosisView | None = None
        self.candidate_effects = None     # None: the whole catalogue (as the CLI's default)
        self._stale = None                # the last ranking, after an add without re-ranking
        self._adding = False              # the running job adds an effect
        self._build()
        state.session_changed.connect(self.on_session)
        state.fit_changed.connect(self._update_buttons)
        state.diagnosis_changed.connect(self.on_diagnosis)
        self.on_session(state.session)

    # -- layout ---------------------------------------------------------------------------
    def _build(self) -> None:
        left = QWidget()
        ll = QVBoxLayout(left)
        form = QFormLayout()
        self.mode = QComboBox()
        self.mode.addItem("global (current law)", "global")
        self.mode.addItem("per level", "per_level")
        form.addRow("base model", self.mode)
        ll.addLayout(form)
        self.from_fit = QCheckBox("start from the Fit tab's fit")
        self.from_fit.setChecked(True)
        ll.addWidget(self.from_fit)
        self.rerank = QCheckBox("rank again after adding an effect")
        self.rerank.setChecked(True)
        ll.addWidget(self.rerank)
        row = QHBoxLayout()
        self.run_button = QPushButton("&Diagnose")
        self.run_button.setShortcut("Ctrl+D")
        on_click(self.run_button.clicked, self.start)
        self.cancel_button = QPushButton("Cancel")
        self.cancel_button.setEnabled(False)
        on_click(self.cancel_button.clicked, self.cancel)
        row.addWidget(self.run_button)
        row.addWidget(self.cancel_button)
        ll.addLayout(row)
        self.progress = QProgressBar()
        self.progress.setRange(0, 1000)
        ll.addWidget(self.progress)
        self._clock = QTimer(self)
        self._clock.setInterval(1000)
        self._clock.timeout.connect(self._tick)
        self._busy_text, self._job_t0 = "", 0.0
        self.message = QLabel("open a session to diagnose")
        self.message.setWordWrap(True)
        ll.addWidget(self.message)

        box = QGroupBox("Candidate effects (best first)")
        bl = QVBoxLayout(box)
        self.table = QTableWidget(0, len(CANDIDATE_COLUMNS))
        self.table.setHorizontalHeaderLabels(CANDIDATE_COLUMNS)
        self.table.horizontalHeader().setSectionResizeMode(QHeaderView.ResizeToContents)
        self.table.horizontalHeader().setStretchLastSection(True)
        self.table.verticalHeader().setVisible(False)
        self.table.verticalHeader().setDefaultSectionSize(22)
        self.table.setSelectionBehavior(QAbstractItemView.SelectRows)
        self.table.setSelectionMode(QAbstractItemView.SingleSelection)
        self.table.setEditTriggers(QAbstractItemView.NoEditTriggers)
        self.table.itemSelectionChanged.connect(self._explain_selected)
        bl.addWidget(self.table)
        self.verdict = QLabel("")
        self.verdict.setWordWrap(True)
        bl.addWidget(self.verdict)
        self.explanation = QTextBrowser()
        self.explanation.setMaximumHeight(150)
        bl.addWidget(self.explanation)
        row = QHBoxLayout()
        self.add_button = QPushButton("&Add effect")
        self.add_button.setToolTip("refit with the selected effect added")
        on_click(self.add_button.clicked, self.add_selected)
        self.rank_button = QPushButton("Rank again")
        on_click(self.rank_button.clicked, self.rank_again)
        row.addWidget(self.add_button)
        row.addWidget(self.rank_button)
        bl.addLayout(row)
        self.use_button = QPushButton("Use this model (to Fit and Simulator)")
        on_click(self.use_button.clicked, self.use_model)
        bl.addWidget(self.use_button)
        ll.addWidget(box, 1)

        # right: residual views above, history and where-it-fails below
        self.views = QTabWidget()
        self.vs_plots = {}
        for kind, _b, _raw, label, _s in VS_VIEWS:
            p = ResidualVsPlot(label)
            self.vs_plots[kind] = p
            self.views.addTab(p, f"vs {kind}")
        mapbox = QWidget()
        ml = QVBoxLayout(mapbox)
        top = QHBoxLayout()
        top.addWidget(QLabel("current level"))
        self.map_level = QComboBox()
        self.map_level.currentIndexChanged.connect(self._draw_map)
        top.addWidget(self.map_level)
        top.addStretch(1)
        ml.addLayout(top)
        self.map = MapImage("displacement [mm]", "velocity [mm/s]")
        ml.addWidget(self.map)
        self.views.addTab(mapbox, "(x, v) map")
        self.cycles = pg.PlotWidget()
        styled_plot(self.cycles.getPlotItem(), left="residual per cycle [N]", bottom="time [s]")
        self.cycles.getPlotItem().addLegend()
        self.cycle_mean = self.cycles.plot([], [], pen=pg.mkPen((31, 119, 180), width=2),
                                           symbol="o", symbolSize=4, name="mean")
        self.cycle_rms = self.cycles.plot([], [], pen=pg.mkPen((214, 39, 40), width=2),
                                          symbol="o", symbolSize=4, name="RMS")
        self.views.addTab(self.cycles, "per cycle")
        self.spectrum = pg.PlotWidget()
        styled_plot(self.spectrum.getPlotItem(), left="PSD [N²/Hz]", bottom="frequency [Hz]")
        self.spectrum.setLogMode(x=False, y=True)
        self.spectrum_curve = self.spectrum.plot([], [], pen=pg.mkPen((31, 119, 180), width=1.5))
        self.views.addTab(self.spectrum, "spectrum")

        self.history = HistoryChart()
        self.where = QTextBrowser()
        lower = QWidget()
        lo = QHBoxLayout(lower)
        lo.setContentsMargins(0, 0, 0, 0)
        lo.addWidget(self.history, 3)
        lo.addWidget(self.where, 2)
        right = QSplitter(Qt.Vertical)
        right.addWidget(self.views)
        right.addWidget(lower)
        right.setSizes([560, 340])

        outer = QSplitter(Qt.Horizontal)
        left.setMaximumWidth(520)
        outer.addWidget(left)
        outer.addWidget(right)
        outer.setSizes([600, 1000])          # the candidate table's six columns fit
        layout = QHBoxLayout(self)
        layout.setContentsMargins(4, 4, 4, 4)
        layout.addWidget(outer)
        self._update_buttons()

    # -- state ----------------------------------------------------------------------------
    def on_session(self, session) -> None:
        if self.view is not None and session is not None and \
                getattr(self, "_session_path", None) == getattr(session, "path", None):
            return
        self._session_path = getattr(session, "path", None)
        self.view = None
        self._clear()
        self.message.setText("open a session to diagnose" if session is None else
                             "press Diagnose: base fit, then every catalogue effect is tried")
        self._update_buttons()

    def on_diagnosis(self, diag) -> None:
        """Redraw when the diagnosis changes; a diagnosis set from elsewhere gets its views
        computed off the GUI thread."""
        if diag is None:
            self.view = None
            self._clear()
        elif self.view is None or self.view.diagnosis is not diag:
            self._start_job(dm.rank_job, diag, effects=self.candidate_effects,
                            on_done=self._finished,
                            busy="ranking the effects for this diagnosis")
            return
        self._update_buttons()

    def _update_buttons(self, *_):
        idle = self.job is None
        has = self.view is not None
        self.run_button.setEnabled(idle and self.state.session is not None)
        self.cancel_button.setEnabled(not idle)
        sel = self.selected_effect()
        self.add_button.setEnabled(idle and has and sel is not None and
                                   sel not in self.view.diagnosis.model.effects)
        self.rank_button.setEnabled(idle and has)
        self.use_button.setEnabled(idle and has)
        self.from_fit.setEnabled(self.state.fit is not None)

    # -- jobs -----------------------------------------------------------------------------
    def _start_job(self, fn, *args, on_done, busy: str, **kw):
        self.progress.setValue(0)
        self.message.setText(busy)
        self._busy_text, self._job_t0 = busy, time.monotonic()
        self._clock.start()
        self.state.status.emit(f"Diagnose: {busy}")
        self.job = workers.start(fn, *args, on_done=on_done, on_error=self._failed,
                                 on_progress=self._progress, on_cancel=self._cancelled,
                                 in_process=True, **kw)
        self._update_buttons()

    def base_model(self):
        fit = self.state.fit
        if fit is None or not self.from_fit.isChecked():
            return None
        return fit.damper_model()

    def start(self) -> None:
        session = self.state.session
        if session is None:
            return
        self._start_job(dm.start_diagnosis, session.samples, session.metadata,
                        base_model=self.base_model(), mode=self.mode.currentData(),
                        effects=self.candidate_effects, on_done=self._finished,
                        busy="fitting the base model")

    def add_selected(self) -> None:
        name = self.selected_effect()
        if not name or self.view is None:
            return
        ranking = self.view.ranking or self._stale
        cand = next((c for c in ranking.candidates if c.effect == name), None) if ranking else None
        if cand is not None and not cand.significant:
            answer = QMessageBox.question(
                self, "Add an effect that is not significant?",
                f"{name} is not significant: {candidate_note(cand)}.\n\nAdding it may raise "
                "the held-out error. Add it anyway?")
            if answer != QMessageBox.Yes:
                return
        self.add_effect(name)

    def add_effect(self, name: str) -> None:
        self._adding = True
        self._start_job(dm.add_effect_job, self.view.diagnosis, name,
                        rerank=self.rerank.isChecked(), effects=self.candidate_effects,
                        on_done=self._finished,
                        busy=f"adding {name}")

    def rank_again(self) -> None:
        if self.view is not None:
            self._start_job(dm.rank_job, self.view.diagnosis, effects=self.candidate_effects,
                            on_done=self._finished, busy="ranking the effects")

    def _finished(self, view: dm.DiagnosisView) -> None:
        self.job = None
        self._clock.stop()
        adding, self._adding = self._adding, False
        if view.ranking is None and self.view is not None and adding:
            # added without re-ranking: keep the ranking that led here on screen, marked stale
            self._stale = self.view.ranking or self._stale
        else:
            self._stale = None
        self.view = view
        self.progress.setValue(1000)
        last = view.diagnosis.history[-1]
        note = ""
        if adding and len(view.diagnosis.history) >= 2:
            before = view.diagnosis.history[-2].validation_rmse_N
            if last.validation_rmse_N > before:
                note = (f"; the held-out error rose ({before:.2f} → {last.validation_rmse_N:.2f}"
                        " N): this effect does not help on cycles it was not fitted to")
        self._report(f"model {last.label}: validation RMSE {last.validation_rmse_N:.2f} N{note}")
        self._draw()
        self._update_buttons()
        self.state.set_diagnosis(view.diagnosis)

    def _progress(self, fraction: float, message: str) -> None:
        self.progress.setValue(int(1000 * max(0.0, min(fraction, 1.0))))
        if message:
            self._busy_text = message
        self._tick()

    def _tick(self) -> None:
        """The job's stage and elapsed time, every second while it runs (a long refit sends
        no progress for a while; the clock shows it is alive)."""
        if self.job is None:
            self._clock.stop()
            return
        self.message.setText(f"{self._busy_text} ({time.monotonic() - self._job_t0:.0f} s)")

    def _failed(self, message: str) -> None:
        self._job_stopped(f"failed: {message}")

    def _cancelled(self) -> None:
        self._job_stopped("cancelled")

    def _job_stopped(self, message: str) -> None:
        self.job = None
        self._clock.stop()
        self._adding = False
        self.progress.setValue(0)
        self._report(message)
        self._update_buttons()

    def _report(self, message: str) -> None:
        """The end of a job, in the tab and in the status bar."""
        self.message.setText(message)
        self.state.status.emit(f"Diagnose: {message}")

    def cancel(self) -> None:
        if self.job is not None:
            self.job.cancel()
            self.message.setText("cancelling…")

    # -- the model to the other tabs ------------------------------------------------------
    def use_model(self, path=None) -> Path:
        """Make the current model the app's fit and parameter set (saved as a fit file)."""
        diag = self.view.diagnosis
        session = self.state.session
        sid = str(session.metadata.get("session_id", "")) if session is not None else ""
        result = fit_result_of(diag, sid)
        if path is None:
            folder = Path(self.state.settings.value("diagnose/dir", "") or
                          tempfile.mkdtemp(prefix="workbench-diagnosis-"))
            label = "_".join(e for e in diag.model.effects) or "base"
            path = folder / f"diagnosed-{sid or 'session'}-{label}.json"
        result.to_json(path)
        self.state.set_fit(result)
        self.state.set_fit_file(Path(path))
        self.message.setText(f"model saved to {path} and sent to Fit and Simulator")
        return Path(path)

    # -- drawing --------------------------------------------------------------------------
    def selected_effect(self) -> str | None:
        rows = self.table.selectionModel().selectedRows() if self.table.selectionModel() else []
        if not rows:
            return None
        item = self.table.item(rows[0].row(), 0)
        return item.text() if item and item.text() != REFERENCE_LABEL else None

    def _clear(self) -> None:
        self.stages.run([])
        self._stale = None
        self.table.setRowCount(0)
        self.verdict.setText("")
        self.explanation.clear()
        self.where.clear()
        self.history.set_history([], [], [])
        for p in self.vs_plots.values():
            p.dots.setData([], [])
            for c in (p.mean, p.upper, p.lower):
                c.setData([], [])
        self.cycle_mean.setData([], [])
        self.cycle_rms.setData([], [])
        self.spectrum_curve.setData([], [])
        self.map_level.clear()

    @property
    def idle(self) -> bool:
        """No job running and the last result fully drawn."""
        return self.job is None and not self.stages.pending

    def _draw(self) -> None:
        """The result in steps (one per event-loop turn): the verdict and ranking first."""
        v = self.view
        diag, views = v.diagnosis, v.views
        hist = diag.history

        def history():
            self.history.set_history([h.label for h in hist], [h.rmse_N for h in hist],
                                     [h.validation_rmse_N for h in hist])

        def vs_view(kind, binned_key, raw, scale):
            return lambda: self.vs_plots[kind].set_data(getattr(views, raw), views.residual_N,
                                                        views.vs[binned_key], scale)

        def maps():
            self.map_level.blockSignals(True)
            self.map_level.clear()
            for m in views.xv_maps:
                self.map_level.addItem(f"{round(m.current_A, 2) + 0.0:g} A")
            self.map_level.blockSignals(False)
            self._draw_map()

        def trends():
            cy = views.cycles
            self.cycle_mean.setData(cy.time_s, cy.mean_N)
            self.cycle_rms.setData(cy.time_s, cy.rms_N)
            ok = views.spectrum_freq_Hz > 0
            self.spectrum_curve.setData(views.spectrum_freq_Hz[ok],
                                        np.maximum(views.spectrum_psd[ok], 1e-12))

        vs_views = [vs_view(kind, key, raw, scale) for kind, key, raw, _l, scale in VS_VIEWS]
        self.stages.run([lambda: self._fill_candidates(diag, v.ranking), history, *vs_views,
                         maps, trends, self._describe_failure])

    def _describe_failure(self) -> None:
        where = self.view.views.where
        parts = "".join(f"<tr><td>{html.escape(k)}</td><td align=right>{val:.2f} N</td></tr>"
                        for k, val in where["loop_parts"].items() if math.isfinite(val))
        levels = "".join(f"<tr><td>{d['current_A']:.2f} A</td><td align=right>"
                         f"{d['rmse_N']:.2f} N</td></tr>" for d in where["levels"])
        self.where.setHtml(f"<p><b>Where it fails</b><br>{html.escape(where['summary'])}</p>"
                           f"<table>{levels}</table><table>{parts}</table>"
                           f"<p><b>Sparse hint</b><br>{html.escape(self.view.hint)}</p>")

    def _draw_map(self, *_):
        if self.view is None:
            return
        maps = self.view.views.xv_maps
        k = self.map_level.currentIndex()
        if 0 <= k < len(maps):
            m = maps[k]
            self.map.set_map(m.x_edges * 1e3, m.v_edges * 1e3, m.mean)

    def _fill_candidates(self, diag, ranking) -> None:
        self.table.setRowCount(0)
        stale = ranking is None
        if stale and self._stale is None:
            added = diag.history[-1].label
            self.verdict.setText(f"{added} added; press “Rank again” to try the remaining "
                                 "effects")
            return
        if stale:
            ranking = self._stale
        cands = ranked_for_display(ranking)
        ref = ranking.reference.validation_rmse_N
        # the first row is what every candidate is compared with: the base refitted by the
        # same stages as the candidates (the history's "base" is the base's own fit)
        rows = [(REFERENCE_LABEL, "", f"{ref:.2f}", "0", "0", "")]
        why = ["the yardstick of the columns; the error history shows the base's own fit"]
        for c in cands:
            rows.append((c.effect, size_text(c), f"{c.score.validation_rmse_N:.2f}",
                         f"{c.delta_bic:.1f}", f"{100 * c.validation_gain:.1f}",
                         "yes" if c.significant else "no"))
            why.append(candidate_note(c))
        self.table.setRowCount(len(rows))
        verdict_row = None
        for i, vals in enumerate(rows):
            for j, text in enumerate(vals):
                item = QTableWidgetItem(text)
                item.setToolTip(why[i])
                if j in (1, 2, 3, 4):
                    item.setTextAlignment(Qt.AlignRight | Qt.AlignVCenter)
                if i == 0:
                    item.setForeground(Qt.darkGray)
                if vals[0] == ranking.verdict:
                    font = item.font()
                    font.setBold(True)
                    item.setFont(font)
                self.table.setItem(i, j, item)
            if vals[0] == ranking.verdict:
                verdict_row = i
        if stale:
            h0, h1 = diag.history[-2], diag.history[-1]
            self.verdict.setText(f"<b>{h1.label} added</b>: validation RMSE "
                                 f"{h0.validation_rmse_N:.2f} → {h1.validation_rmse_N:.2f} N. "
                                 f"The ranking shown is from before; “Rank again” tries the rest.")
            for i in range(self.table.rowCount()):
                for j in range(self.table.columnCount()):
                    self.table.item(i, j).setForeground(Qt.gray)
        elif ranking.verdict:
            self.verdict.setText(f"<b>Verdict: {ranking.verdict}</b> is missing (validation "
                                 f"RMSE {ref:.2f} N → {cands[verdict_row - 1].score.validation_rmse_N:.2f}"
                                 f" N).")
        else:
            self.verdict.setText(f"<b>Verdict: no missing effect found</b> (reference "
                                 f"validation RMSE {ref:.2f} N).")
        if ranking.field_lag is not None and not stale:
            self.verdict.setText(f"{self.verdict.text()} {_sentence_case(ranking.field_lag.sentence())}.")
        if ranking.not_ranked and not stale:
            names = ", ".join(ranking.not_ranked)
            self.verdict.setText(f"{self.verdict.text()} Not ranked: {names} (no current step "
                                 f"in the scored data).")
        self.verdict.setToolTip("\n".join([ranking_rule()] + [
            f"{n}: {w}" for n, w in ranking.not_ranked.items()]))
        self.table.selectRow(verdict_row if verdict_row is not None else 1)
        self._explain_selected()

    def verdict_effect(self) -> str | None:
        """The current ranking's verdict (None when there is none or no current ranking)."""
        r = self.view.ranking if self.view is not None else None
        return None if r is None else r.verdict

    def _explain_selected(self) -> None:
        self._update_buttons()
        name = self.selected_effect()
        ranking = self.view.ranking if self.view is not None else None
        ranking = ranking or self._stale
        if not name or ranking is None:
            return
        from fits.model.effects import get_effect
        eff = get_effect(name)
        cand = next((c for c in ranking.candidates if c.effect == name), None)
        params, why = "", ""
        if cand is not None:
            params = ", ".join(f"{k} = {val:.4g}" for k, val in cand.values.items())
            why = (f"<p><i>{'Significant' if cand.significant else 'Not significant'}:</i> "
                   f"{html.escape(candidate_note(cand))}</p>")
        self.explanation.setHtml(f"<p><b>{html.escape(name)}</b>: {html.escape(eff.explanation)}"
                                 f"</p>{why}<p><i>Signature:</i> {html.escape(eff.signature)}</p>"
                                 f"<p><i>Fitted:</i> {html.escape(params)}</p>")


def ranking_rule() -> str:
    from fits.diagnosis.ranking import verdict_rule
    return verdict_rule()


def _sentence_case(text: str) -> str:
    return text[:1].upper() + text[1:]
