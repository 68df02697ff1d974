"""Run long jobs off the GUI thread, with progress, cancel, and results delivered as Qt signals.

The job is a plain function from fits/, drivers/, sessions/ or workbench/; it gets a `JobContext`
(progress(fraction, message), should_stop()) if it asks for a `context` keyword.

Two places to run: a thread of Qt's pool (`start`), for short jobs and for jobs that need this
process's objects (a hardware backend); or the job process (`start(..., in_process=True)`), a
spawned Python process kept for the application's life, for the fits and the diagnosis. Those
run for seconds to minutes in Python and numpy code that holds the GIL; in a thread of this
process they stalled the event loop for 100–200 ms at a time. Arguments and results cross by
pickle; progress comes back through a queue and cancel goes out through shared memory.
A thread reads that queue, and the GUI thread emits what it read (every DRAIN_MS): a Qt
signal emitted from a plain Python thread crashed the window (a segfault in the pump thread,
PySide6 6.12, while a diagnosis reported progress).
"""
from __future__ import annotations

import atexit
import inspect
import itertools
import multiprocessing
import queue
import threading
import traceback
from collections.abc import Callable
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from PySide6.QtCore import QObject, QRunnable, QThreadPool, QTimer, Signal

CANCEL_SLOTS = 256          # job ids map onto these cancel flags (never 256 jobs at once)
DRAIN_MS = 25               # how often the GUI thread delivers the job process's messages


class JobSignals(QObject):
    progress = Signal(float, str)
    finished = Signal(object)
    failed = Signal(str)          # one-line message for the user
    cancelled = Signal()


def _wants_context(fn: Callable[..., Any]) -> bool:
    return "context" in inspect.signature(fn).parameters


def _one_line(exc: BaseException) -> str:
    return (f"{type(exc).__name__}: {exc}".splitlines() or [type(exc).__name__])[0]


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
        if _wants_context(fn):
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
            self.signals.failed.emit(_one_line(exc))
            return
        if self.context.should_stop():
            self.signals.cancelled.emit()
        else:
            self.signals.finished.emit(result)


# ------------------------------------------------------------------------ the job process

_child_progress = None      # in the job process: the queue back to the GUI process
_child_cancel = None        # ... and the cancel flags


def _child_init(progress_queue, cancel_flags) -> None:
    global _child_progress, _child_cancel
    _child_progress, _child_cancel = progress_queue, cancel_flags


class _ChildContext:
    """The JobContext a job sees inside the job process."""

    def __init__(self, job_id: int):
        self._id = job_id

    def progress(self, fraction: float, message: str = "") -> None:
        _child_progress.put((self._id, float(fraction), str(message)))

    def should_stop(self) -> bool:
        return bool(_child_cancel[self._id % CANCEL_SLOTS])


def _run_in_child(job_id: int, fn, args, kwargs, wants_context: bool):
    if wants_context:
        kwargs = dict(kwargs, context=_ChildContext(job_id))
    return fn(*args, **kwargs)


def _warm_child() -> None:
    """Import and JIT-load what the fits and the diagnosis use, before the first job."""
    from workbench.warmup import warm_up
    warm_up()


class JobProcess:
    """The spawned process that runs the heavy jobs, one at a time, in submission order."""

    def __init__(self):
        ctx = multiprocessing.get_context("spawn")     # never fork a process running Qt
        self._ctx = ctx
        # One ordered channel for progress (from the job process) and completions (from here):
        # SimpleQueue writes synchronously, so a job's last progress is in the pipe before its
        # result exists, and the pump thread delivers them in that order.
        self._progress = ctx.SimpleQueue()
        self._cancel = ctx.Array("b", CANCEL_SLOTS, lock=False)
        self._ids = itertools.count(1)
        self._running: dict[int, tuple[ProcessJob, Future]] = {}
        self._lock = threading.Lock()
        self._pool = self._new_pool()
        self._inbox: queue.SimpleQueue = queue.SimpleQueue()   # pump thread → GUI thread
        self._drain_timer = QTimer()
        self._drain_timer.timeout.connect(self._drain)
        self._drain_timer.start(DRAIN_MS)
        threading.Thread(target=self._pump, name="job-progress", daemon=True).start()

    def _new_pool(self) -> ProcessPoolExecutor:
        pool = ProcessPoolExecutor(1, mp_context=self._ctx, initializer=_child_init,
                                   initargs=(self._progress, self._cancel))
        pool.submit(_warm_child)
        return pool

    def _pump(self) -> None:
        """The job process's messages, in order, to the GUI thread's inbox (no Qt here)."""
        while True:
            try:
                msg = self._progress.get()
            except (OSError, EOFError, TypeError, ValueError):   # queue closed at exit
                return
            if msg is None:
                return
            self._inbox.put(msg)

    def _drain(self) -> None:
        """In the GUI thread: emit the progress and results the pump thread has read."""
        while True:
            try:
                job_id, fraction, text = self._inbox.get_nowait()
            except queue.Empty:
                return
            if fraction is None:               # the job's future is done
                self._deliver(*self._running.pop(job_id))
                continue
            running = self._running.get(job_id)
            if running is not None:
                running[0].signals.progress.emit(fraction, text)

    def submit(self, job: ProcessJob) -> None:
        job_id = next(self._ids)
        self._cancel[job_id % CANCEL_SLOTS] = 0
        job.bind(self, job_id)
        call = (_run_in_child, job_id, job.fn, job.args, job.kwargs, job.wants_context)
        with self._lock:
            try:
                future = self._pool.submit(*call)
            except BrokenProcessPool:
                self._pool = self._new_pool()
                future = self._pool.submit(*call)
        self._running[job_id] = (job, future)
        future.add_done_callback(lambda f, i=job_id: self._progress.put((i, None, None)))

    def cancel(self, job_id: int) -> None:
        self._cancel[job_id % CANCEL_SLOTS] = 1

    def _deliver(self, job: ProcessJob, future: Future) -> None:
        exc = future.exception()
        if job.context.should_stop():
            job.signals.cancelled.emit()
        elif exc is None:
            job.signals.finished.emit(future.result())
        else:
            if isinstance(exc, BrokenProcessPool):
                with self._lock:
                    self._pool = self._new_pool()
                message = "the job process stopped (out of memory?); it has been restarted"
            else:
                cause = exc.__cause__                     # the job's own traceback, as text
                print(cause if cause is not None else "".join(
                    traceback.format_exception(exc)), flush=True)
                message = _one_line(exc)
            job.signals.failed.emit(message)

    def shutdown(self) -> None:
        self._progress.put(None)
        self._pool.shutdown(wait=False, cancel_futures=True)


class _ProcessJobContext(JobContext):
    def __init__(self, signals: JobSignals):
        super().__init__(signals)
        self._owner: JobProcess | None = None
        self._id = 0

    def cancel(self) -> None:
        super().cancel()
        if self._owner is not None:
            self._owner.cancel(self._id)


class ProcessJob:
    """A job for the job process: same signals, context and cancel() as `Job`."""

    def __init__(self, fn: Callable[..., Any], *args, **kwargs):
        self.signals = JobSignals()
        self.context = _ProcessJobContext(self.signals)
        self.fn, self.args, self.kwargs = fn, args, kwargs
        self.wants_context = _wants_context(fn)

    def bind(self, owner: JobProcess, job_id: int) -> None:
        self.context._owner, self.context._id = owner, job_id

    def cancel(self) -> None:
        self.context.cancel()


_process: JobProcess | None = None


def job_process() -> JobProcess:
    """The application's job process, started (and warmed up) on first use."""
    global _process
    if _process is None:
        _process = JobProcess()
        atexit.register(_process.shutdown)
    return _process


def start(fn: Callable[..., Any], *args, on_done=None, on_error=None, on_progress=None,
          on_cancel=None, in_process: bool = False, **kwargs) -> Job | ProcessJob:
    """Start `fn(*args, **kwargs)` and wire the callbacks: on Qt's thread pool, or with
    `in_process` in the job process (`fn` and its arguments must then pickle)."""
    job = (ProcessJob if in_process else Job)(fn, *args, **kwargs)
    if on_done:
        job.signals.finished.connect(on_done)
    if on_error:
        job.signals.failed.connect(on_error)
    if on_progress:
        job.signals.progress.connect(on_progress)
    if on_cancel:
        job.signals.cancelled.connect(on_cancel)
    if in_process:
        job_process().submit(job)
    else:
        QThreadPool.globalInstance().start(job)
    return job
