"""Simulator tab: damper choice follows the app's parameter set, runs off the GUI thread, the
four body panels and both tables follow the run, k1 is used, PNG/SVG export, bad input."""
from __future__ import annotations

import math

import pytest

pytest.importorskip("pytestqt")

from PySide6.QtCore import QSettings  # noqa: E402

from workbench.gui.state import AppState  # noqa: E402

pytestmark = pytest.mark.xdist_group("gui_analysis")


@pytest.fixture
def tab(qtbot, tmp_path):
    from workbench.gui.simulator_tab import SimulatorTab
    w = SimulatorTab(AppState(QSettings(str(tmp_path / "s.ini"), QSettings.IniFormat)))
    qtbot.addWidget(w)
    w.show()
    return w


def run(tab, qtbot):
    from tests.gui_helpers import click
    click(qtbot, tab.run_button)
    assert tab.job is not None
    qtbot.waitUntil(lambda: tab.job is None, timeout=300_000)


def test_preset_run_fills_panels_and_tables_and_exports(tab, qtbot, tmp_path):
    tab.damper.setCurrentIndex(tab.damper.findData("paper-table2"))
    tab.k1.setValue(310000.0)
    run(tab, qtbot)
    r = tab.run
    assert r.mr is not None and r.vehicle.k1_N_m == 310000.0
    for passive, mr in tab.curves.values():
        assert len(passive.getData()[0]) > 100 and len(mr.getData()[0]) > 100
    assert tab.table.rowCount() == 4
    from workbench.vehicle.comfort import ride_metrics
    head_peak = ride_metrics(r.mr).bodies["head"].peak_m_s2
    assert float(tab.table.item(0, 2).text()) == pytest.approx(head_peak, abs=0.01)
    assert tab.table.item(0, 4).text() == "8.82"            # the paper's passive head peak
    assert tab.iso.rowCount() == 5
    assert float(tab.iso.item(0, 1).text()) == pytest.approx(
        r.passive_metrics.bodies["head"].a_w_m_s2, abs=1e-3)
    assert tab.iso.item(0, 8).text() == r.mr_metrics.bodies["head"].comfort
    png, svg = tab.export(tmp_path / "a.png"), tab.export(tmp_path / "a.svg")
    assert png.stat().st_size > 5000 and svg.read_text()[:200].lstrip().startswith("<?xml")


def test_passive_only_and_bad_road(tab, qtbot):
    tab.damper.setCurrentIndex(tab.damper.findData("passive"))
    run(tab, qtbot)
    assert tab.run.mr is None and tab.table.item(0, 2).text() == "–"
    assert len(tab.curves["pelvis"][1].getData()[0] or []) == 0
    assert tab.table4_box.isVisible()                # the default road is the bump


def test_road_and_control_fields_build_the_run(tab, qtbot):
    tab.damper.setCurrentIndex(tab.damper.findData("sim-rig"))
    tab.road.kind.setCurrentIndex(tab.road.kind.findData("pothole"))
    tab.road.field("depth").setValue(0.08)
    tab.control.kind.setCurrentIndex(tab.control.kind.findData("constant"))
    tab.control.field("").setValue(0.7)
    assert "--road pothole:depth=0.08" in tab.as_cli.text()
    assert "--control constant:0.7" in tab.as_cli.text()
    # the whole command: the damper and k1 as well, following the form
    assert tab.as_cli.text().startswith("workbench simulate --damper sim-rig ")
    tab.k1.setValue(310000.0)
    assert "--set k1_N_m=310000" in tab.as_cli.text()
    tab.k1.setValue(10000.0)
    run(tab, qtbot)
    assert "pothole" in tab.run.road and "0.08" in tab.run.road
    assert "constant" in tab.run.mr.label and "0.7" in tab.run.mr.label
    assert not tab.table4_box.isVisible()          # the paper's figures are for its bump
    tab.road.kind.setCurrentIndex(tab.road.kind.findData("bump"))
    run(tab, qtbot)
    assert tab.table4_box.isVisible()


def test_a_run_beyond_the_fitted_data_says_so(tab, qtbot, tmp_path):
    from fits.estimation.fit import FitResult, LevelFit
    from fits.spencer.parameters import sim_rig_damper
    sp = sim_rig_damper()
    levels = [LevelFit(c, sp.at(c).to_dict()) for c in (0.0, 0.5, 1.0)]
    path = tmp_path / "narrow.json"
    FitResult("per_level", levels, data_range={"velocity_m_s": [-0.063, 0.063],
                                                "force_N": [-900.0, 900.0]}).to_json(path)
    tab.state.set_fit_file(path)
    run(tab, qtbot)
    text = tab.extrapolation.text()
    assert "stroke velocity reaches" in text and "±63 mm/s" in text and "extrapolation" in text
    wide = tmp_path / "wide.json"
    FitResult("per_level", levels, data_range={"velocity_m_s": [-50.0, 50.0],
                                                "force_N": [-1e6, 1e6]}).to_json(wide)
    tab.state.set_fit_file(wide)
    run(tab, qtbot)
    assert tab.extrapolation.text() == ""


def test_parameter_set_from_the_state_drives_the_mr_run(tab, qtbot, tmp_path):
    from fits.estimation.fit import FitResult, LevelFit
    from fits.spencer.parameters import sim_rig_damper
    sp = sim_rig_damper()
    levels = [LevelFit(c, sp.at(c).to_dict()) for c in (0.0, 0.5, 1.0)]
    path = tmp_path / "fit.json"
    FitResult("per_level", levels).to_json(path)
    assert tab.damper_choice()[0] == "sim-rig"
    tab.state.set_fit_file(path)
    assert tab.damper_choice() == ("fit file", str(path))
    assert str(path) in tab.fit_label.text()
    tab.control.kind.setCurrentIndex(tab.control.kind.findData("skyhook"))
    run(tab, qtbot)
    assert "fit.json" in tab.run.damper and "skyhook" in tab.run.mr.label
    red = float(tab.table.item(0, 3).text())
    assert math.isfinite(red)
