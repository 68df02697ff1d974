"""Drawing in steps: one step per event-loop turn, and a new run drops the old one's rest."""
from __future__ import annotations

import pytest

pytest.importorskip("pytestqt")

from PySide6.QtCore import QCoreApplication  # noqa: E402

from workbench.gui.staged import Stages  # noqa: E402


def test_one_step_per_turn_and_a_new_run_replaces_the_old(qtbot):
    stages = Stages()
    done = []
    stages.run([lambda: done.append("a1"), lambda: done.append("a2"), lambda: done.append("a3")])
    assert done == [] and stages.pending          # nothing runs inside run()
    QCoreApplication.processEvents()               # the first turn runs one step only
    assert done == ["a1"]
    stages.run([lambda: done.append("b1")])        # a new result arrives: a2, a3 are dropped
    qtbot.waitUntil(lambda: not stages.pending)
    qtbot.wait(20)
    assert done == ["a1", "b1"]
