"""Shared fixtures. Real measurements live outside the project, in ../shared/data."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")

PROJECT_ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = PROJECT_ROOT.parent / "shared" / "data"
QUIROZ_DIR = SHARED_DATA / "quiroz-utfsm-sinusoidal"


@pytest.fixture(scope="session")
def quiroz_dir() -> Path:
    """The real Quiroz/UTFSM sinusoidal measurements; skips when they are not beside the project."""
    if not QUIROZ_DIR.is_dir() or not any(QUIROZ_DIR.glob("*.txt")):
        pytest.skip(f"real data not found at {QUIROZ_DIR} (it lives in ../shared/data, outside the project)")
    return QUIROZ_DIR


class _NoMonitor:
    def start(self) -> None:
        pass


@pytest.fixture
def freeze_monitor(request):
    """The event loop's longest freeze over a test, measured only for `benchmarks.gui_freeze`.

    Tests never assert it (it depends on the machine's load); with WORKBENCH_FREEZE_REPORT set
    the figures of each test are appended to that file as one JSON line."""
    report = os.environ.get("WORKBENCH_FREEZE_REPORT")
    if not report:
        yield _NoMonitor()
        return
    import json

    from benchmarks.freeze_monitor import FreezeMonitor

    monitor = FreezeMonitor()
    yield monitor
    monitor.stop()
    with open(report, "a") as fh:
        fh.write(json.dumps({"test": request.node.nodeid, **monitor.figures()}) + "\n")


@pytest.fixture
def no_work(monkeypatch):
    """Any fit, diagnosis, plot or vehicle simulation starting fails the test: a refusal of bad
    input or of an output path must come before the work."""
    import fits.diagnosis.ranking
    import fits.estimation.fit
    import fits.report.comparison
    import workbench.vehicle.simulator

    def started(*a, **k):
        raise AssertionError("the work started before the input was checked")
    monkeypatch.setattr(fits.estimation.fit, "fit", started)
    monkeypatch.setattr(fits.diagnosis.ranking.Diagnosis, "start", started)
    monkeypatch.setattr(fits.report.comparison, "save_comparison_plots", started)
    monkeypatch.setattr(workbench.vehicle.simulator, "simulate", started)
