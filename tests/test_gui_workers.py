"""Jobs in the job process: results, progress and one-line failures come back as signals, and
cancel reaches the running job."""
from __future__ import annotations

import os
import pathlib
import time

import pytest

pytest.importorskip("pytestqt")

from workbench.gui import workers  # noqa: E402

pytestmark = pytest.mark.xdist_group("gui_analysis")


def square_with_progress(x, context=None):
    context.progress(0.5, "half way")
    return x * x, os.getpid()


def spin_until_cancelled(marker, context=None):
    """Writes `marker` once the job itself has seen the stop request."""
    deadline = time.monotonic() + 600
    while not context.should_stop() and time.monotonic() < deadline:
        time.sleep(0.01)
    if context.should_stop():
        pathlib.Path(marker).write_text(str(os.getpid()))
    return "stopped" if context.should_stop() else "not cancelled"


def fail():
    raise ValueError("the session has no force channel\nsecond line")


def run(qtbot, fn, *args, act=None):
    got = {}
    job = workers.start(fn, *args, in_process=True,
                        on_done=lambda r: got.setdefault("done", r),
                        on_error=lambda m: got.setdefault("error", m),
                        on_progress=lambda f, m: got.setdefault("progress", (f, m)),
                        on_cancel=lambda: got.setdefault("cancelled", True))
    if act:
        act(job)
    qtbot.waitUntil(lambda: bool({"done", "error", "cancelled"} & set(got)), timeout=300_000)
    return got


def test_result_and_progress_come_back_from_another_process(qtbot):
    got = run(qtbot, square_with_progress, 7)
    value, pid = got["done"]
    assert value == 49 and pid != os.getpid()
    assert got["progress"] == (0.5, "half way")


def test_cancel_reaches_the_running_job(qtbot, tmp_path):
    marker = tmp_path / "stopped-by"
    got = run(qtbot, spin_until_cancelled, str(marker),
              act=lambda job: qtbot.wait(500) or job.cancel())
    assert got.get("cancelled") and "done" not in got
    # the job itself saw the request, in the job process (it spins 10 min otherwise)
    qtbot.waitUntil(marker.exists, timeout=300_000)
    assert int(marker.read_text()) != os.getpid()


def test_a_failure_is_one_line(qtbot):
    got = run(qtbot, fail)
    assert got["error"] == "ValueError: the session has no force channel"
