"""Fit tab: widgets follow the model (session → levels, fit → table and curves), the fit runs
off the GUI thread with progress and cancel, save/load of the parameter set."""
from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("pytestqt")

from PySide6.QtCore import QSettings, Qt  # noqa: E402

from workbench.gui.state import AppState  # noqa: E402

pytestmark = pytest.mark.xdist_group("gui_analysis")


def small_protocol():
    from workbench.protocol import Protocol, Step
    return Protocol(steps=tuple(Step(current_A=c, frequency_Hz=2.0, amplitude_m=0.01,
                                     duration_s=2.0, settle_s=0.5) for c in (0.0, 0.5, 1.0)),
                    name="gui-small", ramp_s=0.5)


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    from drivers.simrig import simulate_session
    from sessions.store import write_session
    samples, meta = simulate_session(small_protocol(), seed=3)
    return write_session(tmp_path_factory.mktemp("gui_fit") / "s", samples, meta)


@pytest.fixture
def tab(qtbot, tmp_path):
    from workbench.gui.fit_tab import FitTab
    state = AppState(QSettings(str(tmp_path / "s.ini"), QSettings.IniFormat))
    w = FitTab(state)
    qtbot.addWidget(w)
    w.show()
    return w


def test_session_fills_the_levels_list(tab, session):
    assert tab.levels.count() == 0
    tab.state.set_session(session)
    assert [tab.levels.item(i).text() for i in range(tab.levels.count())] == \
        ["0 A", "0.5 A", "1 A"]
    assert tab.chosen_levels() == pytest.approx([0.0, 0.5, 1.0], abs=0.01)
    tab.state.set_session(None)
    assert tab.levels.count() == 0


def test_fit_off_thread_fills_table_curves_and_metrics_then_save_and_load(tab, session, qtbot,
                                                                          tmp_path, monkeypatch):
    tab.state.set_session(session)
    tab.levels.item(1).setCheckState(Qt.Unchecked)          # fit 0 and 1 A only
    seen = []
    tab.state.fit_changed.connect(seen.append)
    qtbot.mouseClick(tab.fit_button, Qt.LeftButton)
    assert tab.job is not None and not tab.fit_button.isEnabled()   # returned at once
    qtbot.waitUntil(lambda: tab.idle, timeout=300_000)
    fit = tab.state.fit
    assert seen == [fit] and fit is not None
    assert [round(lv.current_A, 2) for lv in fit.levels] == [0.0, 1.0]
    assert tab.progress.value() == 1000
    assert tab.show_level.count() == 2
    assert tab.table.rowCount() == 10 and tab.table.item(0, 0).text() == "alpha"
    assert tab.table_caption.text() == "Parameters at 0 A"
    assert float(tab.table.item(0, 1).text()) == pytest.approx(fit.levels[0].params["alpha"],
                                                               rel=1e-3)
    lengths = [p.curve_lengths() for p in tab.panels.values()]
    assert all(n > 500 for trio in lengths for n in trio)
    assert "RMSE" in tab.metrics.toPlainText() and "validation" in tab.metrics.toPlainText()
    # the residual shown is measured − model of the chosen level
    panel = tab.panels["time"]
    _, meas = panel.measured.getData()
    _, model = panel.model.getData()
    _, res = panel.residual.getData()
    ok = np.isfinite(res)
    assert np.allclose(res[ok], (meas - model)[ok])
    # the settle intervals (not scored) are drawn grey, and only there
    t_scored, _ = panel.measured.getData()
    t_grey, _ = panel.unscored.getData()
    settle = [(seg["settle_start_s"], seg["settle_stop_s"]) for seg in session.segments]
    inside = [any(a <= t < b for a, b in settle) for t in t_grey[np.isfinite(t_grey)]]
    assert len(inside) > 100 and all(inside)
    assert not any(a <= t < b for t in t_scored[np.isfinite(t_scored)] for a, b in settle)
    tab.show_level.setCurrentIndex(1)
    assert "1 A" in tab.metrics.toPlainText() and tab.table_caption.text() == "Parameters at 1 A"

    # "Save parameters…" offers a file beside the session, not the home folder
    offered = []
    from workbench.gui import fit_tab as fit_mod
    monkeypatch.setattr(fit_mod.QFileDialog, "getSaveFileName",
                        staticmethod(lambda *a, **k: offered.append(a[2]) or ("", "")))
    qtbot.mouseClick(tab.save_button, Qt.LeftButton)
    assert offered == [str(session.path.parent / f"{session.path.name}-fit.json")]

    path = tab.save_fit(tmp_path / "fit.json")
    assert tab.state.fit_file == path
    assert json.loads(path.read_text())["format"] == "damper-workbench-fit/1"
    tab.load_fit(path)
    assert tab.state.fit is not fit and tab.state.fit_file == path
    qtbot.waitUntil(lambda: tab.idle, timeout=300_000)   # model simulated off-thread
    assert all(n > 500 for n in tab.panels["velocity"].curve_lengths())


def test_cancel_stops_the_fit(tab, session, qtbot):
    tab.state.set_session(session)
    qtbot.mouseClick(tab.fit_button, Qt.LeftButton)
    qtbot.mouseClick(tab.cancel_button, Qt.LeftButton)
    qtbot.waitUntil(lambda: tab.idle, timeout=300_000)
    assert tab.message.text() == "cancelled"
    assert tab.state.fit is None and tab.fit_button.isEnabled()


def test_global_mode_with_an_effect_shows_global_and_effect_parameters(tab, session, qtbot):
    tab.state.set_session(session)
    tab.mode.setCurrentIndex(tab.mode.findData("global"))
    tab.set_effects(["fluid_inertia"])
    assert tab.chosen_effects() == ["fluid_inertia"]
    tab.start_fit()
    qtbot.waitUntil(lambda: tab.idle, timeout=300_000)
    fit = tab.state.fit
    assert fit.mode == "global" and "fluid_inertia" in fit.effects
    names = [tab.table.item(i, 0).text() for i in range(tab.table.rowCount())]
    assert "alpha_a" in names and "fluid_inertia.mass_kg" in names
    assert tab.table_caption.text().startswith("Parameters of the law across currents")


def test_undetermined_parameters_are_named():
    from workbench.gui.fit_tab import undetermined_warnings
    rows = [("alpha", 5e4, 50.0, "N/m"), ("beta", 3e6, 3.3e11, "1/m²"),
            ("gamma", 1e6, float("nan"), "1/m²")]
    warns = undetermined_warnings(rows)
    assert len(warns) == 2
    assert warns[0].startswith("beta is not determined") and "1.1e+07 %" in warns[0]
    assert warns[1].startswith("gamma: no standard error")
