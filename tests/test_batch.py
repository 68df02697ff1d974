"""`workbench batch`: a 2-worker LocalCluster fits four tiny simulated sessions and a broken
one; the rows, the broken session's one-line reason, and the resume after an interrupt (the
interrupt is raised by a hook after the first finished row, so it is deterministic). Then the
robust outlier rule and the results store on their own. No wall-clock figure is asserted."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from workbench.batch import columns as col
from workbench.batch import population as popmod
from workbench.batch.results import ResultsError, ResultsStore, load_results, parts_dir_of
from workbench.batch.settings import settings_hash
from workbench.batch.tasks import normalise_fit, run_task
from workbench.cli import main

pytestmark = pytest.mark.xdist_group("batch")

N_GOOD = 4


def tiny_archive(root: Path) -> Path:
    from drivers.simrig import simulate_session
    from sessions.store import write_session
    from workbench.protocol import Protocol, Step

    protocol = Protocol(steps=(Step(0.0, 2.0, 0.005, duration_s=1.5, settle_s=0.5),
                               Step(0.5, 2.0, 0.005, duration_s=1.5, settle_s=0.5)),
                        name="tiny", sample_rate_Hz=500.0, ramp_s=0.2)
    for k in range(N_GOOD):
        samples, meta = simulate_session(protocol, seed=k)
        meta["damper_id"] = f"D{k:03d}"
        write_session(root / "day1" / f"s{k}", samples, meta)
    broken = root / "day1" / "broken"
    broken.mkdir(parents=True)
    (broken / "metadata.json").write_text("{this is not json", encoding="utf-8")
    return root


@pytest.fixture(scope="module")
def cluster_and_archive(tmp_path_factory):
    pytest.importorskip("distributed")
    from distributed import Client

    from workbench.batch.runner import local_cluster
    from workbench.batch.tasks import warm_up

    with local_cluster(2) as cluster, Client(cluster) as client:
        # the workers load the fitting stack while this process simulates the sessions
        warming = client.map(warm_up, ["fit", "fit"], pure=False)
        archive = tiny_archive(tmp_path_factory.mktemp("archive"))
        client.gather(warming)
        yield cluster, client, archive


@pytest.mark.slow
def test_batch_rows_failure_and_resume_after_interrupt(cluster_and_archive, tmp_path, capsys):
    from workbench.batch.discover import find_sessions
    from workbench.batch.runner import run_batch

    cluster, client, archive = cluster_and_archive
    paths = find_sessions([archive])
    assert [p.name for p in paths] == ["broken", "s0", "s1", "s2", "s3"]
    out = tmp_path / "results.parquet"

    def interrupt_after_first(row):
        raise KeyboardInterrupt

    first = run_batch("fit", paths, {}, out, client=client, progress=False,
                      on_row=interrupt_after_first)
    # rows that finished together are stored together: at least the first, never all
    n_first = first.ok + first.failed
    assert first.interrupted and 1 <= n_first < 5 and first.remaining == 5 - n_first
    kept = pd.read_parquet(out)                 # consolidated on interrupt
    assert len(kept) == n_first
    assert not parts_dir_of(out).exists()
    done_first = set(kept["session_path"])

    seen = []
    second = run_batch("fit", paths, {}, out, client=client, progress=False, on_row=seen.append)
    assert not second.interrupted and second.skipped == n_first
    assert second.ok + second.failed == 5 - n_first
    ran = {r["session_path"] for r in seen}
    assert not ran & done_first and ran | done_first == {str(p) for p in paths}   # only the rest
    rows = load_results(out)
    assert len(rows) == 5 and rows["session_path"].is_unique            # nothing duplicated
    key = settings_hash("fit", normalise_fit({}))
    assert set(rows["settings_hash"]) == {key} and set(rows["task"]) == {"fit"}

    bad = rows[rows["status"] == "failed"]
    assert list(Path(p).name for p in bad["session_path"]) == ["broken"]
    reason = bad["reason"].iloc[0]
    assert "metadata.json" in reason and "\n" not in reason and len(reason) < 400

    good = rows[rows["status"] == "ok"].sort_values("damper_id")
    assert list(good["damper_id"]) == [f"D{k:03d}" for k in range(N_GOOD)]
    assert good["session_id"].str.len().gt(0).all()
    for c in ("c0_N_s_m@0A", "c0_N_s_m@0.5A", "alpha_N_m@0.5A", "beta_m^-n@0A", "x0_m@0.5A"):
        assert c in rows.columns and np.isfinite(good[c]).all() and (c == "x0_m@0.5A"
                                                                     or (good[c] > 0).all())
    assert (good["c0_N_s_m@0.5A"] > good["c0_N_s_m@0A"]).all()       # more current, more damping
    assert (good["validation_nrmse"] < 0.05).all() and (good["verdict"] == "ok").all()
    fit = json.loads(good["fit_json"].iloc[0])
    assert fit["mode"] == "per_level" and len(fit["levels"]) == 2

    third = run_batch("fit", paths, {}, out, client=client, progress=False)
    assert third.skipped == 5 and third.ok == third.failed == 0     # all done: nothing runs

    # the command line, on the same cluster through --scheduler: only the failed one reruns,
    # and its new row replaces the old one
    rc = main(["batch", "fit", str(archive), "--out", str(out), "--retry-failed",
               "--scheduler", cluster.scheduler_address, "--no-progress",
               "--report", str(tmp_path / "pop.html")])
    text = capsys.readouterr().out
    assert rc == 0 and "0 ok, 1 failed, 4 already done" in text
    again = load_results(out)
    assert len(again) == 5 and again["session_path"].is_unique
    assert (again.set_index("session_path").loc[list(bad["session_path"]), "finished_utc"]
            >= bad.set_index("session_path")["finished_utc"]).all()
    page = (tmp_path / "pop.html").read_text(encoding="utf-8")
    assert "<svg" in page and "D000" in page and "broken" in page


def test_characterise_absent_is_one_line(tmp_path, capsys, monkeypatch):
    import workbench.batch.tasks as tasks_module

    monkeypatch.setattr(tasks_module, "_characterise_function", lambda: None)   # an older library
    rc = main(["batch", "characterise", str(tmp_path), "--out", str(tmp_path / "r.parquet")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "not available in this version" in err[0]


def test_bad_input_refused_before_any_cluster(tmp_path, capsys):
    rc = main(["batch", "fit", str(tmp_path / "nowhere"), "--out", str(tmp_path / "r.parquet")])
    assert rc == 2 and "no such session or folder" in capsys.readouterr().err
    rc = main(["batch", "fit", str(tmp_path), "--out", str(tmp_path / "r.parquet"),
               "--workers", "2", "--scheduler", "tcp://127.0.0.1:1"])
    assert rc == 2 and "--workers" in capsys.readouterr().err


def test_task_row_never_raises(tmp_path):
    row = run_task("fit", tmp_path / "missing", normalise_fit({}))
    assert row["status"] == "failed" and "not a session" in row["reason"]
    row = run_task("fit", tmp_path, normalise_fit({}), expected_version="0.0.0-other")
    assert row["status"] == "failed" and "0.0.0-other" in row["reason"]


# ---- the robust outlier rule -------------------------------------------------------------------

def test_robust_rule_flags_the_far_value_only():
    x = np.array([10.0, 10.2, 9.9, 10.1, 9.8, 10.0, 14.0])
    z = popmod.robust_z(x)
    med = np.median(x)
    mad = np.median(np.abs(x - med))
    assert z[-1] == pytest.approx((14.0 - med) / (1.4826 * mad))
    assert list(popmod.outliers(x)) == [False] * 6 + [True]
    assert not popmod.outliers(x, k=100.0).any()


def test_robust_rule_edge_cases():
    # more than half equal: MAD is 0, the mean absolute deviation scales instead
    x = np.array([5.0, 5.0, 5.0, 5.0, 5.1, 9.0])
    assert list(popmod.outliers(x)) == [False] * 5 + [True]
    assert not popmod.outliers([2.0, 2.0, 2.0, 2.0]).any()            # no spread: nothing
    assert not popmod.outliers([1.0, 100.0]).any()                     # too few values
    z = popmod.robust_z([1.0, np.nan, 1.1, 0.9, 50.0])
    assert np.isnan(z[1]) and abs(z[-1]) > 3.5
    # beta and gamma are judged on log10
    assert popmod.judged_scale("beta") == "log10" and popmod.judged_scale("c0") == "linear"


def _row(k: int, c0: float, status="ok", hash_="h1", path=None) -> dict:
    return {"session_id": f"id{k}", "damper_id": f"D{k}", "session_path": path or f"/a/s{k}",
            "task": "fit", "settings_hash": hash_, "software_version": "1", "status": status,
            "reason": "" if status == "ok" else "broken", "verdict": "ok",
            col.param_column("c0", 0.5): c0, col.param_column("c0", 0.0): 0.5 * c0,
            col.param_column("n", 0.5): 2.0}


def test_population_per_current_and_dampers():
    rows = [_row(k, 2000.0 + 10 * k) for k in range(6)] + [_row(6, 5000.0),
                                                            _row(7, np.nan, status="failed")]
    pop = popmod.population(pd.DataFrame(rows))
    assert pop.currents == [0.0, 0.5] and pop.parameters[0] == "c0"
    assert not pop.varies("n")
    flagged = pop.values[pop.values["outlier"]]
    assert set(flagged["damper_id"]) == {"D6"} and len(flagged) == 2      # at both currents
    assert pop.dampers.iloc[0]["damper_id"] == "D6" and pop.dampers.iloc[0]["outliers"] == 2
    assert pop.dampers.iloc[-1]["status"] == "failed"
    only_n = popmod.population(pd.DataFrame(rows), judged=["n"])
    assert not only_n.values["outlier"].any()                          # c0 not judged
    html = popmod.report_html(pop)
    assert "D6" in html and "href='#s0'" in html.replace('"', "'") and "broken" in html


# ---- the results store -------------------------------------------------------------------------

def test_store_rows_survive_without_consolidation_and_newest_wins(tmp_path):
    out = tmp_path / "r.parquet"
    with ResultsStore(out) as store:
        store.append(_row(0, 1.0, status="failed"))
        store.append(_row(1, 2.0))
        # killed here: no RESULTS.parquet yet, the parts hold every finished row
        assert not out.exists() and len(load_results(out)) == 2
        assert store.done_keys() == {("/a/s0", "h1"), ("/a/s1", "h1")}
        assert store.done_keys(retry_failed=True) == {("/a/s1", "h1")}
        store.append_rows([_row(0, 1.5), _row(3, 2.5)])  # the rerun of s0 replaces its row
        df = store.consolidate()
    assert out.exists() and not parts_dir_of(out).exists()
    assert len(df) == 3 and df.set_index("damper_id").loc["D0", "status"] == "ok"
    assert df[col.param_column("c0", 0.5)].dtype.kind == "f"
    with ResultsStore(out) as store:                  # appending after a consolidation
        store.append(_row(2, 3.0, hash_="h2"))
        assert len(store.rows()) == 4
        store.consolidate()
    assert len(pd.read_parquet(out)) == 4


def test_store_lock_and_foreign_files(tmp_path):
    out = tmp_path / "r.parquet"
    with ResultsStore(out):
        with pytest.raises(ResultsError, match="another batch"):
            ResultsStore(out).acquire()
    (tmp_path / "r.parquet.lock").write_text(json.dumps({"pid": 2 ** 22 + 12345,
                                                         "host": __import__("socket").gethostname()}))
    with ResultsStore(out):                            # a dead batch's lock is taken over
        pass
    other = tmp_path / "other.parquet"
    pd.DataFrame({"a": [1]}).to_parquet(other)
    with pytest.raises(ResultsError, match="session_path"):
        load_results(other)
    (tmp_path / "junk.parquet").write_text("junk")
    with pytest.raises(ResultsError, match="not a readable Parquet"):
        load_results(tmp_path / "junk.parquet")


def test_diagnose_task_names_the_hidden_effect_on_one_thread(tmp_path):
    from fits.model.damper import DamperModel
    from fits.spencer.parameters import sim_rig_damper
    from sessions.store import write_session
    from workbench.batch.tasks import diagnose_columns, normalise_diagnose
    t = np.arange(8000) / 1000.0
    # two frequencies: at one alone an inertia is a negative stiffness the base absorbs
    w = 2 * np.pi * np.where(t < 4.0, 1.0, 4.0)
    phase = np.cumsum(w) / 1000.0
    x, v = 0.01 * np.sin(phase), 0.01 * w * np.cos(phase)
    cur = np.where((t // 2.0) % 2 == 1, 1.0, 0.0)
    out, _ = DamperModel(sim_rig_damper(), {"fluid_inertia": {"mass_kg": 25.0}}).simulate(
        t, x, v, cur)
    s = pd.DataFrame({"time_s": t, "displacement_m": x, "velocity_m_s": v, "current_A": cur,
                      "segment": (t // 2.0).astype(np.int32),
                      "force_N": out.force_N + np.random.default_rng(0).normal(0, 1.0, len(t))})
    write_session(tmp_path / "s", s, {"source": "test"})
    row = diagnose_columns(tmp_path / "s", normalise_diagnose(
        {"effects": ["fluid_inertia", "gas_spring"]}))
    assert row["verdict"] == "fluid_inertia" and row["finding"] == "fluid_inertia"
    assert row["gain.fluid_inertia"] > 0.05
