"""Fitting on simulated data with a known truth: recovery, noise floor, robustness, API."""
from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest

from fits.estimation import fitfile, metrics
from fits.estimation.fit import FitCancelled, FitResult, fit
from fits.spencer import parameters as spencer

pytestmark = pytest.mark.xdist_group("fitting")

TRUTH = spencer.sim_rig_damper()


def sine_session(currents=(0.5,), freqs=(1.0, 3.0), amp=0.01, dur=3.0, fs=1000.0, seed=0,
                 noise_N=2.0):
    """Consecutive segments (state carries), one per current × frequency, plus noisy channels."""
    rng = np.random.default_rng(seed)
    t_all, x_all, v_all, i_all, seg_all = [], [], [], [], []
    t0, k = 0.0, 0
    for c in currents:
        for f in freqs:
            t = t0 + np.arange(int(dur * fs)) / fs
            ph = 2 * np.pi * f * (t - t0)
            t_all.append(t)
            x_all.append(amp * np.sin(ph))
            v_all.append(amp * 2 * np.pi * f * np.cos(ph))
            i_all.append(np.full(len(t), c))
            seg_all.append(np.full(len(t), k, dtype=np.int32))
            t0, k = t[-1] + 1 / fs, k + 1
    t, x, v, i, seg = (np.concatenate(a) for a in (t_all, x_all, v_all, i_all, seg_all))
    force = spencer.simulate(t, x, v, i, TRUTH).force_N
    df = pd.DataFrame({"time_s": t, "displacement_m": x + rng.normal(0, 2e-6, len(t)),
                       "velocity_m_s": v + rng.normal(0, 2e-4, len(t)),
                       "force_N": force + rng.normal(0, noise_N, len(t)), "current_A": i,
                       "segment": seg})
    return df


def invariants(p):
    """Scale-free Spencer combinations (the fit holds A = 1; the truth has A = 301)."""
    s = p["A"] ** (p["n"] - 1)
    z_s = (p["A"] / (p["beta"] + p["gamma"])) ** (1 / p["n"])
    return {"yield": p["alpha"] * z_s, "alpha·A": p["alpha"] * p["A"], "beta·A": p["beta"] * s,
            "gamma·A": p["gamma"] * s, "c0": p["c0"], "c1": p["c1"], "k0": p["k0"],
            "k1·x0": p["k1"] * p["x0"]}


ALWAYS_IDENTIFIABLE = ("yield", "c0", "c1", "k1·x0")
SOURCE = {"alpha·A": "alpha", "beta·A": "beta", "gamma·A": "gamma", "k0": "k0"}


@pytest.fixture(scope="module")
def one_level():
    df = sine_session()
    return df, fit(df, holdout=None, parallel=False)


def test_recovers_truth_and_reaches_noise_floor(one_level):
    df, res = one_level
    true_force = spencer.simulate(df.time_s, df.displacement_m, df.velocity_m_s, df.current_A,
                                  TRUTH).force_N
    floor = metrics.rmse(df.force_N, true_force)
    assert res.metrics["rmse_N"] <= 1.2 * floor
    lv = res.levels[0]
    got, true = invariants(lv.params), invariants(TRUTH.at(0.5).to_dict())
    for k in ALWAYS_IDENTIFIABLE:
        assert got[k] == pytest.approx(true[k], rel=0.05), k
    # the others: within 5 % where the fit says they are identified (relative standard error
    # < 2 %, no correlation > 0.98); otherwise the fit must show the weakness, not hide it
    for k, raw in SOURCE.items():
        rel = lv.stderr[raw] / abs(lv.params[raw])
        corr = max(abs(c) for o, c in lv.correlations[raw].items() if not o.startswith("state"))
        if rel < 0.02 and corr <= 0.98:
            assert got[k] == pytest.approx(true[k], rel=0.05), k
        else:
            assert abs(got[k] / true[k] - 1) < 10 * max(rel, 0.005) or corr > 0.98, k
    assert set(lv.stderr) >= {"alpha", "c0", "c1", "beta", "gamma", "k0", "k1", "x0"}
    assert all(np.isfinite(v) for k, v in lv.stderr.items() if not k.startswith("state"))


def test_predict_matches_fitted_simulation(one_level):
    df, res = one_level
    pred = res.predict(df)
    assert metrics.nrmse(df.force_N, pred) <= res.metrics["nrmse"] * 1.05


def test_json_round_trip_and_load_damper(one_level, tmp_path):
    df, res = one_level
    path = tmp_path / "fit.json"
    res.to_json(path)
    data = json.loads(path.read_text())
    assert data["format"] == "damper-workbench-fit/1"
    assert {"software_version", "session_id", "mode", "units", "levels", "global", "eta_1_s",
            "effects", "metrics", "validation"} <= set(data)
    back = FitResult.from_json(path)
    assert back.levels[0].params == pytest.approx(res.levels[0].params)
    model, effects = fitfile.load_damper(path)
    assert isinstance(model, spencer.CurrentTable) and effects == {}
    f = spencer.simulate(df.time_s, df.displacement_m, df.velocity_m_s, 0.5, model).force_N
    assert metrics.nrmse(df.force_N, f) < 0.05
    assert metrics.nrmse(df.force_N, back.predict(df)) == pytest.approx(
        metrics.nrmse(df.force_N, res.predict(df)), rel=1e-6)


def test_bad_fit_file_is_refused(tmp_path):
    p = tmp_path / "x.json"
    p.write_text('{"format": "something-else"}')
    with pytest.raises(fitfile.FitFileError, match="x.json"):
        fitfile.load_damper(p)


def test_holdout_cycles_validate():
    df = sine_session(freqs=(2.0,), dur=4.0, seed=3)
    res = fit(df, parallel=False)
    assert res.validation["n_samples"] > 0.1 * len(df)
    assert res.metrics["n_samples"] + res.validation["n_samples"] == len(df)
    # the held-out cycles are the last ones of the segment
    assert res.validation_mask[-1] and res.train_mask[0]
    assert res.validation["nrmse"] < 1.5 * res.metrics["nrmse"] + 0.005


def test_nan_rows_do_not_crash():
    df = sine_session(freqs=(2.0,), dur=2.0, seed=4)
    df.loc[100:120, "force_N"] = np.nan
    df.loc[500, "velocity_m_s"] = np.inf
    res = fit(df, holdout=None, parallel=False)
    assert math.isfinite(res.metrics["nrmse"]) and res.metrics["nrmse"] < 0.05
    pred = res.predict(df)
    assert np.isnan(pred[500]) and np.isfinite(pred[0])


def test_cancel_and_progress():
    df = sine_session(freqs=(2.0,), dur=2.0, seed=5)
    seen = []
    calls = {"n": 0}

    def stop():
        calls["n"] += 1
        return calls["n"] > 3

    with pytest.raises(FitCancelled):
        fit(df, progress=lambda f, m: seen.append(f), should_stop=stop, parallel=False)
    assert seen and 0.0 <= seen[0] <= 1.0


def test_global_mode_linear_current_law():
    df = sine_session(currents=(0.0, 0.5, 1.0), freqs=(2.0,), dur=3.0, seed=6)
    res = fit(df, mode="global", holdout=None)
    assert res.global_params is not None
    assert res.metrics["nrmse"] < 0.02
    # the truth is linear in current: its identifiable yield force α·z_s and c0 at 0 and 1 A
    g = res.global_params
    for u in (0.0, 1.0):
        got, true = invariants(g.at(u).to_dict()), invariants(TRUTH.at(u).to_dict())
        assert got["yield"] == pytest.approx(true["yield"], rel=0.05)
        assert got["c0"] == pytest.approx(true["c0"], rel=0.05)
    assert [lv.current_A for lv in res.levels] == pytest.approx([0.0, 0.5, 1.0])
    # the law's intercept and slope get standard errors (what the window's table shows):
    # at i_lo = 0 A the intercept's is the low end's, the slope's combines both ends (α is
    # fitted as the yield force α·z_s: its law's errors come through z_s as well)
    se = res.global_stderr
    for name, (a, b) in {"c0": ("c0a", "c0b"), "c1": ("c1a", "c1b")}.items():
        assert se[a] == pytest.approx(se[f"{name}_lo"], rel=1e-4)
        assert 0 < se[b] <= se[f"{name}_lo"] + se[f"{name}_hi"]
    assert se["c0a"] < 0.1 * g.c0a
    assert all(0 < se[k] < math.inf for k in ("alpha_a", "alpha_b", "beta", "gamma"))


def test_effect_fitted_jointly_with_spencer():
    from fits.model.damper import DamperModel
    df = sine_session(freqs=(1.0, 3.0), dur=3.0, seed=8)
    true = DamperModel(TRUTH.at(0.5), {"coulomb_friction": {"force_N": 40.0}})
    out, _ = true.simulate(df.time_s.to_numpy(), df.displacement_m.to_numpy(),
                           df.velocity_m_s.to_numpy(), df.current_A.to_numpy(),
                           components=False)
    df["force_N"] = out.force_N + np.random.default_rng(9).normal(0, 2.0, len(df))
    plain = fit(df, holdout=None, parallel=False)
    res = fit(df, holdout=None, parallel=False, effects=["coulomb_friction"])
    assert res.effects["coulomb_friction"]["force_N"] == pytest.approx(40.0, rel=0.1)
    assert res.metrics["rmse_N"] < 0.6 * plain.metrics["rmse_N"]
    from fits.model.effects import EFFECTS
    fitted = len(EFFECTS["coulomb_friction"].fitted)       # sliding, break-away, their speeds
    assert res.metrics["n_params"] == plain.metrics["n_params"] + fitted
    assert metrics.rmse(df.force_N, res.predict(df)) < 1.1 * res.metrics["rmse_N"]
    with pytest.raises(ValueError, match="unknown effect"):
        fit(df, effects=["no_such_effect"])


def test_fit_inputs_carry_the_smoothed_displacement_without_smearing_breaks():
    # what every fitted model sees (free play's contact decision needs it); a jump between two
    # imported files stays a jump
    from fits.estimation import data as fd
    df = sine_session(freqs=(1.0,), dur=2.0)
    df.loc[1000:, "displacement_m"] += 0.004          # a second file, 4 mm off
    df.loc[1000:, "time_s"] += 1.0                    # after a pause
    rec = fd.record_from_samples(df)
    clean = 0.01 * np.sin(2 * np.pi * (df.time_s.to_numpy() - np.where(df.index >= 1000, 1.0, 0.0)))
    clean = clean + np.where(df.index >= 1000, 0.004, 0.0)
    inner = np.r_[20:980, 1020:1980]
    assert np.std((rec.x - clean)[inner]) < 0.6 * np.std((df.displacement_m - clean)[inner])
    assert abs(rec.x[1000] - rec.x[999]) > 0.003


@pytest.mark.parametrize("parallel", [False, True])
def test_progress_moves_inside_each_stage_and_never_back(parallel):
    """The bar moves with the optimiser's evaluations (not only between stages or levels):
    serially, and from the pool's workers through the shared progress array."""
    df = sine_session(currents=(0.0, 1.0), freqs=(2.0,), dur=3.0, seed=8)
    seen = []
    fit(df, progress=lambda f, m: seen.append((f, m)), parallel=parallel)
    fractions = [f for f, _ in seen]
    assert fractions == sorted(fractions) and fractions[-1] == 1.0
    inside = [f for f, m in seen if "local fit" in m or "polishing" in m] if not parallel else [
        f for f, m in seen if m.startswith("0 of 2") and f > 0.06]
    assert len({round(f, 3) for f in inside}) >= 5
