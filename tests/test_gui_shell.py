"""The window shell: tab order, menus and shortcuts, About versions, remembered geometry, status
bar, plot export (PNG/SVG), the live plot's ring buffer and peak decimation, and `workbench gui`
starting on the simulated rig."""
from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
from PySide6.QtCore import QSettings
from PySide6.QtGui import QKeySequence

from workbench.gui.dialogs import AboutDialog, versions
from workbench.gui.live_plot import LivePlot, RingBuffer, peak_decimate
from workbench.gui.main_window import TAB_NAMES, MainWindow
from workbench.gui.plots import export_widget
from workbench.gui.state import AppState

pytestmark = pytest.mark.xdist_group("gui")


def make_state(tmp_path):
    state = AppState(QSettings(str(tmp_path / "settings.ini"), QSettings.IniFormat))
    state.settings.setValue("folders/sessions", str(tmp_path / "sessions"))
    return state


@pytest.fixture
def window(qtbot, tmp_path):
    w = MainWindow(make_state(tmp_path))
    qtbot.addWidget(w)
    w.show()
    return w


def test_tabs_in_order_with_ctrl_number_shortcuts(qtbot, window):
    assert [window.tabs.tabText(i) for i in range(window.tabs.count())] == list(TAB_NAMES)
    assert window.rig_tab.backend_key() == "sim"                  # simulated rig by default
    for k, action in enumerate(window.tab_actions):
        assert action.shortcut() == QKeySequence(f"Ctrl+{k + 1}")
        action.trigger()
        assert window.tabs.currentIndex() == k


def test_file_menu_shortcuts(window):
    menus = {a.text().replace("&", ""): a.menu() for a in window.menuBar().actions()}
    assert list(menus) == ["File", "View", "Help"]
    file_actions = {a.text().replace("&", ""): a for a in menus["File"].actions() if a.text()}
    assert file_actions["Open session…"].shortcut() == QKeySequence("Ctrl+O")
    assert file_actions["Import files…"].shortcut() == QKeySequence("Ctrl+I")
    assert file_actions["Quit"].shortcut() == QKeySequence("Ctrl+Q")
    assert "Export plot…" in file_actions and "Recent sessions" in file_actions
    assert any(a.text().replace("&", "") == "About" for a in menus["Help"].actions())


def test_about_lists_versions(qtbot):
    v = versions()
    for name in ("Python", "Qt", "PySide6", "pyqtgraph", "numpy", "scipy", "lmfit", "numba", "nidaqmx"):
        assert name in v and v[name]
    # the installed Qt binding is PySide6-Essentials, which provides the PySide6 import
    assert v["PySide6"] != "not installed" and v["PySide6"].split()[0][0].isdigit()
    d = AboutDialog()
    qtbot.addWidget(d)
    assert v["pyqtgraph"] in d.label.text() and "lmfit" in d.label.text()


def test_geometry_and_tab_remembered(qtbot, tmp_path):
    state = make_state(tmp_path)
    w = MainWindow(state)
    qtbot.addWidget(w)
    w.show()
    w.resize(1111, 777)
    w.tabs.setCurrentIndex(1)
    qtbot.wait(50)
    w.close()
    w2 = MainWindow(state)
    qtbot.addWidget(w2)
    assert not state.settings.value("window/geometry").isEmpty()
    # restoreGeometry clamps to the screen (the offscreen screen is 800 px wide)
    avail = w2.screen().availableGeometry()
    assert w2.width() == min(1111, avail.width()) and abs(w2.height() - min(777, avail.height())) <= 2
    assert w2.tabs.currentIndex() == 1


def test_status_bar_follows_state(window):
    window.state.status.emit("fitting 3 of 5 levels")
    assert window.statusBar().currentMessage() == "fitting 3 of 5 levels"


def test_export_plot_png_and_svg(qtbot, window, tmp_path):
    plot = window.rig_tab.plot
    t = np.arange(2000) / 1000.0
    plot.append(t, {"force_N": 1e3 * np.sin(6 * t), "displacement_m": 0.01 * np.sin(6 * t),
                    "current_A": np.ones_like(t)})
    plot.redraw()
    window.tabs.setCurrentIndex(0)
    view = window.current_plot_view()
    assert view is plot.view
    png = export_widget(view, tmp_path / "rig.png")
    svg = export_widget(view, tmp_path / "rig.svg")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000
    body = svg.read_bytes()
    assert b"<svg" in body[:2000] and (b"polyline" in body or b"<path" in body)
    # the right-click "Export…" dialog offers SVG through the same writer, not pyqtgraph's
    from pyqtgraph.exporters import SVGExporter, listExporters
    svg_exporters = [e for e in listExporters() if "SVG" in e.Name]
    assert len(svg_exporters) == 1 and svg_exporters[0] is not SVGExporter
    svg_exporters[0](plot.view.scene()).export(str(tmp_path / "menu.svg"))
    assert b"<svg" in (tmp_path / "menu.svg").read_bytes()[:2000]


def test_ring_buffer_wraps_and_keeps_order():
    rb = RingBuffer(10, 2)
    for k in range(4):
        a = np.arange(k * 4, k * 4 + 4, dtype=float)
        rb.append(np.vstack([a, -a]))
    snap = rb.snapshot()
    assert len(rb) == 10 and rb.total == 16
    assert snap[0].tolist() == list(range(6, 16)) and snap[1].tolist() == [-x for x in range(6, 16)]
    assert rb.snapshot(3)[0].tolist() == [13, 14, 15]
    rb.append(np.vstack([np.arange(100.0), np.arange(100.0)]))      # a block longer than the buffer
    assert rb.snapshot()[0].tolist() == list(range(90, 100))


def test_peak_decimation_keeps_spikes():
    x = np.arange(100_000) / 10_000.0
    y = np.sin(x)
    y[31_234] = 50.0
    y[77_777] = -40.0
    xd, yd = peak_decimate(x, y, 500)
    assert len(xd) == 1000 and np.all(np.diff(xd) >= 0)
    assert yd.max() == 50.0 and yd.min() == -40.0
    short_x, short_y = peak_decimate(x[:100], y[:100], 500)
    assert len(short_x) == 100


def test_live_plot_redraws_only_new_data(qtbot):
    p = LivePlot(redraw_Hz=1000)
    qtbot.addWidget(p)
    p.timer.stop()
    t = np.arange(10_000) / 10_000.0
    p.append(t, {"force_N": np.sin(t), "displacement_m": np.cos(t), "current_A": t})
    assert p.redraw() and not p.redraw()            # nothing new → no work
    lengths = p.curve_lengths()
    assert all(n > 0 for n in lengths) and max(lengths[:3]) <= 2 * 4000


def test_workbench_gui_starts_on_sim_and_takes_screenshots(tmp_path):
    env = {**os.environ, "QT_QPA_PLATFORM": "offscreen", "HOME": str(tmp_path),
           "XDG_CONFIG_HOME": str(tmp_path / "config")}
    out = tmp_path / "shots"
    r = subprocess.run([sys.executable, "-m", "workbench.cli", "gui", "--screenshot-dir", str(out)],
                       env=env, capture_output=True, text=True, timeout=480)   # ~30 s idle
    assert r.returncode == 0, r.stderr
    names = sorted(p.name for p in out.glob("*.png"))
    assert names == sorted(f"{n.lower()}.png" for n in TAB_NAMES)
    assert all(p.stat().st_size > 10_000 for p in out.glob("*.png"))


def test_startup_window_shows_each_loading_step(qtbot):
    from workbench.gui.startup import STEPS, StartupWindow, load_with_progress
    w = StartupWindow()
    qtbot.addWidget(w)
    w.show()
    warmed = []
    load_with_progress(w, warm_up=lambda: warmed.append(w.progress.value()))
    assert w.messages == [f"loading the {what}…" for _, what in STEPS] + [
        "running each kernel once…", "opening the window…"]
    assert warmed == [len(STEPS)] and w.progress.value() == w.progress.maximum()
