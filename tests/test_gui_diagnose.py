"""Diagnose tab: the diagnosis runs off the GUI thread and its widgets follow it (ranked
candidates, verdict, explanation, residual views, error history), "Add effect" refits and the
history falls, "Use this model" hands a loadable parameter set to the other tabs."""
from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pytestqt")

from PySide6.QtCore import QSettings, Qt  # noqa: E402

from workbench.gui.state import AppState  # noqa: E402

pytestmark = pytest.mark.xdist_group("gui_analysis")

CANDIDATES = ["coulomb_friction", "gas_spring"]


def friction_protocol():
    from workbench.protocol import Protocol, Step
    return Protocol(steps=tuple(Step(current_A=c, frequency_Hz=f, amplitude_m=0.01,
                                     duration_s=2.5, settle_s=0.5)
                                for c in (0.0, 1.0) for f in (2.0,)),
                    name="gui-friction", ramp_s=0.5)


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    from drivers.simrig import simulate_session
    from sessions.store import write_session
    samples, meta = simulate_session(friction_protocol(),
                                     effects={"coulomb_friction": {"force_N": 40.0}}, seed=2)
    return write_session(tmp_path_factory.mktemp("gui_diag") / "s", samples, meta)


@pytest.fixture
def tab(qtbot, tmp_path):
    from workbench.gui.diagnose_tab import DiagnoseTab
    settings = QSettings(str(tmp_path / "s.ini"), QSettings.IniFormat)
    settings.setValue("diagnose/dir", str(tmp_path))
    w = DiagnoseTab(AppState(settings))
    # a shorter catalogue keeps the test quick; the current lag cannot show (no current step
    # in the scored data) and is not ranked
    w.candidate_effects = CANDIDATES + ["current_lag"]
    qtbot.addWidget(w)
    w.show()
    return w


def click(qtbot, button):
    assert button.isEnabled()
    qtbot.mouseClick(button, Qt.LeftButton)


def test_diagnose_add_and_use_model(tab, session, qtbot, monkeypatch):
    from workbench.gui import diagnose_tab
    from workbench.gui.diagnose_tab import REFERENCE_LABEL
    state = tab.state
    assert not tab.run_button.isEnabled()
    state.set_session(session)
    assert tab.run_button.isEnabled() and not tab.add_button.isEnabled()
    tab.rerank.setChecked(True)
    said = []
    state.status.connect(said.append)
    click(qtbot, tab.run_button)
    assert tab.job is not None and not tab.run_button.isEnabled()
    qtbot.waitUntil(lambda: tab.idle, timeout=300_000)
    assert tab.view is not None and state.diagnosis is tab.view.diagnosis
    # the status bar does not keep saying "busy" once the job is over
    assert said[-1].startswith("Diagnose: model base: validation RMSE"), said
    # ranked candidates, verdict preselected and explained
    names = [tab.table.item(i, 0).text() for i in range(tab.table.rowCount())]
    # the first row is the yardstick: the base refitted as the candidates were, whose error
    # the verdict quotes
    assert names[0] == REFERENCE_LABEL and sorted(names[1:]) == sorted(CANDIDATES)
    ref = float(tab.table.item(0, 2).text())
    assert f"{ref:.2f} N" in tab.verdict.text()
    assert names[1] == "coulomb_friction" and tab.verdict_effect() == "coulomb_friction"
    assert "coulomb_friction" in tab.verdict.text()
    assert "Not ranked: current_lag" in tab.verdict.text()
    assert "no current step" in tab.verdict.toolTip()
    assert tab.selected_effect() == "coulomb_friction"
    assert "seals" in tab.explanation.toPlainText()          # the catalogue's explanation
    assert tab.table.item(1, 5).text() == "yes"
    assert float(tab.table.item(1, 3).text()) < -10           # ΔBIC column
    assert tab.table.item(1, 1).text().endswith(" N")         # its fitted size
    assert "held-out" in tab.table.item(1, 0).toolTip()      # why it is significant
    assert "Significant:" in tab.explanation.toPlainText()
    # significant first, then the rest; each says why it is not
    sig = [tab.table.item(i, 5).text() for i in range(1, tab.table.rowCount())]
    assert sig == sorted(sig, key=lambda t: t != "yes")
    assert all(tab.table.item(i, 0).toolTip() for i in range(2, tab.table.rowCount()))
    ref_value = float(tab.table.item(0, 2).text())
    verdict_value = float(tab.table.item(1, 2).text())
    assert f"{ref_value:.2f} N → {verdict_value:.2f} N" in tab.verdict.text()

    # adding a candidate that is not significant asks first; "No" adds nothing
    asked = []
    monkeypatch.setattr(diagnose_tab.QMessageBox, "question",
                        staticmethod(lambda *a: asked.append(a[2]) or diagnose_tab.QMessageBox.No))
    tab.table.selectRow(2)
    other = tab.selected_effect()
    click(qtbot, tab.add_button)
    assert asked and other in asked[0] and "not significant" in asked[0]
    assert tab.job is None and len(tab.view.diagnosis.history) == 1
    tab.table.selectRow(1)
    # residual views drawn from fits.diagnosis.residuals
    views = tab.view.views
    assert 1000 < tab.vs_plots["velocity"].dots.point_count() <= min(len(views.residual_N), 6000)
    x, mean = tab.vs_plots["velocity"].mean.getData()
    assert len(x) > 10 and np.all(np.isfinite(mean))
    assert tab.map_level.count() == len(views.xv_maps) == 2
    assert len(tab.cycle_rms.getData()[0]) == len(views.cycles.time_s) > 5
    assert "Where it fails" in tab.where.toPlainText()
    assert len(tab.history.values) == 1

    # add the verdict: the history grows and falls; the re-ranking finds nothing more
    click(qtbot, tab.add_button)
    qtbot.waitUntil(lambda: tab.idle, timeout=300_000)
    before, after = tab.history.values
    assert after < 0.7 * before
    assert "+coulomb_friction" in tab.message.text()
    assert tab.table.rowCount() == len(CANDIDATES)            # the reference + the rest
    assert tab.verdict_effect() is None and "no missing effect" in tab.verdict.text()

    # the model to the other tabs, as a fit file the simulator loads
    click(qtbot, tab.use_button)
    path = state.fit_file
    assert path is not None and path.is_file() and state.fit is not None
    assert "coulomb_friction" in state.fit.effects
    from fits.estimation.fit import FitResult
    from workbench.vehicle.control import damper_from_fit
    loaded = FitResult.from_json(path)
    assert loaded.effects["coulomb_friction"]["force_N"] == pytest.approx(40.0, rel=0.25)
    damper = damper_from_fit(path)
    assert damper.i_max == pytest.approx(1.0, abs=0.01)

    state.set_diagnosis(None)
    assert tab.view is None and tab.table.rowCount() == 0


def test_point_cloud_draws_its_dots(qtbot):
    import pyqtgraph as pg

    from workbench.gui.plots import PointCloud
    w = pg.PlotWidget()
    w.setBackground("w")
    qtbot.addWidget(w)
    w.resize(300, 200)
    cloud = PointCloud(color=(0, 0, 0, 255))
    w.addItem(cloud)
    rng = np.random.default_rng(0)
    cloud.setData(rng.uniform(0, 1, 400), rng.uniform(0, 1, 400))
    w.getPlotItem().hideAxis("left")
    w.getPlotItem().hideAxis("bottom")
    w.show()
    qtbot.waitExposed(w)
    img = w.grab().toImage()
    dark = sum(img.pixelColor(i, j).value() < 128 for i in range(0, img.width(), 2)
               for j in range(0, img.height(), 2))
    assert dark > 100            # 400 dots of 3 px: exactly zero-length segments draw nothing
