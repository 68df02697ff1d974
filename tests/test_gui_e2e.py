"""End to end through the window (offscreen): acquire on the simulated rig with a hidden effect,
fit, diagnose, add the named effect, see the error fall, send the model to the simulator, get
the comparison table.

Shortened for the CI budget: the protocol is 0 and 1 A × 1 and 4 Hz × 3 s (0.5 s settle), not
the standard 15 steps × 6 s, and the hidden effect is Coulomb friction (±40 N, the benchmark's
magnitude), which the diagnosis names reliably on short records. The ranking tries the whole
catalogue, as `workbench diagnose` does; re-ranking after the add is switched off (it would
only confirm "no missing effect"). The Rig tab is driven when GUI-A's MainWindow is present;
otherwise the session comes from drivers.simrig.simulate_session, written with
sessions.store.write_session, and the three analysis tabs share one AppState.
"""
from __future__ import annotations

import math
import time

import numpy as np
import pytest

pytest.importorskip("pytestqt")

from gui_freeze_monitor import FreezeMonitor  # noqa: E402
from PySide6.QtCore import QSettings  # noqa: E402

from workbench.gui.state import AppState  # noqa: E402

pytestmark = pytest.mark.xdist_group("gui_analysis")

HIDDEN = ("coulomb_friction", {"force_N": 40.0})


def short_protocol():
    from workbench.protocol import Protocol, Step
    return Protocol(steps=tuple(Step(current_A=c, frequency_Hz=f, amplitude_m=0.01,
                                     duration_s=3.0, settle_s=0.5)
                                for c in (0.0, 1.0) for f in (1.0, 4.0)),
                    name="e2e-short", ramp_s=0.5)


def _window(state):
    try:
        from workbench.gui.main_window import MainWindow
    except ImportError:
        return None
    return MainWindow(state)


def test_acquire_fit_diagnose_add_simulate(qtbot, tmp_path):
    tic = time.perf_counter()
    settings = QSettings(str(tmp_path / "settings.ini"), QSettings.IniFormat)
    settings.setValue("folders/sessions", str(tmp_path / "sessions"))
    settings.setValue("diagnose/dir", str(tmp_path))
    state = AppState(settings)
    win = _window(state)
    if win is not None:
        qtbot.addWidget(win)
        win.resize(1600, 1000)
        win.show()
        # the window's first layout and paint is not a job: measure from a shown window
        qtbot.waitExposed(win)
        qtbot.wait(300)
        fit_tab, diag_tab, sim_tab = win.fit_tab, win.diagnose_tab, win.simulator_tab
    else:
        from workbench.gui.diagnose_tab import DiagnoseTab
        from workbench.gui.fit_tab import FitTab
        from workbench.gui.simulator_tab import SimulatorTab
        fit_tab, diag_tab, sim_tab = FitTab(state), DiagnoseTab(state), SimulatorTab(state)
        for w in (fit_tab, diag_tab, sim_tab):
            qtbot.addWidget(w)
    monitor = FreezeMonitor()
    monitor.start()

    # 1. acquire on the simulated rig with the hidden effect
    if win is not None:
        rig = win.rig_tab
        rig.set_backend("sim")
        rig.pace.setCurrentIndex(rig.pace.findData(20.0))    # paced, as the rig freeze test
        rig.set_effects_visible(True)
        rig.effects.setText(f"{HIDDEN[0]}:" + ",".join(f"{k}={v}" for k, v in HIDDEN[1].items()))
        rig.seed.setValue(1)
        rig.editor.set_protocol(short_protocol())
        assert rig.start_acquisition({"operator": "e2e", "damper_id": "sim", "notes": ""})
        qtbot.waitUntil(lambda: state.session is not None, timeout=60_000)
    else:
        from drivers.simrig import simulate_session
        from sessions.store import write_session
        samples, meta = simulate_session(short_protocol(), effects={HIDDEN[0]: HIDDEN[1]},
                                         seed=1)
        state.set_session(write_session(tmp_path / "session", samples, meta))
    assert fit_tab.levels.count() == 2              # the Fit tab followed the new session
    t_acquired = time.perf_counter() - tic
    marks = {"acquired": t_acquired}

    # 2. fit (per level, no effects) off the GUI thread
    fit_tab.start_fit()
    qtbot.waitUntil(lambda: fit_tab.idle and state.fit is not None, timeout=60_000)
    assert state.fit.metrics["nrmse"] < 0.02
    assert all(n > 100 for p in fit_tab.panels.values() for n in p.curve_lengths())
    assert fit_tab.table.rowCount() >= 10

    marks["fitted"] = time.perf_counter() - tic
    # 3. diagnose: the verdict names the hidden effect
    if win is not None:
        win.tabs.setCurrentWidget(diag_tab)
    diag_tab.rerank.setChecked(False)
    diag_tab.start()
    qtbot.waitUntil(lambda: diag_tab.idle and diag_tab.view is not None, timeout=90_000)
    assert diag_tab.verdict_effect() == HIDDEN[0], diag_tab.verdict.text()
    assert diag_tab.selected_effect() == HIDDEN[0]     # the verdict is preselected
    assert state.diagnosis is diag_tab.view.diagnosis

    marks["diagnosed"] = time.perf_counter() - tic
    # 4. add it: the error history falls
    diag_tab.add_selected()
    qtbot.waitUntil(lambda: diag_tab.idle and len(diag_tab.history.values) == 2,
                    timeout=60_000)
    before, after = diag_tab.history.values
    assert after < 0.6 * before, diag_tab.history.values

    marks["added"] = time.perf_counter() - tic
    # 5. to the simulator: the diagnosed model as the app's parameter set
    path = diag_tab.use_model()
    assert state.fit_file == path and path.is_file()
    qtbot.waitUntil(lambda: fit_tab.idle, timeout=30_000)
    if win is not None:
        win.tabs.setCurrentWidget(sim_tab)
    assert sim_tab.damper_choice() == ("fit file", str(path))
    sim_tab.start()
    qtbot.waitUntil(lambda: sim_tab.job is None and sim_tab.run is not None, timeout=60_000)
    assert sim_tab.run.mr is not None
    assert sim_tab.table.rowCount() == 4
    for row in range(4):
        passive, mr = (float(sim_tab.table.item(row, c).text()) for c in (1, 2))
        assert passive > 0 and mr > 0 and math.isfinite(float(sim_tab.table.item(row, 3).text()))
    assert sim_tab.iso.rowCount() >= 4 and sim_tab.iso.item(0, 7).text()
    monitor.stop()
    elapsed = time.perf_counter() - tic
    print(f"\ne2e: acquired in {t_acquired:.1f} s, total {elapsed:.1f} s, history "
          f"{before:.2f} → {after:.2f} N; marks {marks}; {monitor.summary()}")
    # Fits and diagnosis run in the job process; results that fill several plots are drawn one
    # view per event-loop turn. The window must never freeze for more than 100 ms (issue 6);
    # the run-queue wait is taken out, since on a loaded machine (CI: two test workers on two
    # cores) the OS alone can keep the GUI thread off the CPU that long.
    assert monitor.worst_freeze_ms < 100, monitor.summary()
