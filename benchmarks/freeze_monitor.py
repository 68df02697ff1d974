"""How long the GUI thread's event loop stalled, with the time the OS kept it off the CPU taken out.

A 10 ms QTimer ticks on the GUI thread; the gap between two ticks is how long the window could
not react. On a loaded machine (CI runs two test workers on two cores, and the fits run in the
job process beside them) part of a gap is only the thread waiting on the kernel's run queue for
a CPU, which no code of ours can prevent. Linux reports that wait per thread
(/proc/self/task/<tid>/schedstat, second field, ns), so `freeze_ms` = gap − run-queue wait is
the stall our own code causes: work on the GUI thread, or waiting for the GIL or a lock.
Without schedstat the wait reads as 0 and freeze = gap.
"""
from __future__ import annotations

import threading
import time

from PySide6.QtCore import QTimer


def _runqueue_wait_ns(path: str) -> int:
    try:
        with open(path) as fh:
            return int(fh.read().split()[1])
    except (OSError, IndexError, ValueError):
        return 0


class FreezeMonitor:
    """Create and start on the GUI thread."""

    def __init__(self, interval_ms: int = 10, report_over_ms: float = 100.0):
        self._stat = f"/proc/self/task/{threading.get_native_id()}/schedstat"
        self.timer = QTimer()
        self.timer.setInterval(interval_ms)
        self.timer.timeout.connect(self._tick)
        self.report_over_ms = report_over_ms
        self.worst_gap_ms = 0.0           # raw event-loop gap
        self.worst_freeze_ms = 0.0        # gap minus the run-queue wait inside it
        self.events: list[tuple[float, float, float]] = []   # (s since start, gap, freeze) ms
        self.ticks = 0

    def start(self) -> None:
        self._t0 = self._last = time.perf_counter_ns()
        self._last_wait = _runqueue_wait_ns(self._stat)
        self.timer.start()

    def stop(self) -> None:
        self.timer.stop()

    def _tick(self) -> None:
        now, wait = time.perf_counter_ns(), _runqueue_wait_ns(self._stat)
        gap = (now - self._last) / 1e6
        freeze = gap - (wait - self._last_wait) / 1e6
        self._last, self._last_wait = now, wait
        self.ticks += 1
        self.worst_gap_ms = max(self.worst_gap_ms, gap)
        self.worst_freeze_ms = max(self.worst_freeze_ms, freeze)
        if gap > self.report_over_ms:
            self.events.append((round((now - self._t0) / 1e9, 2), round(gap), round(freeze)))

    def figures(self) -> dict:
        return {"worst_gap_ms": round(self.worst_gap_ms, 1),
                "worst_freeze_ms": round(self.worst_freeze_ms, 1), "ticks": self.ticks,
                "gaps_over_report_ms": self.events}

    def summary(self) -> str:
        return (f"longest event-loop gap {self.worst_gap_ms:.0f} ms, longest freeze net of "
                f"run-queue wait {self.worst_freeze_ms:.0f} ms over {self.ticks} ticks; "
                f"gaps over {self.report_over_ms:.0f} ms (t s, gap, freeze): {self.events}")
