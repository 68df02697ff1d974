"""Run long jobs off the GUI thread, with progress, cancel, and results delivered as Qt signals.

The job is a plain function from fits/, drivers/, sessions/ or workbench/; it gets a `JobContext`
(progress(fraction, message), should_stop()) if it asks for a `context` keyword.
"""
from __future__ import annotations

import inspect
import threading
import traceback
from typing import Any, Callable

from PySide6.QtCore import QObject, QRunnable, QThreadPool, Signal


class JobSignals(QObject):
    progress = Signal(float, str)
    finished = Signal(object)
    failed = Signal(str)          # one-line message for the user
    cancelled = Signal()


class JobContext:
    def __init__(self, signals: JobSignals):
        self._signals = signals
        self._stop = threading.Event()

    def progress(self, fraction: float, message: str = "") -> None:
        self._signals.progress.emit(float(fraction), str(message))

    def should_stop(self) -> bool:
        return self._stop.is_set()

    def cancel(self) -> None:
        self._stop.set()


class Job(QRunnable):
    def __init__(self, fn: Callable[..., Any], *args, **kwargs):
        super().__init__()
        self.signals = JobSignals()
        self.context = JobContext(self.signals)
        self._fn, self._args, self._kwargs = fn, args, kwargs
        if "context" in inspect.signature(fn).parameters:
            self._kwargs["context"] = self.context

    def cancel(self) -> None:
        self.context.cancel()

    def run(self) -> None:
        try:
            result = self._fn(*self._args, **self._kwargs)
        except Exception as exc:  # shown to the user as one line; details to stderr
            if self.context.should_stop():
                self.signals.cancelled.emit()
                return
            traceback.print_exc()
            self.signals.failed.emit(f"{type(exc).__name__}: {exc}".splitlines()[0])
            return
        if self.context.should_stop():
            self.signals.cancelled.emit()
        else:
            self.signals.finished.emit(result)


def start(fn: Callable[..., Any], *args, on_done=None, on_error=None, on_progress=None,
          on_cancel=None, **kwargs) -> Job:
    """Start `fn(*args, **kwargs)` on the global thread pool and wire the callbacks."""
    job = Job(fn, *args, **kwargs)
    if on_done:
        job.signals.finished.connect(on_done)
    if on_error:
        job.signals.failed.connect(on_error)
    if on_progress:
        job.signals.progress.connect(on_progress)
    if on_cancel:
        job.signals.cancelled.connect(on_cancel)
    QThreadPool.globalInstance().start(job)
    return job
