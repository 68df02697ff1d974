"""7-DoF seated human on a quarter car: equations, exactness, convergence, control, Table 4."""
from __future__ import annotations

import json

import numpy as np
import pytest
from scipy import signal

from workbench.vehicle import model, reference
from workbench.vehicle.control import Control, damper_from_preset, parse_control
from workbench.vehicle.model import BODIES, VehicleParams, boileau_rakheja, paper
from workbench.vehicle.roads import HalfSineBump, HaversineBump, ISO8608Road
from workbench.vehicle.simulator import simulate

pytestmark = pytest.mark.xdist_group("vehicle")


def test_table3_defaults_and_presets():
    p = paper()
    assert (p.m1_kg, p.m2_kg, p.m3_kg, p.m4_kg, p.m5_kg, p.ms_kg, p.mu_kg) == (
        5.31, 28.49, 8.62, 12.78, 15.0, 450.0, 45.0)
    assert (p.k1_N_m, p.c1_Ns_m, p.k3_N_m, p.c5_Ns_m, p.ks_N_m, p.cs_Ns_m, p.kt_N_m, p.ct_Ns_m) \
        == (10000.0, 400.0, 162800.0, 10000.0, 30000.0, 750.0, 200000.0, 125.0)
    assert boileau_rakheja().k1_N_m == 310000.0
    assert model.vehicle_preset("boileau-rakheja") == boileau_rakheja()
    assert p.with_(ks_N_m=1.0).ks_N_m == 1.0
    with pytest.raises(ValueError, match="m1_kg"):
        VehicleParams(m1_kg=0.0)


def test_chain_structure_each_mass_gets_link_above_minus_link_below():
    p = paper()
    A, B = model.state_space(p)
    # Displace the pelvis alone by 1 mm: only the lower torso (k3 link above) and the seat
    # (k4 link below) feel it, besides the pelvis itself.
    x = np.zeros(14)
    x[3] = 1e-3
    acc = (A @ x)[7:]
    assert acc[3] == pytest.approx(-(p.k3_N_m + p.k4_N_m) * 1e-3 / p.m4_kg)
    assert acc[2] == pytest.approx(p.k3_N_m * 1e-3 / p.m3_kg)
    assert acc[4] == pytest.approx(p.k4_N_m * 1e-3 / p.m5_kg)
    assert np.count_nonzero(acc) == 3
    # A rigid lift of everything together with the road gives no force (static DC gain 1).
    lift = np.r_[np.ones(7), np.zeros(7)]
    assert np.allclose(A @ lift + B @ np.array([1.0, 0.0, 0.0]), 0.0)
    # The MR link force f acts on sprung and unsprung masses only, equal and opposite.
    assert np.allclose(p.masses_kg * B[7:, 2], np.r_[np.zeros(5), -1.0, 1.0])


def test_transmissibility_resonance_for_both_k1():
    f_paper, pk_paper = model.transmissibility_peak(paper())
    f_br, pk_br = model.transmissibility_peak(boileau_rakheja())
    # A seated human's main resonance lies near 4–6 Hz (REFERENCE §3); both sets land close.
    assert 3.5 < f_paper < 6.0 and 3.5 < f_br < 6.0
    assert pk_paper > 1.2 and pk_br > 1.2
    # The scipy.signal transfer function agrees with a direct complex solve of the same model.
    A, Bm, C = model.human_on_seat_state_space(paper())
    s = 2j * np.pi * 5.0
    direct = (C @ np.linalg.solve(s * np.eye(8) - A, Bm @ np.array([1.0, s])))[0]
    assert model.seat_to_head_transmissibility(paper(), np.array([5.0]))[0] == pytest.approx(direct)
    # Low frequency: the body moves with the seat.
    assert abs(model.seat_to_head_transmissibility(paper(), np.array([0.05]))[0]) == \
        pytest.approx(1.0, abs=1e-3)


def test_passive_matches_exact_lsim_on_the_same_grid():
    p = paper()
    road = HaversineBump(height_m=0.05, length_m=2.0, speed_m_s=10.0)
    r = simulate(p, road, duration_s=3.0, substeps=1)
    A, B = model.state_space(p)
    sys = signal.StateSpace(A, B[:, :2], np.eye(14), np.zeros((14, 2)))
    q, qd = road.sample(r.time_s)
    _, y, _ = signal.lsim(sys, np.c_[q, qd], r.time_s)
    scale = np.abs(y).max(axis=0)
    assert np.max(np.abs(y - r.states) / scale) < 1e-9
    # Accelerations too: A·x + B·u at each sample against a numerical derivative of lsim's v.
    acc_ref = (y @ A.T + np.c_[q, qd, np.zeros_like(q)] @ B.T)[:, 7:]
    assert np.max(np.abs(acc_ref - r.accel_m_s2)) < 1e-7 * np.abs(acc_ref).max()


def test_passive_matches_independent_solve_ivp():
    """The force balances written out by hand (reference.py) give the same motion."""
    p = boileau_rakheja()
    road = HaversineBump(height_m=0.05, length_m=1.0, speed_m_s=8.0)
    r = simulate(p, road, duration_s=1.5, substeps=8)
    ys, _ = reference.solve(p, road, r.time_s, max_step=5e-4)
    rel = float(np.max(np.abs(ys - r.states).max(axis=0) / np.abs(ys).max(axis=0)))
    assert rel < 1e-4, rel


@pytest.mark.parametrize("preset", ["sim-rig", "paper-table2"])
def test_mr_converges_when_the_step_is_halved(preset):
    p = paper()
    road = HalfSineBump(0.1, 1.0, 10.0)
    d = damper_from_preset(preset)
    ctrl = Control("skyhook") if preset == "sim-rig" else Control("constant", current=0.4)
    runs = {s: simulate(p, road, d, ctrl, duration_s=2.0, substeps=s) for s in (2, 4, 8)}
    head = {s: r.accel("head") for s, r in runs.items()}
    scale = np.abs(head[8]).max()
    e2 = np.abs(head[2] - head[8]).max() / scale
    e4 = np.abs(head[4] - head[8]).max() / scale
    assert e4 < e2 and e2 < 5e-3
    # The peak head acceleration is settled to 0.1 % at the default step.
    assert np.abs(head[2]).max() == pytest.approx(np.abs(head[8]).max(), rel=1e-3)


def test_mr_matches_independent_solve_ivp_with_damper_states():
    p = paper()
    road = HaversineBump(0.05, 2.0, 10.0)
    d = damper_from_preset("sim-rig")
    r = simulate(p, road, d, Control("constant", current=0.5), duration_s=1.5, substeps=4)
    ys, _ = reference.solve(p, road, r.time_s, damper=d, current=0.5, rtol=1e-8, atol=1e-11,
                            max_step=1e-3)
    rel = np.abs(ys[:, :14] - r.states).max(axis=0) / np.abs(ys[:, :14]).max(axis=0)
    assert rel.max() < 5e-4
    assert np.abs(ys[:, 15] - r.info["z_m"]).max() < 1e-2 * np.abs(ys[:, 15]).max()


def test_newton_coupling_one_iteration_is_converged():
    p = paper()
    road = HalfSineBump(0.1, 1.0, 10.0)
    d = damper_from_preset("paper-table2")     # the stiffest: it nearly locks the suspension
    a1 = simulate(p, road, d, duration_s=1.5, n_iter=1).accel_m_s2
    a3 = simulate(p, road, d, duration_s=1.5, n_iter=3).accel_m_s2
    # Well below the discretisation error at this step (≈ 1e-3 of the peak, see convergence).
    assert np.abs(a1 - a3).max() < 5e-4 * np.abs(a3).max()
    assert np.all(np.isfinite(a1))


def test_constant_current_field_lag_and_clipping():
    p = paper()
    road = HalfSineBump(0.05, 1.0, 10.0)
    d = damper_from_preset("sim-rig")
    r = simulate(p, road, d, Control("constant", current=5.0), duration_s=0.5)
    assert np.all(r.command == d.i_max)          # clipped to the damper's range
    # More current, more force transmitted through the locked-up suspension.
    lo = simulate(p, road, d, Control("constant", current=0.0), duration_s=1.5)
    hi = simulate(p, road, d, Control("constant", current=1.0), duration_s=1.5)
    assert np.abs(hi.damper_force_N).max() > 1.2 * np.abs(lo.damper_force_N).max()


@pytest.mark.parametrize("law", ["skyhook-onoff", "skyhook", "groundhook", "groundhook-onoff",
                                 "hybrid"])
def test_semi_active_laws_stay_in_range_and_lag(law):
    p = paper()
    road = ISO8608Road("C", 20.0, duration_s_=2.0)
    d = damper_from_preset("sim-rig")
    r = simulate(p, road, d, Control(law), duration_s=2.0)
    assert r.command.min() >= d.i_min and r.command.max() <= d.i_max
    assert r.command.max() > r.command.min()         # the law actually switches
    assert r.field.min() >= d.i_min - 1e-12 and r.field.max() <= d.i_max + 1e-12
    # The field lags the command (η = 100 1/s): it never jumps with the command.
    assert np.max(np.abs(np.diff(r.field))) < np.max(np.abs(np.diff(r.command)))
    if law.endswith("onoff"):
        assert set(np.unique(r.command)) <= {d.i_min, d.i_max}


def test_skyhook_onoff_follows_its_rule():
    p = paper()
    road = ISO8608Road("C", 20.0, duration_s_=1.0)
    d = damper_from_preset("sim-rig")
    r = simulate(p, road, d, Control("skyhook-onoff"), duration_s=1.0, substeps=1)
    vs = r.states[:, 7 + 5]
    vr = vs - r.states[:, 7 + 6]
    on = vs * vr > 0
    # The command at output k was decided from the state at output k-1 (one step earlier).
    assert np.mean((r.command[1:] == d.i_max) == on[:-1]) > 0.999


def test_parse_control_specs():
    assert parse_control("constant:0.7").current == 0.7
    assert parse_control("skyhook:gain=3000").c_sky_Ns_m == 3000
    assert parse_control("groundhook:gain=1500").c_ground_Ns_m == 1500
    h = parse_control("hybrid:sky=100,ground=200,alpha=0.25")
    assert (h.c_sky_Ns_m, h.c_ground_Ns_m, h.hybrid_alpha) == (100, 200, 0.25)
    for bad in ("sky", "skyhook:gain=x", "hybrid:alpha=2", "skyhook:foo=1"):
        with pytest.raises(ValueError):
            parse_control(bad)


def test_table4_is_computed_not_tuned_and_says_whether_it_reproduces():
    from workbench.vehicle import table4

    t = table4.compare(extra=False)
    assert set(t.passive) >= set(table4.PAPER_TABLE4)
    # On the assumed bump the passive peaks are of the paper's order (8–9 m/s²) …
    for b in table4.PAPER_TABLE4:
        assert 5.0 < t.passive[b] < 15.0
    # … but Table 2, at face value, makes the MR case far worse, not 49 % better.
    assert t.mr["head"] > 2 * t.passive["head"]
    assert not t.reproduces
    assert "does NOT reproduce" in t.verdict()
    md = t.markdown()
    assert "8.82" in md and "assumed" in md


def test_sweep_runs_in_parallel_and_in_order():
    from workbench.vehicle.sweep import Case, parse_sweep, run_cases, sweep_cases

    key, values = parse_sweep("speed=10:20:5")
    assert key == "speed" and values == [10.0, 15.0, 20.0]
    assert parse_sweep("class=a,c")[1] == ["A", "C"]
    base = Case(road=ISO8608Road("C", 20.0, duration_s_=2.0), damper=damper_from_preset("sim-rig"),
                control=Control("skyhook"), duration_s=2.0)
    cases = sweep_cases(base, "class", ["A", "C", "E"])
    rows = run_cases(cases, workers=2)
    assert [r["label"] for r in rows] == ["class=A", "class=C", "class=E"]
    aw = [r["head.a_w"] for r in rows]
    # Each class up is 2× in amplitude: a_w roughly doubles per class step.
    assert aw[0] < aw[1] < aw[2]
    assert aw[1] / aw[0] == pytest.approx(4.0, rel=0.35)
    serial = run_cases(cases[1:2], workers=1)
    assert serial[0]["head.a_w"] == pytest.approx(rows[1]["head.a_w"], rel=1e-12)


def test_cli_json_and_plots(tmp_path, capsys):
    from workbench.cli import main

    rc = main(["simulate", "--damper", "sim-rig", "--control", "skyhook",
               "--road", "bump:height=0.05,length=1,speed=10", "--duration", "2", "--json",
               "--out", str(tmp_path)])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert [r["label"] for r in out["runs"]][0] == "passive"
    for run in out["runs"]:
        assert set(run["bodies"]) == set(BODIES)
        for m in run["bodies"].values():
            assert {"peak_m_s2", "a_w_m_s2", "mtvv_m_s2", "vdv_m_s175"} <= set(m)
    for name in ("accelerations.png", "head_displacement.png", "transmissibility.png"):
        assert (tmp_path / name).stat().st_size > 10_000


@pytest.mark.parametrize("argv, needle", [
    (["--road", "bump:height=x"], "not a number"),
    (["--road", "ramp:height=1"], "unknown road kind"),
    (["--control", "sky"], "unknown control law"),
    (["--damper", "nope"], "not 'passive'"),
    (["--damper", "missing.json"], "not found"),
    (["--k1", "soft"], "--k1"),
    (["--set", "ks=1"], "--set"),
    (["--sweep", "speed=3:1:1"], "--sweep"),
    (["--road", "iso8608:Z"], "A–H"),
])
def test_cli_bad_specs_are_one_line_user_errors(argv, needle, capsys):
    from workbench.cli import main

    assert main(["simulate", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and "\n" not in err and "Traceback" not in err


def test_cli_sweep_and_table4(capsys):
    from workbench.cli import main

    assert main(["simulate", "--damper", "passive", "--road", "iso8608:B,speed=10,duration=2",
                 "--sweep", "speed=10,20", "--workers", "1"]) == 0
    out = capsys.readouterr().out
    assert "speed=10.0" in out and "speed=20.0" in out
    assert main(["simulate", "--table4"]) == 0
    assert "does NOT reproduce" in capsys.readouterr().out


def _write_fit(path, mode):
    from fits.spencer.parameters import LEVEL_PARAM_NAMES, sim_rig_damper

    s = sim_rig_damper()
    levels = [{"current_A": i, "params": s.at(i).to_dict()} for i in (0.0, 0.5, 1.0)]
    g = s.to_dict() if mode == "global" else None
    data = {"format": "damper-workbench-fit/1", "mode": mode, "levels": levels, "global": g,
            "eta_1_s": 100.0, "effects": {"current_lag": {"tau_s": 0.01},
                                          "coulomb_friction": {"force_N": 20.0},
                                          "channel_skew": {"delay_s": 0.001}}}
    assert set(levels[0]["params"]) == set(LEVEL_PARAM_NAMES)
    path.write_text(json.dumps(data))
    return path


@pytest.mark.parametrize("mode", ["global", "per_level"])
def test_fitted_damper_file_drives_the_vehicle(tmp_path, mode, capsys):
    pytest.importorskip("fits.estimation.fitfile")
    from dataclasses import replace

    from workbench.cli import main
    from workbench.vehicle.control import damper_from_fit

    path = _write_fit(tmp_path / "fit.json", mode)
    d = damper_from_fit(path)
    assert (d.i_min, d.i_max) == (0.0, 1.0)
    assert d.eta_1_s == 100.0                  # the fit's η; current_lag runs as its own stage
    # the vehicle runs the damper's effects; the one it leaves out is named with its reason
    assert d.effect_names == ("coulomb_friction", "current_lag")
    assert [n for n in d.notes if "left out" in n] == [
        n for n in d.notes if "channel_skew" in n and "recording chain" in n]
    road = HalfSineBump(0.05, 1.0, 10.0)
    r_fit = simulate(paper(), road, replace(d, effects=None), Control("constant", 0.5),
                     duration_s=1.0)
    r_pre = simulate(paper(), road, damper_from_preset("sim-rig"), Control("constant", 0.5),
                     duration_s=1.0)
    # Same Spencer damper (the linear law is exact at the table's levels): same ride.
    assert np.allclose(r_fit.accel_m_s2, r_pre.accel_m_s2, rtol=1e-6, atol=1e-6)
    # and its friction (20 N) changes it
    r_eff = simulate(paper(), road, d, Control("constant", 0.5), duration_s=1.0)
    assert not np.allclose(r_eff.accel_m_s2, r_pre.accel_m_s2, rtol=1e-6, atol=1e-6)
    assert main(["simulate", "--damper", str(path), "--duration", "1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["runs"][1]["bodies"]["head"]["peak_m_s2"] > 0
    # the user is told what rides with the damper and what is left out
    assert any("channel_skew" in n and "left out" in n for n in out["damper_notes"])
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    assert main(["simulate", "--damper", str(bad)]) == 2
    assert "bad.json" in capsys.readouterr().err


def test_skyhook_beats_every_constant_current_when_the_off_state_is_soft():
    """A sign error in the law would make skyhook worse than a fixed setting."""
    from dataclasses import replace

    from fits.spencer.parameters import sim_rig_damper
    from workbench.vehicle.comfort import body_metrics
    from workbench.vehicle.control import MRDamper

    s = sim_rig_damper()
    d = MRDamper.from_spencer(replace(s, alpha_a=0.05 * s.alpha_a, c0a=0.05 * s.c0a),
                              i_range=(0.0, 1.0))
    road = ISO8608Road("C", 20.0, seed=2, duration_s_=6.0)

    def head_aw(damper=None, control=None):
        r = simulate(paper(), road, damper, control)
        return body_metrics(r.accel("head"), 1000.0).a_w_m_s2

    sky = head_aw(d, Control("skyhook", c_sky_Ns_m=4000.0))
    assert sky < head_aw()                                     # passive Table 3
    for i in (0.0, 0.3, 1.0):
        assert sky < head_aw(d, Control("constant", current=i))


def test_mr_ride_runs_in_compiled_code():
    """The MR ride goes through the numba kernel, not the Python fallback (the benchmark
    `python -m benchmarks vehicle` measures its speed)."""
    from workbench.vehicle import kernel

    road = ISO8608Road("C", 20.0, duration_s_=10.0)
    r = simulate(paper(), road, damper_from_preset("sim-rig"), Control("skyhook"))
    assert r.accel_m_s2.shape == (10001, 7)
    assert kernel.simulate_mr.signatures             # compiled, and this call used it
    assert kernel.simulate_mr.nopython_signatures
