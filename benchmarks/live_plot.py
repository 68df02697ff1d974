"""Live plot at 3 channels × 10 kS/s: redraw time per frame and achieved frame rate.

A producer thread pushes 250-sample blocks (25 ms) of force, displacement and current at
wall-clock pace into `workbench.gui.live_plot.LivePlot` (10 s trace window, 2 s loops), as an
acquisition thread does; the GUI thread runs the plot's own ~30 Hz timer. Reported: frame cost
(setData + decimation, and paint), frames per second, points per frame, and the same with peak
decimation switched off for comparison. Offscreen unless a display is set.

    python -m benchmarks.live_plot [seconds]
"""
from __future__ import annotations

import os
import sys
import threading
import time

import numpy as np

RATE_HZ = 10_000.0
BLOCK = 250          # 25 ms blocks: data arrive faster than the 30 Hz redraw


def _producer(plot, seconds: float, stop: threading.Event) -> None:
    t0 = time.monotonic()
    k = 0
    rng = np.random.default_rng(0)
    while not stop.is_set() and k * BLOCK / RATE_HZ < seconds:
        due = t0 + (k + 1) * BLOCK / RATE_HZ
        delay = due - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        t = (k * BLOCK + np.arange(BLOCK)) / RATE_HZ
        x = 0.01 * np.sin(2 * np.pi * 2.0 * t)
        v = 0.02 * np.pi * 2.0 * np.cos(2 * np.pi * 2.0 * t)
        f = 1200.0 * np.tanh(v / 0.03) + 4000.0 * x + rng.normal(0, 5, BLOCK)
        plot.append(t, {"force_N": f, "displacement_m": x, "velocity_m_s": v,
                        "current_A": np.full(BLOCK, 0.5) + rng.normal(0, 0.002, BLOCK)})
        k += 1


def run(seconds: float = 8.0, decimate: bool = True) -> dict[str, float]:
    from PySide6.QtWidgets import QApplication

    from workbench.gui import live_plot

    app = QApplication.instance() or QApplication([])
    plot = live_plot.LivePlot(max_rate_Hz=RATE_HZ)
    plot.resize(1100, 750)
    plot.show()
    if not decimate:
        live_plot_peak = live_plot.peak_decimate
        live_plot.peak_decimate = lambda x, y, n: (x, y)
    costs, paints = [], []
    original = plot.redraw

    def timed(*parts):
        t = time.perf_counter()
        drew = original(*parts)
        if drew:
            costs.append(time.perf_counter() - t)
            paints.append(plot.view.paint_s)
        return drew

    plot.redraw = timed
    for _ in range(10):
        app.processEvents()
    stop = threading.Event()
    th = threading.Thread(target=_producer, args=(plot, seconds, stop), daemon=True)
    frames0 = plot.frames
    t0 = time.monotonic()
    th.start()
    while th.is_alive():
        app.processEvents()
        time.sleep(0.002)
    wall = time.monotonic() - t0
    if not decimate:
        live_plot.peak_decimate = live_plot_peak
    frames = plot.frames - frames0
    loop_frames = plot.loop_frames
    out = {"seconds": wall, "frames": frames, "fps": frames / wall, "loop_fps": loop_frames / wall,
           "setdata_ms_median": 1e3 * float(np.median(costs)),
           "setdata_ms_p95": 1e3 * float(np.percentile(costs, 95)),
           "paint_ms_median": 1e3 * float(np.median(paints)),
           "paint_ms_p95": 1e3 * float(np.percentile(paints, 95)),
           "frame_ms_max": 1e3 * float(np.max(np.array(costs) + np.array(paints))),
           "points_per_frame": sum(plot.curve_lengths()),
           "samples_in_window": int(plot.window_s * RATE_HZ) * 3}
    plot.close()
    return out


def main(argv: list[str] | None = None) -> None:
    os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
    argv = sys.argv[1:] if argv is None else argv
    seconds = float(argv[0]) if argv else 8.0
    print(f"3 channels × {RATE_HZ:.0f} S/s, blocks of {BLOCK}, {seconds:g} s, "
          f"platform {os.environ.get('QT_QPA_PLATFORM') or 'native'}, load {os.getloadavg()[0]:.1f}")
    for decimate in (True, False):
        r = run(seconds, decimate)
        label = "peak decimation" if decimate else "no decimation  "
        print(f"{label}: traces {r['fps']:4.1f} frames/s, loops {r['loop_fps']:4.1f} frames/s; "
              f"per half-frame: setData {r['setdata_ms_median']:.1f} ms "
              f"(p95 {r['setdata_ms_p95']:.1f}), paint {r['paint_ms_median']:.1f} ms "
              f"(p95 {r['paint_ms_p95']:.1f}), worst frame {r['frame_ms_max']:.0f} ms, "
              f"{r['points_per_frame']:,} points shown for {r['samples_in_window']:,} samples")


if __name__ == "__main__":
    main()
