"""Characterise tab, driven through its buttons like a person: characterise the open session
off the GUI thread, load a spec and see its pass/fail rows and overlay, add a comparison run,
export the tables and write the report (file dialogs answered by stubs)."""
from __future__ import annotations

import pytest

pytest.importorskip("pytestqt")

from PySide6.QtCore import QSettings  # noqa: E402
from PySide6.QtWidgets import QFileDialog  # noqa: E402

from tests.gui_helpers import click  # noqa: E402
from workbench.gui.state import AppState  # noqa: E402

pytestmark = pytest.mark.xdist_group("gui_analysis")

SPEC = """
name = "gui spec"
[[force]]
current_A = 0.0
velocity_m_s = 0.0628
rebound_N = 5000.0
tolerance_pct = 5.0
[[force]]
current_A = 1.0
velocity_m_s = 0.0628
rebound_N = {reb_1A:.1f}
tolerance_pct = 10.0
[friction]
max_N = 1000.0
"""


def small_protocol(currents=(0.0, 1.0)):
    from workbench.protocol import Protocol, Step
    steps = [Step(0.0, 1.0, 0.01, cycles=3.0, settle_s=1.0, test="current_step"),
             Step(1.0, 1.0, 0.01, cycles=3.0, settle_s=0.0, test="current_step"),
             Step(0.0, 0.0637, 0.01, cycles=2.0, settle_s=2.0, test="friction")]
    steps += [Step(i, f, 0.01, cycles=3.0, warmup_cycles=1.0, settle_s=0.5,
                   test="characteristic") for i in currents for f in (1.0, 3.0)]
    return Protocol(steps=tuple(steps), sample_rate_Hz=1000.0, ramp_s=1.0, name="gui-lab")


@pytest.fixture(scope="module")
def sessions(tmp_path_factory):
    from drivers.simrig import simulate_session
    from sessions.store import write_session
    root = tmp_path_factory.mktemp("gui_char")
    a = write_session(root / "a", *simulate_session(small_protocol(), seed=1,
                                                    effects={"current_lag": {"tau_s": 0.02}}))
    b = write_session(root / "b", *simulate_session(small_protocol((0.0, 0.5)), seed=2))
    return a, b


@pytest.fixture
def tab(qtbot, tmp_path):
    from workbench.gui.characterise_tab import CharacteriseTab
    w = CharacteriseTab(AppState(QSettings(str(tmp_path / "s.ini"), QSettings.IniFormat)))
    qtbot.addWidget(w)
    w.resize(1400, 900)
    w.show()
    return w


def answer_files(monkeypatch, *, open_file=None, folder=None):
    """File dialogs answer with these paths (as a person choosing them would)."""
    monkeypatch.setattr(QFileDialog, "getOpenFileName",
                        staticmethod(lambda *a, **k: (str(open_file), "")))
    monkeypatch.setattr(QFileDialog, "getExistingDirectory",
                        staticmethod(lambda *a, **k: str(folder)))


def run(qtbot, tab):
    click(qtbot, tab.run_button)
    assert tab.job is not None and not tab.run_button.isEnabled()
    qtbot.waitUntil(lambda: tab.idle, timeout=300_000)
    assert tab.result is not None, tab.message.text()


def test_characterise_spec_compare_export_report(tab, sessions, qtbot, monkeypatch, tmp_path):
    a, b = sessions
    assert not tab.run_button.isEnabled()                    # nothing open yet
    tab.state.set_session(a)
    assert tab.run_button.isEnabled() and not tab.export_button.isEnabled()
    said = []
    tab.state.status.connect(said.append)
    run(qtbot, tab)
    r = tab.result
    assert said[-1].startswith("Characterise: ") and "points" in said[-1]
    # the characteristic: one curve per current and direction, drawn
    assert {(c.current_A, c.direction) for c in r.curves} == {
        (0.0, "rebound"), (0.0, "compression"), (1.0, "rebound"), (1.0, "compression")}
    curves = [i for i in tab.fv_plot.getPlotItem().listDataItems() if i.xData is not None
              and len(i.xData)]
    assert len(curves) == 4
    # the loops page lists the chosen current's steps with their energy
    tab.pages.setCurrentIndex(1)
    tab.loop_level.setCurrentIndex(tab.loop_level.findData(1.0))
    qtbot.waitUntil(lambda: tab.loops_table.rowCount() == 2)
    energies = sorted(float(tab.loops_table.item(k, 1).text()) for k in range(2))
    assert energies == pytest.approx(sorted(lp.energy_J for lp in r.loops
                                            if lp.current_A == 1.0 and
                                            lp.test == "characteristic"), rel=1e-3)
    # the MR page: the current step's response is drawn and in the summary
    assert len(r.steps) == 1 and r.steps[0].reliable
    assert "step response t10→t90" in tab.summary.toPlainText()
    assert len(tab.step_plot.getPlotItem().listDataItems()) >= 2
    # a spec through its button: one target fails (0 A), one passes (1 A)
    reb_1A = next(p.force_N for p in r.points if p.current_A == 1.0 and p.frequency_Hz < 1.5
                  and p.direction == "rebound" and p.test == "characteristic")
    spec = tmp_path / "spec.toml"
    spec.write_text(SPEC.format(reb_1A=reb_1A))
    answer_files(monkeypatch, open_file=spec)
    click(qtbot, tab.spec_button)
    assert "gui spec" in tab.spec_label.text() and tab.clear_spec_button.isEnabled()
    run(qtbot, tab)
    rep = tab.result.spec
    assert rep.verdict == "FAIL"
    verdicts = [tab.spec_table.item(k, 0).text() for k in range(tab.spec_table.rowCount())]
    assert verdicts == [row.verdict for row in rep.rows] and {"PASS", "FAIL"} <= set(verdicts)
    assert "FAIL" in tab.verdict.text()
    # the spec's bands are drawn over the characteristic
    from pyqtgraph import ErrorBarItem
    bands = [i for i in tab.fv_plot.getPlotItem().items if isinstance(i, ErrorBarItem)]
    assert len(bands) == 2                                   # one pass, one fail group
    # another run overlaid
    answer_files(monkeypatch, folder=b.path)
    click(qtbot, tab.compare_button)
    assert b.path.name in tab.compare_label.text()
    run(qtbot, tab)
    assert len(tab.others) == 1
    names = [i.name() for i in tab.fv_plot.getPlotItem().listDataItems()]
    assert any(n and n.startswith(b.path.name) for n in names)
    # export and report through their buttons
    out = tmp_path / "exported"
    answer_files(monkeypatch, folder=out)
    click(qtbot, tab.export_button)
    assert (out / "damper_table.csv").is_file() and (out / "points.csv").is_file()
    assert (out / "damper_0A.dpr").is_file() and "Simulator" in tab.message.text()
    report = tmp_path / "report"
    answer_files(monkeypatch, folder=report)
    click(qtbot, tab.report_button)
    assert tab.job is not None                   # written off the GUI thread
    qtbot.waitUntil(lambda: tab.idle, timeout=300_000)
    assert "report written" in tab.message.text()
    assert (report / "index.html").is_file() and (report / "report.pdf").is_file()
    assert "gui spec" in (report / "index.html").read_text()
    # clearing the spec and the comparison
    click(qtbot, tab.clear_spec_button)
    click(qtbot, tab.clear_compare_button)
    assert tab.spec_path is None and tab.compare_paths == [] and tab.others == []


def test_bad_spec_and_outputs_inside_the_session_are_refused(tab, sessions, qtbot,
                                                            monkeypatch, tmp_path):
    a, _ = sessions
    tab.state.set_session(a)
    bad = tmp_path / "bad.toml"
    bad.write_text("[[force]]\ncurrent_A = 0\nvelocity_m_s = 0.1\nrebound_N = 1\n")
    answer_files(monkeypatch, open_file=bad)
    click(qtbot, tab.spec_button)
    assert "tolerance" in tab.message.text() and tab.spec_path is None
    run(qtbot, tab)
    answer_files(monkeypatch, folder=a.path / "tables")
    click(qtbot, tab.export_button)
    assert "inside the session folder" in tab.message.text()
    assert not (a.path / "tables").exists()
    # settings from the controls reach the analysis
    tab.window.setValue(2.0)
    tab.warmup.setValue(0)
    run(qtbot, tab)
    assert tab.result.settings.window_fraction == pytest.approx(0.02)
    assert tab.result.settings.warmup_cycles == 0
    assert max(p.n_cycles for p in tab.result.points if p.test == "characteristic") == 3
