"""`workbench fit | evaluate | plot` on small simulated sessions."""
from __future__ import annotations

import json

import pytest
from test_fit_sim import sine_session  # tests/ is on sys.path (rootdir conftest, no package)

from sessions.store import write_session
from workbench.cli import main

pytestmark = pytest.mark.xdist_group("fitting")


@pytest.fixture(scope="module")
def sessions(tmp_path_factory):
    root = tmp_path_factory.mktemp("fitcli")
    a = write_session(root / "a", sine_session(currents=(0.0, 1.0), freqs=(2.0,), dur=2.5,
                                               seed=11), {"source": "test"})
    b = write_session(root / "b", sine_session(currents=(0.0, 1.0), freqs=(2.0,), dur=2.5,
                                               seed=12), {"source": "test"})
    return root, a, b


def test_fit_json_evaluate_plot(sessions, capsys):
    root, a, b = sessions
    out = root / "fit.json"
    assert main(["fit", str(a.path), "--per-level", "--out", str(out), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert {"rmse_N", "nrmse", "validation", "levels"} <= set(report)
    assert {"rmse_N", "nrmse"} <= set(report["validation"])
    assert len(report["levels"]) == 2
    for lv in report["levels"]:
        assert {"current_A", "params", "rmse_N", "nrmse"} <= set(lv)
        assert lv["nrmse"] < 0.03
    assert json.loads(out.read_text())["session_id"] == a.session_id
    # the honest test: the saved fit on another session, no refitting
    assert main(["evaluate", str(b.path), "--fit", str(out), "--json"]) == 0
    ev = json.loads(capsys.readouterr().out)
    assert ev["nrmse"] < 0.03 and len(ev["levels"]) == 2
    assert main(["plot", str(b.path), "--fit", str(out), "--out", str(root / "png"),
                 "--level", "1.0"]) == 0
    pngs = sorted((root / "png").glob("*.png"))
    assert [p.name for p in pngs] == ["force_vs_displacement_1A.png", "force_vs_time_1A.png",
                                      "force_vs_velocity_1A.png"]
    assert all(p.read_bytes()[:4] == b"\x89PNG" for p in pngs)


def test_user_errors_exit_2(sessions, tmp_path, capsys):
    root, a, _ = sessions
    assert main(["fit", str(tmp_path / "missing")]) == 2
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    assert main(["evaluate", str(a.path), "--fit", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "bad.json" in err and "Traceback" not in err
