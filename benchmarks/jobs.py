"""The GUI's job process: round trip of a trivial job and cancel latency.

Cancel latency is the time from `job.cancel()` on the GUI side until the running job itself has
seen the request (it spins on `context.should_stop()` and stamps the moment). The tests only
check that the request reaches the job; the figures live here.

    python -m benchmarks.jobs [repeats]
"""
from __future__ import annotations

import os
import statistics
import sys
import tempfile
import time
from pathlib import Path


def _noop(context=None):
    return os.getpid()


def _spin(marker: str, context=None):
    while not context.should_stop():
        time.sleep(0.001)
    stamp = time.time()
    Path(marker + ".tmp").write_text(repr(stamp))
    os.replace(marker + ".tmp", marker)          # the reader never sees a half-written stamp
    return "stopped"


def main(argv: list[str] | None = None) -> None:
    os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
    from PySide6.QtCore import QCoreApplication, QEventLoop

    from workbench.gui import workers

    app = QCoreApplication.instance() or QCoreApplication([])
    repeats = int((argv or ["10"])[0])
    workers.job_process()

    def wait(predicate, timeout_s=120.0):
        end = time.monotonic() + timeout_s
        while not predicate() and time.monotonic() < end:
            app.processEvents(QEventLoop.AllEvents, 5)
        return predicate()

    round_trips, cancels = [], []
    for _ in range(repeats):
        got = []
        tic = time.perf_counter()
        workers.start(_noop, in_process=True, on_done=got.append)
        wait(lambda got=got: bool(got))
        round_trips.append(time.perf_counter() - tic)
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(repeats):
            marker = Path(tmp) / f"m{k}"
            job = workers.start(_spin, str(marker), in_process=True)
            wait(lambda: False, 0.2)             # let it start spinning
            t_cancel = time.time()
            job.cancel()
            wait(marker.exists)
            cancels.append(float(marker.read_text()) - t_cancel)
    load = os.getloadavg()[0]
    print(f"job process, {repeats} runs, load {load:.1f} on {os.cpu_count()} cores")
    for name, xs in (("round trip of a trivial job", round_trips),
                     ("cancel → the job sees it", cancels)):
        print(f"  {name:30s} median {1e3 * statistics.median(xs):7.1f} ms, "
              f"worst {1e3 * max(xs):7.1f} ms")


if __name__ == "__main__":
    main(sys.argv[1:])
