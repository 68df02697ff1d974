"""Live plots for streaming rig data.

Design (why it stays smooth at 3 channels × 10 kS/s):
* data go into a fixed-size `RingBuffer` (thread-safe `append`, so an acquisition thread can
  push blocks directly without a Qt signal per block);
* the curves are created once and only updated with `setData`;
* a redraw `QTimer` (~30 Hz) runs independently of the data rate and does nothing when no new
  data arrived;
* time traces are reduced by *peak* (min/max per bucket) decimation to ~2 points per pixel
  column, so a spike stays visible however many samples fall in a pixel; x–y loops show the
  last `loop_s` seconds, stride-decimated (a loop has no single x to bucket on).
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import QTimer
from PySide6.QtWidgets import QVBoxLayout, QWidget

REDRAW_HZ = 60.0          # ticks; traces and loops alternate, so each is refreshed at ~30 Hz
#: Largest share of the GUI thread's time the live plot may spend drawing; on a loaded machine
#: the frame rate drops instead of the window freezing. At 0.45 a half-frame of ~6.5 ms (3 ×
#: 10 kS/s) still allows the 60 ticks/s, i.e. ~30 frames/s for traces and for loops (at 0.25:
#: 18 frames/s).
DRAW_DUTY = 0.45


class _TimedView(pg.GraphicsLayoutWidget):
    """A layout widget that remembers how long its last paint took."""

    paint_s = 0.0

    def paintEvent(self, event):
        t0 = time.perf_counter()
        super().paintEvent(event)
        self.paint_s = time.perf_counter() - t0


class RingBuffer:
    """The last `capacity` rows of `n_columns` float columns (column 0 is usually time)."""

    def __init__(self, capacity: int, n_columns: int):
        self.capacity = int(capacity)
        self._data = np.zeros((n_columns, self.capacity))
        self._head = 0          # next write position
        self._count = 0
        self.total = 0          # rows ever appended (used to detect new data)
        self._lock = threading.Lock()

    def append(self, columns: np.ndarray) -> None:
        """Append rows: `columns` has shape (n_columns, n_rows)."""
        columns = np.asarray(columns, dtype=float)
        n = columns.shape[1]
        with self._lock:
            if n >= self.capacity:
                self._data[:] = columns[:, -self.capacity:]
                self._head = 0
            else:
                end = self._head + n
                if end <= self.capacity:
                    self._data[:, self._head:end] = columns
                else:
                    first = self.capacity - self._head
                    self._data[:, self._head:] = columns[:, :first]
                    self._data[:, :n - first] = columns[:, first:]
                self._head = end % self.capacity
            self._count = min(self.capacity, self._count + n)
            self.total += n

    def snapshot(self, last: int | None = None) -> np.ndarray:
        """A copy of the stored rows, oldest first (at most `last` of them)."""
        with self._lock:
            n = self._count if last is None else min(self._count, int(last))
            start = (self._head - n) % self.capacity
            if start + n <= self.capacity:
                return self._data[:, start:start + n].copy()
            return np.concatenate([self._data[:, start:], self._data[:, :(start + n) % self.capacity]],
                                  axis=1)

    def clear(self) -> None:
        with self._lock:
            self._head = self._count = 0
            self.total = 0

    def __len__(self) -> int:
        return self._count


def peak_decimate(x: np.ndarray, y: np.ndarray, n_buckets: int) -> tuple[np.ndarray, np.ndarray]:
    """Min and max of y in each of `n_buckets` equal runs of samples, interleaved in time order
    (2 points per bucket); short inputs come back unchanged."""
    n = len(x)
    if n <= 2 * n_buckets or n_buckets < 1:
        return x, y
    per = n // n_buckets
    m = per * n_buckets
    yb = y[:m].reshape(n_buckets, per)
    xb = x[:m].reshape(n_buckets, per)
    i_min = yb.argmin(axis=1)
    i_max = yb.argmax(axis=1)
    rows = np.arange(n_buckets)
    first = np.minimum(i_min, i_max)
    second = np.maximum(i_min, i_max)
    xo = np.empty(2 * n_buckets)
    yo = np.empty(2 * n_buckets)
    xo[0::2], yo[0::2] = xb[rows, first], yb[rows, first]
    xo[1::2], yo[1::2] = xb[rows, second], yb[rows, second]
    return xo, yo


@dataclass(frozen=True)
class Channel:
    key: str            # data column, e.g. force_N
    label: str          # axis label
    units: str          # display units
    scale: float = 1.0  # SI → display (1e3 for m → mm)
    color: str = "#1f77b4"


FORCE = Channel("force_N", "Force", "kN", 1e-3, "#d62728")
DISPLACEMENT = Channel("displacement_m", "Displacement", "mm", 1e3, "#1f77b4")
VELOCITY = Channel("velocity_m_s", "Velocity", "mm/s", 1e3, "#9467bd")
CURRENT = Channel("current_A", "Current", "A", 1.0, "#2ca02c")


class LivePlot(QWidget):
    """Stacked time traces of `traces` (shared time axis) and x–y loops of `loops`
    [(x channel, y channel), ...], all fed from one ring buffer by `append(time_s, data)`."""

    def __init__(self, traces=(FORCE, DISPLACEMENT, CURRENT),
                 loops=((DISPLACEMENT, FORCE), (VELOCITY, FORCE)), *, window_s: float = 10.0,
                 loop_s: float = 2.0, max_rate_Hz: float = 10_000.0, redraw_Hz: float = REDRAW_HZ,
                 max_loop_points: int = 2000, parent=None):
        super().__init__(parent)
        self.traces = tuple(traces)
        self.loops = tuple(loops)
        keys = []
        for ch in list(self.traces) + [c for pair in self.loops for c in pair]:
            if ch.key not in keys:
                keys.append(ch.key)
        self.keys = keys
        self._col = {k: i + 1 for i, k in enumerate(keys)}
        self.window_s = float(window_s)
        self.loop_s = float(loop_s)
        self.max_loop_points = int(max_loop_points)
        self.buffer = RingBuffer(int(window_s * max_rate_Hz) + 1, 1 + len(keys))
        self._drawn: dict[str, int] = {}
        self._phase = 0
        self._next_frame_t = 0.0
        self._interval_s = 1.0 / redraw_Hz
        self.frames = 0                      # trace refreshes
        self.loop_frames = 0                 # loop refreshes
        self.points_drawn = 0                # points handed to setData in the last frame
        self.last_frame_s = 0.0              # redraw + paint time of the last frame

        self.view = _TimedView()
        self.view.setBackground("w")
        layout = QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.addWidget(self.view)
        self.trace_plots, self.trace_curves = [], []
        n_rows = max(len(self.traces), 1)
        first = None
        for row, ch in enumerate(self.traces):
            p = self.view.addPlot(row=row, col=0)
            p.setLabel("left", f"{ch.label} [{ch.units}]")
            p.setClipToView(True)
            p.setMouseEnabled(x=True, y=True)
            if first is None:
                first = p
            else:
                p.setXLink(first)
            if row == len(self.traces) - 1:
                p.setLabel("bottom", "time [s]")
            else:
                p.hideAxis("bottom")          # one time axis for the stack: less to repaint
            curve = p.plot(pen=pg.mkPen(ch.color, width=1))
            curve.setSkipFiniteCheck(True)
            self.trace_plots.append(p)
            self.trace_curves.append(curve)
        self.loop_plots, self.loop_curves = [], []
        per = max(1, n_rows // max(len(self.loops), 1))
        for k, (cx, cy) in enumerate(self.loops):
            p = self.view.addPlot(row=k * per, col=1, rowspan=per)
            p.showGrid(x=True, y=True, alpha=0.25)
            p.setLabel("bottom", f"{cx.label} [{cx.units}]")
            p.setLabel("left", f"{cy.label} [{cy.units}]")
            p.setTitle(f"{cy.label}–{cx.label.lower()} loop", size="9pt")
            curve = p.plot(pen=pg.mkPen(cy.color, width=1))
            self.loop_plots.append(p)
            self.loop_curves.append(curve)
        # Ranges are managed here, not by pyqtgraph's per-frame auto-range: an axis whose range
        # did not change keeps its cached picture, which is most of the cost of a frame.
        self._follow = True
        for p in self.trace_plots + self.loop_plots:
            for side in ("left", "bottom"):
                p.getAxis(side).enableAutoSIPrefix(False)     # units are in the labels
            p.disableAutoRange()
            p.vb.sigRangeChangedManually.connect(self._user_zoomed)
        self._dt_s = None

        self.timer = QTimer(self)
        self.timer.setInterval(int(round(1000.0 / redraw_Hz)))
        self.timer.timeout.connect(self._tick)

    # the redraw timer runs only while the plot is on screen (another tab, a closed window)
    def showEvent(self, event):
        super().showEvent(event)
        self.timer.start()

    def hideEvent(self, event):
        super().hideEvent(event)
        self.timer.stop()

    # --- data (any thread) -----------------------------------------------------------------------
    def append(self, time_s: np.ndarray, data) -> None:
        """Queue a block; missing channels are NaN (velocity is derived if absent)."""
        t = np.asarray(time_s, dtype=float)
        rows = np.empty((1 + len(self.keys), len(t)))
        rows[0] = t
        for k, i in self._col.items():
            if k in data:
                rows[i] = data[k]
            elif k == "velocity_m_s" and "displacement_m" in data and len(t) > 1:
                rows[i] = np.gradient(np.asarray(data["displacement_m"], dtype=float), t)
            else:
                rows[i] = np.nan
        if len(t) > 1:
            self._dt_s = float(t[-1] - t[0]) / (len(t) - 1)
        self.buffer.append(rows)

    def clear(self) -> None:
        self.buffer.clear()
        self._drawn = {}
        self._follow = True
        for c in self.trace_curves + self.loop_curves:
            c.setData([], [])

    def _user_zoomed(self, *_):
        """The user zoomed or panned: stop following the data until `follow()`."""
        self._follow = False

    def follow(self) -> None:
        """Resume automatic ranges (View → Auto-range, or a new run)."""
        self._follow = True
        self._drawn = {}
        self.redraw()

    @staticmethod
    def _sticky(vb, axis: int, lo: float, hi: float) -> None:
        """Widen the range when the data leave it; shrink only when they use < 1/3 of it."""
        if not (np.isfinite(lo) and np.isfinite(hi)):
            return
        span = max(hi - lo, 1e-12)
        cur = vb.viewRange()[axis]
        cur_span = cur[1] - cur[0]
        if lo < cur[0] or hi > cur[1] or span < cur_span / 3:
            pad = 0.1 * span
            if axis == 0:
                vb.setXRange(lo - pad, hi + pad, padding=0)
            else:
                vb.setYRange(lo - pad, hi + pad, padding=0)

    # --- drawing (GUI thread) --------------------------------------------------------------------
    def _buckets(self) -> int:
        width = max((p.vb.width() for p in self.trace_plots), default=800)
        return int(max(100, min(width, 4000)))

    def _tick(self) -> None:
        """Timer: traces and loops are refreshed on alternate ticks (each paint is about half a
        frame), unless the last frame's cost asks for a pause (adaptive frame rate)."""
        if time.perf_counter() < self._next_frame_t - 0.5 * self._interval_s:
            return
        first, second = ("traces", "loops") if self._phase == 0 else ("loops", "traces")
        self._phase ^= 1
        if not self.redraw((first,)):
            self.redraw((second,))

    def redraw(self, parts=("traces", "loops")) -> bool:
        """Update the curves of `parts` that have not seen the newest data; True if any did."""
        total = self.buffer.total
        todo = [p for p in parts if self._drawn.get(p) != total]
        if not todo:
            return False
        t_start = time.perf_counter()
        try:
            return self._redraw(total, todo)
        finally:
            cost = (time.perf_counter() - t_start) + self.view.paint_s
            self.last_frame_s = cost
            self._next_frame_t = t_start + max(self._interval_s, cost / DRAW_DUTY)

    def _redraw(self, total: int, parts) -> bool:
        for part in parts:
            self._drawn[part] = total
        # copy only the rows of the visible window (the buffer is sized for the top rate)
        last = None if not self._dt_s else int(self.window_s / self._dt_s) + 2
        snap = self.buffer.snapshot(last)
        if snap.shape[1] == 0:
            return False
        t = snap[0]
        keep = t >= t[-1] - self.window_s
        t = t[keep]
        cols = snap[:, keep]
        points = 0
        follow = self._follow
        if "traces" in parts:
            n_buckets = self._buckets()
            for ch, curve, p in zip(self.traces, self.trace_curves, self.trace_plots):
                x, y = peak_decimate(t, cols[self._col[ch.key]] * ch.scale, n_buckets)
                curve.setData(x, y)
                points += len(x)
                if follow and len(y):
                    self._sticky(p.vb, 1, float(np.nanmin(y)), float(np.nanmax(y)))
            if follow and self.trace_plots:
                # time axis snapped to whole seconds: its ticks are redrawn once a second
                end = float(np.ceil(t[-1]))
                self.trace_plots[0].vb.setXRange(max(end - self.window_s, min(t[0], end - 1)),
                                                 end, padding=0)
            self.frames += 1
        if "loops" in parts:
            loop_keep = t >= t[-1] - self.loop_s
            stride = max(1, int(np.ceil(int(loop_keep.sum()) / self.max_loop_points)))
            for (cx, cy), curve, p in zip(self.loops, self.loop_curves, self.loop_plots):
                x = cols[self._col[cx.key]][loop_keep][::stride] * cx.scale
                y = cols[self._col[cy.key]][loop_keep][::stride] * cy.scale
                curve.setData(x, y)
                points += len(x)
                if follow and len(x):
                    self._sticky(p.vb, 0, float(np.nanmin(x)), float(np.nanmax(x)))
                    self._sticky(p.vb, 1, float(np.nanmin(y)), float(np.nanmax(y)))
            self.loop_frames += 1
        self.points_drawn = points
        return True

    def curve_lengths(self) -> list[int]:
        """Points currently shown by each curve (traces, then loops) — for tests."""
        out = []
        for c in self.trace_curves + self.loop_curves:
            x, _ = c.getData()
            out.append(0 if x is None else len(x))
        return out
