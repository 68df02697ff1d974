"""Diagnosis building blocks: residual views, sparse hint, hold-out split, verdict rule, the
refit, the Diagnosis history and the CLI. The simulated-rig verdict sweep is in
tests/test_diagnosis_sim.py."""
from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from fits.diagnosis import ranking as D
from fits.diagnosis.residuals import residual_views
from fits.diagnosis.sparse_hint import sparse_hint
from fits.model.damper import DamperModel
from fits.spencer.parameters import sim_rig_damper

pytestmark = pytest.mark.xdist_group("diagnosis")


def session_table(effects=None, seconds=2.0, freqs=(1.0, 3.0), currents=(0.0, 1.0), noise=1.0,
                  seed=0):
    """A small session from the model itself (continuous record, one segment per step)."""
    rng = np.random.default_rng(seed)
    fs, parts, t0, seg = 1000.0, [], 0.0, 0
    phase = 0.0
    for c in currents:
        for f in freqs:
            t = t0 + np.arange(int(seconds * fs)) / fs
            w = 2 * np.pi * f
            ph = phase + w * (t - t0)
            parts.append(pd.DataFrame({"time_s": t, "displacement_m": 0.01 * np.sin(ph),
                                       "velocity_m_s": 0.01 * w * np.cos(ph),
                                       "current_A": np.full(t.shape, c),
                                       "segment": np.full(t.shape, seg, dtype=np.int32)}))
            phase = ph[-1] + w / fs
            t0 = t[-1] + 1 / fs
            seg += 1
    s = pd.concat(parts, ignore_index=True)
    out, _ = DamperModel(sim_rig_damper(), effects or {}).simulate(
        s.time_s.to_numpy(), s.displacement_m.to_numpy(), s.velocity_m_s.to_numpy(),
        s.current_A.to_numpy())
    s["force_N"] = out.force_N + noise * rng.standard_normal(len(s))
    return s


def test_separate_files_keep_their_own_holdout_and_split_files_one_block():
    s = session_table(seconds=1.0, freqs=(1.0, 2.0, 3.0), currents=(0.0, 0.5))   # 6 × 1 s
    seg = s["segment"].to_numpy()
    separate = {"source": "import", "segments": [
        {"segment": k, "source_path": f"/lab/file{k}.csv"} for k in range(6)]}
    d = D.DiagnosisData.from_samples(s, metadata=separate)
    assert len(d.blocks) == 6                        # each file starts at rest
    assert all(d.valid[seg == k].any() for k in range(6))   # no file held out whole
    one_file = {"source": "import", "segments": [
        {"segment": k, "source_path": "/lab/protocol.csv"} for k in range(6)]}
    d = D.DiagnosisData.from_samples(s, metadata=one_file)
    assert len(d.blocks) == 1                        # the state carries across the steps
    assert sorted({int(k) for k in seg[d.valid]}) == [3]   # short steps: a whole one held out


def test_the_blocks_share_one_budget_of_kept_spencer_runs():
    """Each block's memo of Spencer runs (fits.model.reuse) gets its length's share of the
    bytes: a session of many files keeps no more than one of a single block."""
    from fits.model.reuse import MAX_BYTES
    s = session_table(seconds=1.0, freqs=(1.0, 2.0, 3.0), currents=(0.0, 0.5))
    d = D.DiagnosisData.from_samples(s, metadata={"source": "import", "segments": [
        {"segment": k, "source_path": f"/lab/file{k}.csv"} for k in range(6)]})
    shares = [d.spencer_runs(b).max_bytes for b in range(len(d.blocks))]
    assert len(shares) == 6 and MAX_BYTES * 0.99 < sum(shares) <= MAX_BYTES
    assert d.spencer_runs(2) is d.spencer_runs(2)
    model = D.initial_model(d)
    first = D.simulate_force(model, d)
    np.testing.assert_array_equal(D.simulate_force(model, d), first)
    assert [d.spencer_runs(b).hits for b in range(6)] == [1] * 6


def test_the_fit_and_the_diagnosis_hold_out_the_same_samples():
    from fits.estimation.fit import fit
    s = session_table(seconds=3.0, freqs=(1.0, 2.0), currents=(0.0, 1.0))   # 4 × 3 s, one block
    diagnosed = D.DiagnosisData.from_samples(s)
    fitted = fit(s, mode="global", quick=True, parallel=False)
    assert diagnosed.valid.any()
    np.testing.assert_array_equal(fitted.validation_mask, diagnosed.valid)
    np.testing.assert_array_equal(fitted.train_mask, diagnosed.train)


def test_a_lone_sample_between_two_breaks_is_never_scored():
    s = session_table(seconds=2.0, freqs=(1.0,), currents=(0.0, 1.0))
    lone = 1500
    t = s["time_s"].to_numpy().copy()
    t[lone:] += 1.0                      # a gap before the lone sample and one after it
    t[lone + 1:] += 1.0
    s["time_s"] = t
    d = D.DiagnosisData.from_samples(s)
    assert all(not (lo <= lone < hi) for lo, hi in d.blocks)
    assert not d.scored[lone] and not d.train[lone] and not d.valid[lone]
    assert np.isfinite(d.acceleration_m_s2).all()


def test_field_lag_is_named_when_eta_is_far_slower_than_the_coil_should_be():
    from dataclasses import replace
    data = D.DiagnosisData.from_samples(session_table())        # current steps inside the block
    slow = DamperModel(replace(sim_rig_damper(), eta=30.0))
    lag = D.field_lag_of(slow, data)
    assert lag.tau_s == pytest.approx(1 / 30.0) and lag.excessive
    assert "33.3 ms" in lag.sentence() and "6.3×" in lag.sentence()
    assert "current lag" in lag.sentence()
    ok = D.field_lag_of(DamperModel(replace(sim_rig_damper(), eta=190.0)), data)
    assert not ok.excessive and "current lag" not in ok.sentence()
    # the session may say what its coil should give
    given = D.field_lag_of(slow, data, {"coil_time_constant_s": 0.03})
    assert not given.excessive and "metadata" in given.sentence()
    assert D.field_lag_of(DamperModel(replace(sim_rig_damper(), eta=float("inf"))), data) is None
    # no current step inside a block: nothing to say about the lag
    one_level = D.DiagnosisData.from_samples(session_table(currents=(1.0,)))
    assert D.field_lag_of(slow, one_level) is None
    score = D.Score("x", 1, 1, 1, 1, 1, 1)
    assert D.Ranking(score, score, [], None, 0.0, lag).finding == "current_lag"
    assert D.Ranking(score, score, [], None, 0.0, ok).finding is None
    assert D.Ranking(score, score, [], "free_play", 0.0, lag).finding == "free_play"


def test_step_transients_inside_a_recording_are_scored_and_the_start_up_is_not():
    s = session_table(seconds=2.0, freqs=(2.0,), currents=(0.0, 1.0))   # one file, one step
    step = float(s.time_s[s.segment == 1].iloc[0])
    meta = {"source": "import", "segments": [
        {"segment": 0, "file": "a.csv", "transients": [
            {"kind": "run_in", "start_s": 0.0, "stop_s": 0.5}]},
        {"segment": 1, "file": "a.csv", "transients": [
            {"kind": "current_step", "start_s": step, "stop_s": step + 0.05},
            {"kind": "run_in", "start_s": step, "stop_s": step + 0.2},
            {"kind": "stop", "start_s": step + 1.8, "stop_s": step + 2.0}]}]}
    t = s.time_s.to_numpy()
    after_step = (t >= step) & (t < step + 0.2)
    start_up = (t >= 0.3) & (t < 0.5)
    stop = t >= step + 1.8
    data = D.DiagnosisData.from_samples(s, metadata=meta)
    assert data.scored[after_step].all()            # the model carries its state across
    assert not data.scored[start_up].any() and not data.scored[stop].any()
    # a per-level base (no field lag) leaves them out, as the fits do
    plain = D.DiagnosisData.from_samples(s, metadata=meta, score_steps=False)
    assert not plain.scored[after_step].any()


def test_verdict_rule_needs_both_bic_and_validation():
    assert D.is_significant(-50.0, 0.2)
    assert not D.is_significant(-50.0, 0.01)         # better BIC, no better on held-out data
    assert not D.is_significant(-5.0, 0.2)
    assert "ΔBIC" in D.verdict_rule()


def test_refit_recovers_an_effect_from_the_true_spencer():
    s = session_table({"fluid_inertia": {"mass_kg": 20.0}}, noise=0.5)
    data = D.DiagnosisData.from_samples(s)
    res = D.refit(data, DamperModel(sim_rig_damper()), effects_to_fit=["fluid_inertia"],
                  max_iter=15)
    assert res.model.effects["fluid_inertia"]["mass_kg"] == pytest.approx(20.0, rel=0.05)
    assert np.sqrt(res.rss_train / data.n_train) < 0.7


def test_refit_fits_the_springs_offset_so_a_small_k1_can_still_move():
    # with x0 fitted, a start at k1 = −10 N/m needs x0 = −7 m for the truth's offset, and
    # moving k1 moves the offset by k1·x0: the refit stayed at k1 = −9.9 N/m, 1.26x the
    # truth's cost. With the offset −k1·x0 fitted instead (as the engine does) k1 is free.
    from fits.diagnosis.refit import OFFSET, knee_values, refit, spring_from_offset
    data = D.DiagnosisData.from_samples(session_table(seconds=1.0, freqs=(2.0,),
                                                      currents=(0.0, 1.0)))
    truth = DamperModel(sim_rig_damper())
    true_rss = float(((D.simulate_force(truth, data) - data.force_N)[data.train] ** 2).sum())
    start = truth.with_values({"k1": -10.0, "x0": -500.0 * 0.143 / 10.0})   # the same offset
    res = refit(data, start, max_iter=5)
    assert res.rss_train < 1.02 * true_rss
    assert res.model.spencer_values()["k1"] > 250.0
    # the coordinates and back; at k1 = 0 it keeps 1e-9 N/m, where only k1·x0 matters
    assert knee_values(truth)[OFFSET] == pytest.approx(-500.0 * 0.143)
    assert spring_from_offset({OFFSET: -71.5, "k1": 500.0})["x0"] == pytest.approx(0.143)
    flat = spring_from_offset({OFFSET: -71.5, "k1": 0.0})
    assert flat["k1"] == 1e-9 and flat["k1"] * flat["x0"] == pytest.approx(71.5)


def test_centred_loop_shape_keeps_where_z_saturates():
    from fits.spencer.parameters import CurrentTable, SpencerLevel
    bent = DamperModel(sim_rig_damper()).with_values({"beta": 1e3, "gamma": 9e6,
                                                      "free_play__gap_m": 3e-4})
    centred = D.with_centred_loop_shape(bent).flat_values()
    assert centred["beta"] == centred["gamma"] == pytest.approx(0.5 * (1e3 + 9e6))
    assert centred["free_play__gap_m"] == 3e-4 and centred["c0a"] == bent.flat_values()["c0a"]
    level = dict(alpha=1e4, c0=2e3, c1=3e4, k0=5e3, k1=500.0, x0=0.1, A=1.0, n=2.0)
    table = DamperModel(CurrentTable.from_levels({
        0.0: SpencerLevel(beta=1.0, gamma=3.0, **level),
        1.0: SpencerLevel(beta=8.0, gamma=2.0, **level)}))
    v = D.with_centred_loop_shape(table).flat_values()
    assert (v["beta_L0"], v["gamma_L0"], v["beta_L1"], v["gamma_L1"]) == (2.0, 2.0, 5.0, 5.0)
    # a ratio at an end of its range (here 1e-4; one level of a table is enough) is one a
    # base bent: add() then tries the centred start for any effect
    assert D.loop_shape_at_an_end(bent) and not D.loop_shape_at_an_end(D.with_centred_loop_shape(bent))
    assert not D.loop_shape_at_an_end(table)
    ends = DamperModel(CurrentTable.from_levels({
        0.0: SpencerLevel(beta=1.0, gamma=3.0, **level),
        1.0: SpencerLevel(beta=99.0, gamma=1.0, **level)}))
    assert D.loop_shape_at_an_end(ends)


def test_add_tries_the_centred_start_for_any_effect_when_the_loop_shape_sits_at_an_end():
    s = session_table({"coulomb_friction": {"force_N": 60.0}}, seconds=1.0, freqs=(2.0,),
                      currents=(0.0, 1.0))
    for beta, centred in ((1e3, True), (None, False)):
        model = DamperModel(sim_rig_damper())
        if beta is not None:
            model = model.with_values({"beta": beta, "gamma": 2 * 3.63e6 - beta})
        diag = D.Diagnosis.start(s, base_model=model, base_iter=0)
        heard = []
        diag.add("coulomb_friction", max_iter=3, progress=lambda f, m, heard=heard: heard.append(m))
        assert any("loop shape centred" in m for m in heard) == centred, beta


def test_residual_views_point_at_the_signature():
    s = session_table(noise=0.0)
    data = D.DiagnosisData.from_samples(s)
    model_force = D.simulate_force(DamperModel(sim_rig_damper()), data)
    for name, extra in (("fluid_inertia", {"mass_kg": 20.0}),
                        ("channel_skew", {"delay_s": 0.001}),
                        ("coulomb_friction", {"force_N": 30.0}),
                        ("asymmetric_damping", {"asymmetry": 0.05})):
        measured = D.simulate_force(DamperModel(sim_rig_damper(), {name: extra}), data)
        views = residual_views(data.time_s, data.displacement_m, data.velocity_m_s,
                               data.acceleration_m_s2, data.current_A, measured, model_force,
                               mask=data.scored)
        best = max(views.correlations, key=lambda k: views.correlations[k])
        assert best == name, (name, views.correlations)
    assert len(views.xv_maps) == 2 and views.xv_maps[0].mean.shape == (16, 16)
    assert views.cycles.time_s.size > 10 and views.spectrum_psd.size > 10
    assert "Residual RMS" in views.where["summary"]


def test_cycle_trend_sees_a_drift():
    s = session_table({"thermal_fade": {"fade_per_kJ": 0.05}}, seconds=6.0, freqs=(4.0,),
                      currents=(1.0,), noise=0.0)
    data = D.DiagnosisData.from_samples(s)
    base = D.simulate_force(DamperModel(sim_rig_damper()), data)
    views = residual_views(data.time_s, data.displacement_m, data.velocity_m_s,
                           data.acceleration_m_s2, data.current_A, data.force_N, base)
    amp = views.cycles.force_amplitude_N / views.cycles.model_amplitude_N
    assert amp[-1] < amp[1] - 0.01


def test_sparse_hint_finds_a_quadratic_damping_term():
    rng = np.random.default_rng(3)
    t = np.arange(20000) / 1000.0
    x = 0.01 * np.sin(2 * np.pi * t)
    v = 0.01 * 2 * np.pi * np.cos(2 * np.pi * t)
    a = -0.01 * (2 * np.pi) ** 2 * np.sin(2 * np.pi * t)
    r = 3000.0 * np.abs(v) * v + rng.normal(0, 1.0, t.size)
    hint = sparse_hint(r, x, v, a)
    assert hint.terms[0].name == "|v|·v"
    assert hint.terms[0].coefficient == pytest.approx(3000.0, rel=0.05)
    assert hint.explained > 0.9 and "|v|·v" in hint.text
    noise = sparse_hint(rng.normal(0, 1, t.size), x, v, a)
    assert noise.explained < 0.05


def test_diagnosis_history_and_add(tmp_path):
    s = session_table({"coulomb_friction": {"force_N": 60.0}}, noise=1.0)
    diag = D.Diagnosis.start(s, base_model=DamperModel(sim_rig_damper()), base_iter=10)
    ranking = diag.rank(effects=["coulomb_friction", "fluid_inertia"], polish_top=1)
    assert ranking.candidates[0].effect == "coulomb_friction"
    assert ranking.verdict == "coulomb_friction"
    entry = diag.add("coulomb_friction", fresh=False, max_iter=15)
    assert [h.label for h in diag.history] == ["base", "+coulomb_friction"]
    assert entry.validation_rmse_N < 0.5 * diag.history[0].validation_rmse_N
    assert diag.model.effects["coulomb_friction"]["force_N"] == pytest.approx(60.0, rel=0.1)
    d = diag.to_dict(ranking)
    assert {"base", "candidates", "verdict", "history"} <= set(d)
    from fits.report.diagnosis import write_report
    page = write_report(tmp_path / "rep", diag.views(), d, hint_text=diag.hint().text)
    assert page.exists() and (tmp_path / "rep" / "history.png").stat().st_size > 1000
    assert (tmp_path / "rep" / "residual_xv_maps.png").exists()


def test_add_reports_each_start_and_stops_when_asked():
    s = session_table({"free_play": {"gap_m": 3e-4}}, seconds=1.5, freqs=(2.0,),
                      currents=(0.0, 1.0))
    diag = D.Diagnosis.start(s, base_model=DamperModel(sim_rig_damper()), base_iter=3)
    heard = []
    diag.add("free_play", max_iter=3, progress=lambda f, m: heard.append((f, m)))
    fractions = [f for f, _ in heard]
    assert fractions == sorted(fractions) and fractions[0] == 0.0 and fractions[-1] == 1.0
    for start in ("from the ranking's candidate", "from the loops' rough model",
                  "loop shape centred"):
        assert any(m.startswith(f"free_play: {start}") for _, m in heard), start
    # the engine's multi-start fit is no start for a gap (effects.FreePlay.engine_start); an
    # effect whose fresh starts include it reports it
    assert not any("multi-start" in m for _, m in heard)
    other = D.Diagnosis.start(s, base_model=DamperModel(sim_rig_damper()), base_iter=3)
    told = []
    other.add("coulomb_friction", fresh=True, max_iter=3, progress=lambda f, m: told.append(m))
    assert any(m.startswith("coulomb_friction: multi-start fit") for m in told)
    assert any(m.startswith("coulomb_friction: from the multi-start fit") for m in told)
    # within each refit, every LM iteration moves the bar (a long refit is not a frozen bar)
    assert any("from the ranking's candidate, iteration 1" in m for _, m in heard)
    assert any("loop shape centred, iteration" in m for _, m in heard)
    # ... nor a long Jacobian: each simulation names itself
    assert any("loop shape centred, iteration 1, simulation" in m for _, m in heard)
    # the last refit frees the load cell's zero; the ranking's candidates never do
    assert any("free_play: the best start, with sensor_zero_N freed" in m for _, m in heard)
    from fits.diagnosis.refit import effect_free_params
    names = lambda **kw: [p.name for p in effect_free_params("free_play", **kw)]
    assert names() == ["free_play__gap_m", "free_play__contact_compliance_m_N"]
    assert names(polish=True)[-1] == "free_play__sensor_zero_N"
    # stopped at once: no start is refitted, the engine's multi-start is not run
    stopped = D.Diagnosis.start(s, base_model=DamperModel(sim_rig_damper()), base_iter=3)
    heard.clear()
    stopped.add("free_play", max_iter=3, should_stop=lambda: True,
                progress=lambda f, m: heard.append((f, m)))
    assert not any("from the multi-start fit" in m for _, m in heard)
    assert not any("freed" in m for _, m in heard)
    assert [h.label for h in stopped.history] == ["base", "+free_play"]


def test_base_fit_reports_progress():
    s = session_table(seconds=1.5, freqs=(2.0,), currents=(0.0, 1.0))
    heard = []
    D.Diagnosis.start(s, base_iter=5, progress=lambda f, m: heard.append((f, m)))
    fractions = [f for f, _ in heard]
    assert len(heard) >= 4 and fractions == sorted(fractions) and fractions[-1] == 1.0
    assert any("multi-start" in m for _, m in heard) and any("refit" in m for _, m in heard)
    # the blocks' initial states and each simulation of the refit move the bar too
    assert any("initial state" in m for _, m in heard)
    assert any("simulation" in m for _, m in heard)


def test_cli_diagnose_json_and_report(tmp_path, capsys):
    from sessions.store import write_session
    from workbench.cli import main
    s = session_table({"fluid_inertia": {"mass_kg": 25.0}}, seconds=1.0, noise=1.0)
    write_session(tmp_path / "sess", s, {"source": "test"})
    fit = tmp_path / "fit.json"
    sp = sim_rig_damper().to_dict()
    fit.write_text(json.dumps({"format": _fit_format(), "mode": "global",
                               "global": {k: v for k, v in sp.items()}}))
    rc = main(["diagnose", str(tmp_path / "sess"), "--fit", str(fit), "--json",
               "--effects", "fluid_inertia", "gas_spring", "--add", "fluid_inertia",
               "--report", str(tmp_path / "rep"), "--out", str(tmp_path / "diagnosed.json")])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    # the diagnosed model is a fit file the simulator and evaluate load, effect included
    from fits.estimation.fitfile import load_damper
    spencer, effects = load_damper(tmp_path / "diagnosed.json")
    assert effects["fluid_inertia"]["mass_kg"] == pytest.approx(25.0, rel=0.1)
    assert out["fit_file"] == str(tmp_path / "diagnosed.json")
    assert set(out["base"]) >= {"rmse_N", "validation_rmse_N"}
    assert [c["effect"] for c in out["candidates"]][0] == "fluid_inertia"
    assert {"effect", "validation_rmse_N", "delta_bic", "significant"} <= set(out["candidates"][0])
    assert out["verdict"] == "fluid_inertia"
    assert [h["label"] for h in out["history"]] == ["base", "+fluid_inertia"]
    assert (tmp_path / "rep" / "index.html").exists()


def test_cli_bad_input_is_one_sentence(tmp_path, capsys):
    from workbench.cli import main
    assert main(["diagnose", str(tmp_path / "nope")]) == 2
    assert main(["diagnose", str(tmp_path), "--add", "warp_drive"]) == 2
    err = capsys.readouterr().err
    assert "warp_drive" in err and "Traceback" not in err


def _fit_format() -> str:
    from fits.estimation.fitfile import FORMAT
    return FORMAT


def test_a_per_level_models_field_lag_survives_its_fit_file(tmp_path):
    """The diagnosis fits η on a per-level table too; the fit file must carry it to the next
    diagnosis (`--fit`), to evaluate and to the vehicle, instead of dropping it."""
    from fits.diagnosis.diagnosed_fit import fit_result_of
    from fits.estimation.fit import FitResult
    from fits.estimation.fitfile import read_dict
    from fits.model.damper import DamperModel
    from fits.spencer.parameters import CurrentTable
    s = session_table(seconds=1.0, freqs=(2.0,), currents=(0.0, 1.0))
    sp = sim_rig_damper()
    table = CurrentTable.from_levels({0.0: sp.at(0.0), 1.0: sp.at(1.0)})
    diag = D.Diagnosis(D.DiagnosisData.from_samples(s),
                       D.refit(D.DiagnosisData.from_samples(s), DamperModel(table, eta=150.0),
                               fit_spencer=False, max_iter=0))
    path = tmp_path / "diagnosed.json"
    fit_result_of(diag).to_json(path)
    assert read_dict(path)["eta_1_s"] == pytest.approx(150.0)
    assert FitResult.from_json(path).damper_model().eta == pytest.approx(150.0)


def test_a_per_level_fits_prediction_carries_its_field_lag(tmp_path):
    """`FitResult.predict` (evaluate, plot, the Fit tab) runs a per-level table with the field
    lag its fit file carries: a slow field behind the 0 → 1 A step inside the record."""
    from fits.estimation import metrics
    from fits.estimation.fit import FitResult, LevelFit, predict_force
    from fits.model.damper import DamperModel
    from fits.spencer.parameters import CurrentTable
    s = session_table(seconds=1.0, freqs=(2.0,), currents=(0.0, 1.0))
    sp = sim_rig_damper()
    table = CurrentTable.from_levels({0.0: sp.at(0.0), 1.0: sp.at(1.0)})
    lagged = DamperModel(table, eta=20.0)
    s["force_N"] = lagged.simulate(s.time_s.to_numpy(), s.displacement_m.to_numpy(),
                                   s.velocity_m_s.to_numpy(), s.current_A.to_numpy())[0].force_N
    path = tmp_path / "table.json"
    FitResult("per_level", [LevelFit(c, table.at(c).to_dict()) for c in table.levels],
              eta_1_s=20.0).to_json(path)
    with_lag = metrics.rmse(s.force_N, FitResult.from_json(path).predict(s))
    without = metrics.rmse(s.force_N, predict_force(table, {}, s))
    assert with_lag < 0.2 * without


def test_two_significant_candidates_are_both_refitted_from_the_cold_start():
    """The cold check: when two effects are significant, both are refitted from the cold start
    before the verdict, and a cold refit that fits better replaces the warm one (a worse one
    does not)."""
    from benchmarks.diagnosis import MAGNITUDES, standard
    from drivers.simrig import simulate_session
    both = {k: dict(MAGNITUDES[k]) for k in ("channel_skew", "coulomb_friction")}
    samples, meta = simulate_session(standard(True), effects=both, seed=0)
    data = D.DiagnosisData.from_samples(samples, metadata={k: v for k, v in meta.items()
                                                           if k != "simulation"})
    # a rough base, a few iterations: the warm refits stop short, the cold ones go on
    base = D.refit(data, D.with_field_lag(D.initial_model(data), data), max_iter=1)
    kw = dict(effects=["channel_skew", "coulomb_friction"], candidate_iter=4, polish_iter=2)
    warm = {c.effect: c for c in D.rank_effects(data, base, **kw).candidates}
    assert all(c.significant and not c.cold_checked for c in warm.values())

    calls = []

    def cold(name):                      # the base's own numbers, the effect at its default
        calls.append(name)
        return D.with_field_lag(base.model.with_values({}), data)
    checked = {c.effect: c for c in D.rank_effects(data, base, cold_start=cold, **kw).candidates}
    assert sorted(calls) == ["channel_skew", "coulomb_friction"]
    assert all(c.cold_checked for c in checked.values())
    skew = checked["channel_skew"].score.validation_rmse_N
    assert skew < 0.95 * warm["channel_skew"].score.validation_rmse_N

    def hopeless(name):                  # a start far off: the warm refits stand
        return base.model.with_values({"k1": 1e7})
    kept = {c.effect: c for c in D.rank_effects(data, base, cold_start=hopeless, **kw).candidates}
    for name, c in kept.items():
        assert c.cold_checked
        assert c.score.validation_rmse_N == pytest.approx(warm[name].score.validation_rmse_N)

    # the cold refits race the warm ones' costs (fits.diagnosis.race, no margin) and stop
    # when their entrant says so
    posted = []

    class Judge(D.Race):
        def post(self, cost):
            posted.append((self.close, cost))
            super().post(cost)

        def entrant(self, max_iter):
            e = super().entrant(max_iter)
            e.should_stop = lambda: e._costs != {}      # stopped after its first iterate
            return e
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(D, "Race", Judge)
        heard = []
        D.rank_effects(data, base, cold_start=cold, progress=lambda f, m: heard.append(m), **kw)
    assert {close for close, _ in posted} == {0.0}
    assert sorted(cost for _, cost in posted) == pytest.approx(
        sorted(c.score.rmse_N ** 2 * data.n_train for c in warm.values()))
    assert sum("from a cold start" in m for m in heard) <= 4      # 53 when not stopped


def test_a_candidate_that_leaves_only_noise_settles_the_ranking():
    """When the best significant candidate's held-out error is within NOISE_EXPLAINED of the
    load cell's white noise, no fresh start or cold check runs (no rival can do better); below
    the rule, the two best are refitted from the cold start, and the first of those refits to
    reach the noise stops both."""
    from benchmarks.diagnosis import MAGNITUDES, standard
    from drivers.simrig import simulate_session
    both = {k: dict(MAGNITUDES[k]) for k in ("channel_skew", "coulomb_friction")}
    samples, meta = simulate_session(standard(True), effects=both, seed=0)
    data = D.DiagnosisData.from_samples(samples, metadata={k: v for k, v in meta.items()
                                                           if k != "simulation"})
    noise = data.force_noise_N
    assert 1.5 < noise < 3.0                       # the simulated load cell's 2 N or so
    base = D.refit(data, D.with_field_lag(D.initial_model(data), data), max_iter=1)
    kw = dict(effects=["channel_skew", "coulomb_friction"], candidate_iter=4, polish_iter=2)

    def ranked(rule, monkeypatch):
        monkeypatch.setattr(D, "NOISE_EXPLAINED", rule)
        calls, ticks = [], []

        def cold(name):
            calls.append(name)
            return D.with_field_lag(base.model.with_values({}), data)
        r = D.rank_effects(data, base, cold_start=cold, fresh_start=lambda *a: calls.append(a),
                           progress=lambda f, m: ticks.append(m), **kw)
        return r, calls, sum("from a cold start" in m for m in ticks)

    with pytest.MonkeyPatch.context() as mp:
        full, calls, full_ticks = ranked(0.0, mp)          # nothing is ever noise
        assert sorted(calls) == ["channel_skew", "coulomb_friction"] and full_ticks > 10
        best = full.candidates[0].score.validation_rmse_N
        # a rule far above the candidates: they all leave "only noise", nothing more runs
        settled, calls, _ = ranked(1e9, mp)
        assert calls == [] and settled.verdict is not None
        # the rule between the warm and the cold candidates: the cold check runs and stops
        # when the first cold refit reaches it
        warm = min(c.score.validation_rmse_N for c in settled.candidates)
        assert best < 0.9 * warm
        stopped, calls, ticks = ranked(0.97 * warm / noise, mp)
        assert sorted(calls) == ["channel_skew", "coulomb_friction"]
        assert ticks < full_ticks
        assert stopped.candidates[0].score.validation_rmse_N < 0.97 * warm
        # add() skips its cold start for a candidate that leaves only noise
        for rule, cold_start in ((1e9, False), (0.0, True)):
            mp.setattr(D, "NOISE_EXPLAINED", rule)
            diag = D.Diagnosis(data, base)
            diag.last_ranking = settled
            heard = []
            diag.add("coulomb_friction", max_iter=2, progress=lambda f, m, heard=heard: heard.append(m))
            assert any("rough model" in m for m in heard) == cold_start


def test_a_current_lag_is_not_ranked_where_no_current_step_is_scored():
    kw = dict(effects=["current_lag", "gas_spring"], candidate_iter=2, polish_iter=1)
    for currents, ranked in (((1.0,), False), ((0.0, 1.0), True)):
        data = D.DiagnosisData.from_samples(session_table(currents=currents, seconds=2.0))
        base = D.refit(data, D.with_field_lag(D.initial_model(data), data), max_iter=2)
        r = D.rank_effects(data, base, **kw)
        assert ("current_lag" in {c.effect for c in r.candidates}) == ranked
        assert ("current_lag" in r.not_ranked) != ranked
        assert "gas_spring" in {c.effect for c in r.candidates}
    assert "no current step" in D.Ranking(r.base, r.reference, [], None, 0.0,
                                           not_ranked={"current_lag": D.NO_CURRENT_STEPS}
                                           ).to_dict()["not_ranked"]["current_lag"]


def _cut_mid_stroke(model, seconds):
    """A 2 Hz record of `model` cut at 1.13 s (mid-stroke) and its true spring force k0·Δy
    there."""
    full = session_table(seconds=seconds, freqs=(2.0,), currents=(1.0,), noise=1.0)
    t = full.time_s.to_numpy()
    truth, _ = model.simulate(t, full.displacement_m.to_numpy(), full.velocity_m_s.to_numpy(),
                              full.current_A.to_numpy(), components=False)
    k = int(np.searchsorted(t, 1.13))
    data = D.DiagnosisData.from_samples(full.iloc[k:].reset_index(drop=True))
    return data, model.spencer.k0 * (truth.y_m[k] - full.displacement_m.iloc[k])


def test_a_recording_cut_mid_stroke_starts_from_a_fitted_state():
    """One initial-state rule with the fit: each block's y(0) and z(0) are fitted. A record
    that starts mid-motion (an export cut out of a longer run) is not at rest: started at rest
    the true model is off by many times the noise for seconds (the y mode's time constant,
    (c0 + c1)/k0, is about 6.5 s), and a missing effect would be blamed for it."""
    model = DamperModel(sim_rig_damper())
    data, true_spring_force = _cut_mid_stroke(model, seconds=5.0)
    assert data.scored[:20].all()                  # scored from the first sample

    def train_rms(force):
        return float(np.sqrt(np.mean((force - data.force_N)[data.train] ** 2)))

    at_rest = train_rms(D.simulate_force(model, data))
    res = D.refit(data, model, max_iter=10)
    assert at_rest > 5.0                           # noise 1 N
    assert train_rms(res.force_N) < 1.1
    assert res.states[0, 0] == pytest.approx(true_spring_force, rel=0.05)


def test_a_long_blocks_initial_state_is_fitted_on_its_first_seconds():
    """The state is fitted where it still shows (`refit.state_window`: five of the y mode's
    memory times, at most 20 s): on a 40 s record cut mid-stroke, on its first 20 s, and the
    state is the true one as on the whole record."""
    from fits.diagnosis import refit as F
    model = DamperModel(sim_rig_damper())
    data, true_spring_force = _cut_mid_stroke(model, seconds=42.0)
    n = F.state_window(data, model, 0)
    assert data.time_s[n - 1] - data.time_s[0] == pytest.approx(F.STATE_WINDOW_S[1], abs=0.01)
    lengths = []
    state = F.fitted_states(data, model, on_block=lambda b: lengths.append(b))
    assert state[0, 0] == pytest.approx(true_spring_force, rel=0.05)
    assert 3 <= len(lengths) <= 130                # each simulation heard
    # blocks shorter than the window (separate files): each block's own samples, whole
    two = session_table(seconds=1.0, freqs=(2.0,), currents=(0.0, 1.0), noise=1.0)
    two.loc[two.segment == 1, "time_s"] += 1.0      # a 1 s gap: two blocks
    data = D.DiagnosisData.from_samples(two)
    assert len(data.blocks) == 2
    assert [F.state_window(data, model, b) for b in range(2)] == [hi - lo for lo, hi in data.blocks]
    assert F.fitted_states(data, model).shape == (2, 2)


def test_a_blocks_state_columns_are_differenced_on_that_block_alone():
    """The refit's Jacobian takes a block's initial-state columns from a simulation of that
    block only: the same numbers as differencing the whole record, zero on the other blocks."""
    s = session_table(seconds=2.0, freqs=(2.0,), currents=(0.0, 1.0), noise=1.0)
    s.loc[s.segment == 1, "time_s"] += 1.0          # a 1 s gap: two blocks
    data = D.DiagnosisData.from_samples(s)
    assert len(data.blocks) == 2
    model = DamperModel(sim_rig_damper())
    states = np.array([[0.0, 0.0], [10.0, 0.3]])
    J = D.refit(data, model, states=states, max_iter=0).jacobian
    n_sp = len(D.spencer_free_params(model))
    base = D.simulate_force(model, data, states)[data.train]
    rows0, rows1 = data.train_rows()
    for k in (0, 1):                                  # block 1's spring force and z
        step_q = 1e-2                                 # the refit's step in q (1 % of scale)
        moved = states.copy()
        moved[1, k] += step_q * D.state_free_params(data)[2 + k].scale
        brute = (D.simulate_force(model, data, moved)[data.train] - base) / step_q
        col = J[:, n_sp + 2 + k]
        assert np.all(col[rows0] == 0.0)
        np.testing.assert_allclose(col[rows1], brute[rows1], rtol=1e-6, atol=1e-6)
        assert np.abs(col[rows1]).max() > 0


def test_a_fresh_start_goes_to_stalled_fits_and_of_the_others_only_the_best():
    """A stalled local fit (ΔBIC wants it, held-out gain 1–5 %) gets a fresh multi-start fit:
    always when the effect stalls from zero (free play), else only the best such candidate,
    and only when no candidate is significant."""
    def cand(effect, dbic, gain, significant=False):
        return D.Candidate(effect, None, dbic, gain, significant, {}, "", 0.0)

    stalled = [cand("fluid_inertia", -50.0, 0.028), cand("gas_spring", -40.0, 0.04),
               cand("free_play", -30.0, 0.02), cand("coulomb_friction", -5.0, 0.03),
               cand("thermal_fade", -60.0, 0.004)]
    assert D.fresh_start_candidates(stalled) == ["free_play", "gas_spring"]
    found = stalled + [cand("channel_skew", -900.0, 0.4, significant=True)]
    assert D.fresh_start_candidates(found) == ["free_play"]
    assert D.fresh_start_candidates([cand("gas_spring", -40.0, 0.07)]) == []


def test_the_views_say_when_the_yield_force_misses_the_current_law_level_by_level():
    """A saturating coil under a linear current law: the residual in the direction of motion
    bends along the current (the real Quiroz 10 mm / 1 Hz session: −29, +37, +56, −59 N at
    0.25–1 A). The same misfit at every level (a friction) or one growing with the current
    (a law's slope) is no such sign."""
    from fits.diagnosis.residuals import where_it_fails
    rng = np.random.default_rng(0)
    t = np.arange(0, 10.0, 1e-3)
    x, v = 0.01 * np.sin(2 * np.pi * t), 0.02 * np.pi * np.cos(2 * np.pi * t)
    current = np.repeat([0.0, 0.25, 0.5, 0.75, 1.0], t.size // 5)
    noise = 5.0 * rng.standard_normal(t.size)
    level = np.round(current * 4).astype(int)

    def summary(per_level_N):
        return where_it_fails(x, v, current, noise + np.asarray(per_level_N)[level]
                              * np.sign(v))["summary"]
    bent = summary([-15.0, -29.0, 37.0, 56.0, -59.0])
    assert "misses the model's current law" in bent and "+56 N at 0.75 A" in bent
    for fine in ([20.0] * 5, [0.0, 10.0, 20.0, 30.0, 40.0], [0.0] * 5):
        assert "current law" not in summary(fine)
