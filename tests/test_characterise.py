"""The damper-lab characterisation (fits.characterise): each analysis against a hand computation
on synthetic records whose answer is known, the real Quiroz files against an independent hand
computation, the simulated rig against its injected truth, specs, export, the vehicle taking
the exported table, and the CLI."""
from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from fits.characterise import characterise, characterise_path
from fits.characterise.export import (
    DamperTableError,
    read_damper_table,
    write_damper_table,
    write_points_csv,
    write_property_files,
)
from fits.characterise.loops import equivalent_damping, loop_energy
from fits.characterise.spec import SpecError, load_spec
from workbench.cli import main

pytestmark = pytest.mark.xdist_group("characterise")

RATE = 2000.0


# ----------------------------------------------------------------------- synthetic records
def record(steps, rate: float = RATE, phase: float = -math.pi / 2):
    """A session (samples, metadata) of sine steps, one segment each, time running on; each
    starts at the bottom of its stroke (`phase`), as a rig does that starts from an end.
    Each step: dict(current_A, frequency_Hz, amplitude_m, cycles, force(x, v, t) -> N,
    test="", warmup_cycles=0, displacement(t) -> m (optional, for free play))."""
    parts, segments, t0 = [], [], 0.0
    for k, st in enumerate(steps):
        n = int(round(st["cycles"] / st["frequency_Hz"] * rate))
        t = t0 + np.arange(n) / rate
        w = 2 * math.pi * st["frequency_Hz"]
        x = st["amplitude_m"] * np.sin(w * (t - t0) + phase)
        v = st["amplitude_m"] * w * np.cos(w * (t - t0) + phase)
        f = st["force"](x, v, t - t0)
        cur = np.full(n, st["current_A"])
        if "current" in st:
            cur = st["current"](t - t0)
        parts.append(pd.DataFrame({"time_s": t, "displacement_m": x, "velocity_m_s": v,
                                   "force_N": f, "current_A": cur,
                                   "segment": np.full(n, k, dtype=np.int32)}))
        seg = {"segment": k, "current_A": st["current_A"], "frequency_Hz": st["frequency_Hz"],
               "amplitude_m": st["amplitude_m"], "start_s": float(t[0]), "stop_s": float(t[-1])}
        for key in ("test", "warmup_cycles"):
            if key in st:
                seg[key] = st[key]
        segments.append(seg)
        t0 = t[-1] + 1.0 / rate
    samples = pd.concat(parts, ignore_index=True)
    return samples, {"session_id": "synthetic", "segments": segments,
                     "sample_rate_Hz": rate}


def viscous(c):
    return lambda x, v, t: c * v


def step(f_hz, amp, force, current=0.0, cycles=6, **kw):
    return dict(current_A=current, frequency_Hz=f_hz, amplitude_m=amp, cycles=cycles,
                force=force, **kw)


# ------------------------------------------------------------------------------ loops
def test_ellipse_energy_is_pi_c_omega_x_squared():
    c, f_hz, amp = 2500.0, 1.5, 0.012
    omega = 2 * math.pi * f_hz
    r = characterise(record([step(f_hz, amp, viscous(c))]))
    (lp,) = r.loops
    assert lp.energy_J == pytest.approx(math.pi * c * omega * amp ** 2, rel=2e-3)
    assert lp.c_eq_Ns_m == pytest.approx(c, rel=2e-3)
    assert lp.fullness == pytest.approx(math.pi / 4, rel=0.01)      # an ellipse fills π/4
    assert lp.power_W == pytest.approx(lp.energy_J * f_hz, rel=1e-9)
    # the helpers alone, on an exact ellipse
    th = np.linspace(0, 2 * math.pi, 4000, endpoint=False)
    e = loop_energy(amp * np.sin(th), c * amp * omega * np.cos(th))
    assert e == pytest.approx(math.pi * c * omega * amp ** 2, rel=1e-5)
    assert equivalent_damping(e, omega, amp) == pytest.approx(c, rel=1e-5)


def test_characteristic_points_are_the_window_means():
    c = 1800.0
    amp, f_hz = 0.01, 2.0
    r = characterise(record([step(f_hz, amp, lambda x, v, t: c * v + 0.3 * c * v * np.abs(v)
                                  / (amp * 2 * math.pi * f_hz))]),
                     settings={"window_fraction": 0.05})
    reb = next(p for p in r.points if p.direction == "rebound")
    comp = next(p for p in r.points if p.direction == "compression")
    vpk = amp * 2 * math.pi * f_hz
    # inside ±5 % of the stroke the velocity is within 0.5 % of its peak
    assert reb.velocity_m_s == pytest.approx(vpk, rel=5e-3) and reb.velocity_m_s < vpk
    assert comp.velocity_m_s == pytest.approx(-vpk, rel=5e-3)
    assert reb.force_N == pytest.approx(1.3 * c * vpk, rel=1e-2)
    assert reb.peak_force_N == pytest.approx(1.3 * c * vpk, rel=1e-3)
    assert r.curves and {c.direction for c in r.curves} == {"rebound", "compression"}


def test_warm_up_cycles_are_skipped():
    # the force settles from 2× over the first two cycles
    def force(x, v, t):
        return 1000.0 * v * np.where(t < 1.0, 2.0, 1.0)
    steps = [step(2.0, 0.01, force, cycles=6, warmup_cycles=2)]
    settled = characterise(record(steps))
    raw = characterise(record(steps), settings={"warmup_cycles": 0})
    assert settled.points[0].n_cycles == 4 and raw.points[0].n_cycles == 6
    vpk = 0.01 * 4 * math.pi
    assert settled.points[0].force_N == pytest.approx(1000.0 * vpk, rel=1e-2)
    assert raw.points[0].force_N > 1.2 * 1000.0 * vpk
    assert max(q.fluctuation_pct for q in raw.quality) > 50


# ---------------------------------------------------------------------- friction, gas
def coulomb(c, fc, k=0.0, f0=0.0, smoothing=2e-4):
    return lambda x, v, t: c * v + fc * np.tanh(v / smoothing) + k * x + f0


def test_friction_is_half_the_difference_and_its_viscous_share_comes_out():
    c, fc = 2000.0, 40.0
    steps = [step(0.004 / (2 * math.pi * 0.01), 0.01, coulomb(c, fc), cycles=2, test="friction"),
             step(0.002 / (2 * math.pi * 0.01), 0.01, coulomb(c, fc), cycles=2, test="friction")]
    r = characterise(record(steps, rate=200.0))
    f = r.friction
    assert f.speed_m_s == pytest.approx(0.002, rel=1e-2)
    assert f.friction_N == pytest.approx(fc + c * 0.002, rel=1e-2)       # the lab's figure
    assert f.friction_zero_speed_N == pytest.approx(fc, rel=1e-2)
    assert f.viscous_Ns_m == pytest.approx(c, rel=3e-2)


def test_gas_force_is_the_mean_of_the_strokes_and_is_subtracted():
    c, fc, k, f0 = 1500.0, 25.0, 4000.0, -120.0        # the gas pushes out: a compressive load
    gas_step = step(0.001 / (2 * math.pi * 0.012), 0.012, coulomb(c, fc, k, f0), cycles=2,
                    test="gas")
    char = step(2.0, 0.01, coulomb(c, fc, k, f0), test="characteristic")
    r = characterise(record([gas_step, char], rate=200.0))
    g = r.gas
    assert g.stiffness_N_m == pytest.approx(k, rel=1e-2)
    assert g.mean_force_mid_N == pytest.approx(f0 + k * g.mid_position_m, abs=0.5)
    assert g.gas_force_mid_N == pytest.approx(120.0, abs=0.5)            # pushing the rod out
    # friction plus the little viscous force left at 1 mm/s
    assert np.all(g.half_difference_N > 0.97 * fc)
    assert np.all(g.half_difference_N < fc + c * 0.001 + 0.5)
    # the characteristic point keeps its raw force and gets the net one
    reb = next(p for p in r.points if p.segment == 1 and p.direction == "rebound")
    vpk = 0.01 * 4 * math.pi
    assert reb.force_N == pytest.approx(c * reb.velocity_m_s + fc + f0, abs=3.0)
    assert reb.force_net_N == pytest.approx(c * reb.velocity_m_s + fc, abs=1.0)
    assert reb.velocity_m_s == pytest.approx(vpk, rel=5e-3)
    off = characterise(record([gas_step, char], rate=200.0), settings={"subtract_gas": False})
    assert all(p.force_net_N is None for p in off.points)


# ------------------------------------------------------------------------------ quality
def play(x, gap):
    """The piston's position behind a backlash of `gap` (rod at x)."""
    out = np.empty_like(x)
    d = x[0]
    for i, xi in enumerate(x):
        d = min(max(d, xi - gap / 2), xi + gap / 2)
        out[i] = d
    return out


def test_empty_stroke_measures_free_play():
    gap, amp, f_hz = 0.6e-3, 0.01, 1.0
    rate = 5000.0
    n = int(6 / f_hz * rate)
    t = np.arange(n) / rate
    x = amp * np.sin(2 * math.pi * f_hz * t)
    xp = play(x, gap)
    vp = np.gradient(xp, t)
    force = 2000.0 * vp + 300.0 * np.tanh(vp / 2e-3)
    samples = pd.DataFrame({"time_s": t, "displacement_m": x,
                            "velocity_m_s": amp * 2 * math.pi * f_hz * np.cos(2 * math.pi * t),
                            "force_N": force, "current_A": 0.0, "segment": np.int32(0)})
    meta = {"segments": [{"segment": 0, "frequency_Hz": f_hz, "amplitude_m": amp}]}
    r = characterise((samples, meta))
    q = r.quality[0]
    assert q.empty_stroke_top_m == pytest.approx(gap, rel=0.15)
    assert q.empty_stroke_bottom_m == pytest.approx(gap, rel=0.15)
    assert q.empty_stroke_flag                     # 0.6 mm > 2 % of the 20 mm stroke
    clean = characterise(record([step(f_hz, amp, viscous(2000.0))], rate=rate)).quality[0]
    # a linear damper: X·(1 − √(1 − 0.1²)) = 0.5 % of X
    assert clean.empty_stroke_max_m == pytest.approx(0.005 * amp, rel=0.2)
    assert not clean.empty_stroke_flag


def test_fluctuation_is_the_cycle_to_cycle_spread():
    # the force grows by 1 % a cycle over 5 cycles: δ = 4 % / mean ≈ 3.9 %
    def force(x, v, t):
        return 1500.0 * v * (1.0 + 0.01 * np.floor(t * 2.0))
    r = characterise(record([step(2.0, 0.01, force, cycles=5)]))
    q = r.quality[0]
    assert q.fluctuation_rebound_pct == pytest.approx(400 / 102, rel=0.02)
    assert not q.fluctuation_flag
    r2 = characterise(record([step(2.0, 0.01, force, cycles=5)]),
                      settings={"fluctuation_max_pct": 3.0})
    assert r2.quality[0].fluctuation_flag


# ------------------------------------------------------------------------------ MR figures
def test_dynamic_range_and_hysteresis():
    c = {0.0: 1000.0, 0.5: 3000.0, 1.0: 5000.0}
    down = 1.04          # the same current approached from above gives 4 % more force
    steps = [step(2.0, 0.01, viscous(c[i]), current=i) for i in (0.0, 0.5, 1.0)]
    steps += [step(2.0, 0.01, viscous(c[i] * down), current=i) for i in (0.5, 0.0)]
    r = characterise(record(steps))
    ratios = {d.direction: d.ratio for d in r.dynamic_range}
    assert ratios["rebound"] == pytest.approx(5.0, rel=1e-3)
    assert ratios["compression"] == pytest.approx(5.0, rel=1e-3)
    h = {(x.direction, x.current_A): x for x in r.hysteresis}
    vpk = 0.01 * 4 * math.pi
    assert h["rebound", 0.5].difference_N == pytest.approx(0.04 * 3000 * vpk, rel=0.02)
    assert h["rebound", 0.5].share_of_range_pct == pytest.approx(100 * 0.04 * 3000 / 4000,
                                                                 rel=0.02)


def test_step_response_of_a_known_first_order_field():
    tau, f_hz, amp = 0.015, 1.0, 0.01
    # the current steps at the second step's start; the force follows through one lag τ
    def rising(x, v, t):
        return (500.0 + 2000.0 * (1 - np.exp(-t / tau))) * v
    steps = [step(f_hz, amp, viscous(500.0), current=0.0, cycles=3),
             step(f_hz, amp, rising, current=1.0, cycles=3)]
    samples, meta = record(steps, rate=5000.0, phase=0.0)
    # shift the stroke a quarter period so that the step falls at peak velocity
    t = samples["time_s"].to_numpy()
    w = 2 * math.pi * f_hz
    samples["displacement_m"] = amp * np.sin(w * t)
    samples["velocity_m_s"] = amp * w * np.cos(w * t)
    seg1 = t >= 3.0
    lag = np.where(seg1, 1 - np.exp(-(t - 3.0) / tau), 0.0)
    samples["force_N"] = (500.0 + 2000.0 * lag) * samples["velocity_m_s"]
    (s,) = characterise((samples, meta)).steps
    assert s.reliable and s.current_from_A == 0.0 and s.current_to_A == 1.0
    # t10 of the current falls a tenth of a sample after the last old sample
    assert s.t10_current_s == pytest.approx(3.0 - 0.9 / 5000.0, abs=1e-6)
    assert s.response_time_s == pytest.approx(tau * math.log(10.0), rel=0.02)
    assert s.overshoot_pct < 0.5


# ----------------------------------------------------------------------- the simulated rig
def lab_session(name, **kw):
    from drivers.simrig import simulate_session
    from workbench.protocol import resolve_protocol
    return simulate_session(resolve_protocol(name), **kw)


def tared_chain():
    """The rig's measuring chain with its load cell tared (noise and quantisation kept)."""
    from drivers.signal_chain import SignalChain
    chain = SignalChain()
    return replace(chain, channels={**chain.channels,
                                    "force_N": replace(chain.channels["force_N"], offset=0.0)})


@pytest.fixture(scope="module")
def friction_rig():
    """lab-friction and lab-gas on a damper whose only low-speed hysteresis is the injected
    Coulomb friction (no MR yield at 0 A: α_a = 0; k0 = 0 makes the Spencer part a plain
    viscous damper plus its accumulator spring k1·(x − x0))."""
    from fits.spencer import parameters as spencer
    damper = replace(spencer.sim_rig_damper(), alpha_a=0.0, k0=0.0)
    effects = {"coulomb_friction": {"force_N": 40.0, "smoothing_m_s": 0.0005},
               "gas_spring": {"stiffness_N_m": 5000.0, "gas_length_m": 0.03}}
    out = {}
    for name in ("lab-friction", "lab-gas"):
        out[name] = characterise(lab_session(name, effects=effects, damper=damper, seed=3,
                                             signal_chain=tared_chain()))
    return damper, effects, out


def gas_truth(damper, effects, x):
    from fits.model.effects import EFFECTS, Signals
    eff = EFFECTS["gas_spring"]
    sig = Signals(np.zeros_like(x), x, np.zeros_like(x), np.zeros_like(x))
    return damper.k1 * (x - damper.x0) + eff.force(eff.resolve(effects["gas_spring"]), sig)


def test_sim_rig_friction_within_5_percent_of_the_injected(friction_rig):
    _, _, r = friction_rig
    f = r["lab-friction"].friction
    assert f.friction_zero_speed_N == pytest.approx(40.0, rel=0.05)
    # the lab's figure at 2 mm/s holds the viscous force too (here about 4 N)
    assert 40.0 < f.friction_N < 50.0


def test_sim_rig_gas_force_within_5_percent_of_the_truth(friction_rig):
    damper, effects, r = friction_rig
    for name in ("lab-gas", "lab-friction"):
        g = r[name].gas
        truth = gas_truth(damper, effects, g.position_m)
        truth_mid = float(gas_truth(damper, effects, np.array([g.mid_position_m]))[0])
        assert g.gas_force_mid_N == pytest.approx(-truth_mid, rel=0.05), name
        assert g.stiffness_N_m == pytest.approx(np.polyfit(g.position_m, truth, 1)[0], rel=0.05)
        assert np.max(np.abs(g.mean_force_N - truth)) < 0.05 * np.max(np.abs(truth))


def two_lag_t90(tau1, tau2):
    from scipy.optimize import brentq

    def u(t):
        return 1 - (tau1 * math.exp(-t / tau1) - tau2 * math.exp(-t / tau2)) / (tau1 - tau2)
    return brentq(lambda t: u(t) - 0.9, 1e-5, 10.0)


def test_sim_rig_step_response_t90_within_5_percent_of_the_truth():
    from fits.spencer import parameters as spencer
    tau = 0.02
    r = characterise(lab_session("lab-current-step", effects={"current_lag": {"tau_s": tau}},
                                 seed=1))
    truth = two_lag_t90(1.0 / spencer.sim_rig_damper().eta, tau)   # field: η lag, then τ
    assert len(r.steps) == 6 and all(s.reliable for s in r.steps)
    for s in r.steps:
        assert s.response_time_s == pytest.approx(truth, rel=0.05), s
    # without the injected lag only the coil's η remains: the figure tells them apart
    plain = characterise(lab_session("lab-current-step", seed=1))
    assert max(s.response_time_s for s in plain.steps) < 0.6 * truth


def test_sim_rig_temperature_tags_and_thermal_fade():
    from workbench.protocol import Protocol, Step
    p = Protocol(steps=(Step(1.0, 2.0, 0.01, duration_s=120.0, settle_s=1.0, test="thermal"),),
                 sample_rate_Hz=250.0)
    from drivers.simrig import simulate_session
    samples, meta = simulate_session(p, effects={"thermal_fade": {"fade_per_kJ": 0.01}}, seed=2)
    r = characterise((samples, meta))
    assert r.has_temperature and all(pt.temperature_C > 25.0 for pt in r.points)
    (t_reb, t_comp) = sorted(r.thermal, key=lambda t: t.direction, reverse=True)
    assert t_reb.t_max_C - t_reb.t_min_C > 3.0
    assert t_reb.fade_pct_per_K < -0.1 and t_comp.fade_pct_per_K < -0.1
    cold = simulate_session(p, seed=2)
    assert all(t.fade_pct_per_K > -0.05 for t in characterise(cold).thermal)


# --------------------------------------------------------------------------- real data
def hand_figures(path, steady):
    """An independent hand computation on one raw Quiroz file, by the evaluation rule: inside
    the importer's steady interval, the period T from the upward crossings of mid-stroke, the
    whole periods [t_s + k·T, t_s + (k+1)·T) from the first steady sample; the force at peak
    velocity is the mean force over the samples within ±5 % of the stroke of mid-stroke next to
    each crossing that falls in those periods (one direction each); the energy per cycle the
    closed trapezoid sum of F dx over each period's samples."""
    t, x_mm, v_mm_s, f = np.loadtxt(path, unpack=True)
    keep = (t >= steady[0] - 1e-6) & (t < steady[1] - 1e-6)     # (stamps to the µs)
    t, x, v, f = t[keep], x_mm[keep] * 1e-3, v_mm_s[keep] * 1e-3, f[keep]
    dt = t[1] - t[0]
    mid = 0.5 * (np.percentile(x, 1) + np.percentile(x, 99))
    ups = [i for i in range(1, len(x)) if x[i - 1] <= mid < x[i]]
    downs = [i for i in range(1, len(x)) if x[i - 1] >= mid > x[i]]
    ups = [i for k, i in enumerate(ups) if k == 0 or i - ups[k - 1] > 10]
    downs = [i for k, i in enumerate(downs) if k == 0 or i - downs[k - 1] > 10]
    t_up = [t[i - 1] + (mid - x[i - 1]) / (x[i] - x[i - 1]) * dt for i in ups]
    period = np.polyfit(np.arange(len(t_up)), t_up, 1)[0]
    n_cycles = int((t[-1] - t[0] + 1.5 * dt) // period)
    end = t[0] + n_cycles * period
    f_reb, f_comp, v_reb, energy = [], [], [], []
    for k in range(n_cycles):
        rows = np.flatnonzero((t >= t[0] + k * period - dt / 2)
                              & (t < t[0] + (k + 1) * period - dt / 2))
        xc, fc = x[rows], f[rows]
        stroke, m = xc.max() - xc.min(), 0.5 * (xc.max() + xc.min())
        xl, fl = np.append(xc, xc[0]), np.append(fc, fc[0])
        energy.append(float(np.sum(0.5 * (fl[1:] + fl[:-1]) * np.diff(xl))))
        for crossings, sign, fs, vs in ((ups, 1, f_reb, v_reb), (downs, -1, f_comp, None)):
            for i in crossings:
                if not rows[0] <= i <= rows[-1] or t[i] >= end:
                    continue
                j = i if abs(x[i] - m) <= abs(x[i - 1] - m) else i - 1
                lo = j
                while lo > 0 and abs(x[lo - 1] - m) <= 0.05 * stroke and sign * v[lo - 1] > 0:
                    lo -= 1
                hi = j
                while hi + 1 < len(x) and abs(x[hi + 1] - m) <= 0.05 * stroke \
                        and sign * v[hi + 1] > 0:
                    hi += 1
                if lo == 0 or hi == len(x) - 1:
                    continue                   # cut by the record's edge
                fs.append(f[lo:hi + 1].mean())
                if vs is not None:
                    vs.append(v[lo:hi + 1].mean())
    return np.mean(f_reb), np.mean(f_comp), np.mean(v_reb), float(np.mean(energy))


@pytest.mark.realdata
def test_quiroz_points_and_energies_match_a_hand_computation(quiroz_dir, tmp_path):
    from sessions.importers import import_files
    names = ["10mm1Hz0x5A", "2mm5Hz1A", "25mm0x25Hz1A", "5mm3Hz0A", "25mm0x1Hz0x25A"]
    s = import_files([quiroz_dir / f"{n}.txt" for n in names], tmp_path / "q",
                     columns="time_s,displacement_mm,velocity_mm_s,force_N",
                     current_from_name=True)
    r = characterise(s)
    for k, name in enumerate(names):
        seg = s.segments[k]
        tr = {x["kind"]: x for x in seg.get("transients") or []}
        offset = seg.get("time_offset_s") or 0.0
        steady = (tr["run_in"]["stop_s"] - offset if "run_in" in tr else -np.inf,
                  tr["stop"]["start_s"] - offset if "stop" in tr else np.inf)
        f_reb, f_comp, v_reb, energy = hand_figures(quiroz_dir / f"{name}.txt", steady)
        pts = {p.direction: p for p in r.points if p.segment == k}
        loop = next(lp for lp in r.loops if lp.segment == k)
        assert pts["rebound"].force_N == pytest.approx(f_reb, rel=0.01), name
        assert pts["compression"].force_N == pytest.approx(f_comp, rel=0.01), name
        assert pts["rebound"].velocity_m_s == pytest.approx(v_reb, rel=0.01), name
        assert loop.energy_J == pytest.approx(energy, rel=0.01), name


# ------------------------------------------------------------------------------- specs
SPEC = """
name = "test spec"
[[force]]
current_A = 0.0
velocity_m_s = {v:.6f}
rebound_N = {f_pass:.3f}
compression_N = {f_fail:.3f}
tolerance_pct = 5.0
[[force]]
current_A = 0.0
velocity_m_s = 2.0
rebound_N = 100.0
tolerance_N = 10.0
[quality]
fluctuation_max_pct = 5.0
"""


def test_spec_pass_fail_and_not_measured(tmp_path):
    c = 1500.0
    data = record([step(1.0, 0.01, viscous(c)), step(3.0, 0.01, viscous(c))])
    v = 0.01 * 2 * math.pi * 2.0              # between the two measured speeds
    spec = tmp_path / "s.toml"
    spec.write_text(SPEC.format(v=v, f_pass=c * v, f_fail=1.2 * c * v))
    r = characterise(data, spec=spec)
    rows = {(row.item, round(row.velocity_m_s, 4)): row for row in r.spec.rows
            if row.velocity_m_s is not None}
    assert rows["rebound force", round(v, 4)].verdict == "PASS"
    assert rows["rebound force", round(v, 4)].measured == pytest.approx(c * v, rel=0.01)
    assert rows["compression force", round(v, 4)].verdict == "FAIL"
    assert rows["rebound force", 2.0].verdict == "NOT MEASURED"
    assert r.spec.verdict == "FAIL"
    assert all(row.verdict == "PASS" for row in r.spec.rows if row.item == "fluctuation δ")
    # without the failing target: incomplete (one target not measured), never PASS
    spec.write_text(SPEC.format(v=v, f_pass=c * v, f_fail=c * v))
    assert characterise(data, spec=spec).spec.verdict == "INCOMPLETE"


@pytest.mark.parametrize("text, match", [
    ("[[force]]\ncurrent_A = 0\nvelocity_m_s = 0.1\nrebound_N = 100\n", "tolerance"),
    ("[[force]]\ncurrent_A = 0\nvelocity_m_s = 0.1\nrebound_N = nan\ntolerance_N = 5\n",
     "not a finite number"),
    ("[friction]\nmax_newtons = 55\n", "unknown key"),
    ("[[force]]\ncurrent_A = 0\nrebound_N = 100\ntolerance_N = 5\n", "lacks velocity_m_s"),
    ("colour = 'red'\n", "unknown key"),
    ("[settings]\ncompression = 'sideways'\n", "compression"),
    ("name = 'empty'\n", "no target"),
    ("[friction]\n[gas]\n", "no target"),
])
def test_bad_specs_name_the_file_and_field(tmp_path, text, match):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(SpecError, match=match) as info:
        load_spec(f)
    assert "bad.toml" in str(info.value) and "\n" not in str(info.value)


def test_an_empty_limit_table_sets_no_limit(tmp_path):
    """[friction] with no key is no friction limit (it was a KeyError on evaluation)."""
    f = tmp_path / "s.toml"
    f.write_text("[friction]\n[gas]\nmax_N = 200.0\n")
    spec = load_spec(f)
    assert spec.limits == {"gas": {"max_N": 200.0}}
    r = characterise(record([step(2.0, 0.01, viscous(1000.0))]), spec=spec)
    assert [row.item for row in r.spec.rows] == ["gas force"]


# ------------------------------------------------------------------------------ export
@pytest.fixture(scope="module")
def three_currents():
    steps = [step(f, 0.01, viscous(c), current=i, test="characteristic")
             for i, c in ((0.0, 1000.0), (0.5, 2500.0), (1.0, 4000.0)) for f in (1.0, 2.0, 4.0)]
    return characterise(record(steps))


def test_export_round_trip(three_currents, tmp_path):
    r = three_currents
    path = write_damper_table(r, tmp_path / "t.csv")
    t = read_damper_table(path)
    assert t.currents_A.tolist() == [0.0, 0.5, 1.0]
    assert t.velocity_m_s[0] < 0 < t.velocity_m_s[-1] and 0.0 in t.velocity_m_s
    for j, c in enumerate((1000.0, 2500.0, 4000.0)):
        np.testing.assert_allclose(t.force_N[:, j], c * t.velocity_m_s, rtol=2e-3, atol=1e-6)
    for curve in r.curves:
        sign = 1 if curve.direction == "rebound" else -1
        j = list(t.currents_A).index(curve.current_A)
        np.testing.assert_allclose(t.force_at(sign * curve.speed_m_s, curve.current_A),
                                   curve.force_N, rtol=1e-5)
    # interpolated in current
    assert t.force_at(0.2, 0.25)[()] == pytest.approx(0.2 * 1750.0, rel=3e-3)
    rows = (tmp_path / "p.csv")
    write_points_csv(r, rows)
    body = [line for line in rows.read_text().splitlines() if not line.startswith("#")]
    assert len(body) == 1 + len(r.points) and body[0].startswith("segment,label")
    dprs = write_property_files(r, tmp_path)
    assert [p.name for p in dprs] == ["damper_0A.dpr", "damper_0x5A.dpr", "damper_1A.dpr"]
    text = dprs[1].read_text()
    assert "[CURVE]" in text and "LENGTH  =  'mm'" in text
    curve = np.array([[float(a) for a in line.split()] for line in
                      text.split("{ vel  force }\n")[1].splitlines()])
    np.testing.assert_allclose(curve[:, 0] * 1e-3, t.velocity_m_s, rtol=1e-5, atol=1e-9)
    np.testing.assert_allclose(curve[:, 1], t.force_N[:, 1], rtol=1e-5, atol=1e-3)


def test_export_turns_a_positive_compression_rig_round(tmp_path):
    """A rig whose compression is positive velocity: the table is still extension-positive,
    so its rebound (here 3× stiffer) lands on the positive velocities."""
    def force(x, v, t):
        return np.where(v > 0, 1000.0, 3000.0) * v          # rig: v > 0 is compression
    flipped = characterise(record([step(2.0, 0.01, force)]),
                           settings={"compression": "positive_velocity"})
    assert {p.direction for p in flipped.points if p.velocity_m_s > 0} == {"compression"}
    t = read_damper_table(write_damper_table(flipped, tmp_path / "f.csv"))
    v, f = t.velocity_m_s, t.force_N[:, 0]
    np.testing.assert_allclose(f[v > 0] / v[v > 0], 3000.0, rtol=1e-2)
    np.testing.assert_allclose(f[v < 0] / v[v < 0], 1000.0, rtol=1e-2)


@pytest.mark.parametrize("body, match", [
    ("velocity_m_s,force_N@0A\n0,0\n", "line 1"),
    ("# workbench damper table, format 1\nvelocity,force_N@0A\n0,0\n1,1\n", "header"),
    ("# workbench damper table, format 1\nvelocity_m_s,force@0A\n0,0\n1,1\n", "column"),
    ("# workbench damper table, format 1\nvelocity_m_s,force_N@0A\n0,0\n-1,1\n", "increasing"),
    ("# workbench damper table, format 1\nvelocity_m_s,force_N@0A\n0,0\n1,x\n", "line 4"),
    ("# workbench damper table, format 1\nvelocity_m_s,force_N@0A\n-1,1\n1,-1\n", "rise"),
    ("# workbench damper table, format 1\nvelocity_m_s,force_N@1A,force_N@0A\n0,0,0\n1,1,1\n",
     "currents"),
])
def test_bad_damper_tables_are_refused_in_one_line(tmp_path, body, match):
    f = tmp_path / "bad.csv"
    f.write_text(body)
    with pytest.raises(DamperTableError, match=match) as info:
        read_damper_table(f)
    assert "bad.csv" in str(info.value) and "\n" not in str(info.value)


# ------------------------------------------------------------------------------ vehicle
def test_vehicle_takes_the_table_and_a_linear_table_is_the_passive_damper(tmp_path):
    from fits.characterise.export import DamperTable, save_damper_table
    from workbench.vehicle import Control, load_table_damper, paper, parse_road, simulate
    veh = paper()
    c = veh.cs_Ns_m
    v = np.array([-2.0, -0.5, 0.0, 0.5, 2.0])
    save_damper_table(DamperTable(v, np.array([0.0, 1.0]), np.column_stack([c * v, c * v])),
                      tmp_path / "lin.csv")
    damper = load_table_damper(tmp_path / "lin.csv")
    road = parse_road("bump:height=0.05,length=1,speed=10")
    passive = simulate(veh, road)
    table = simulate(veh, road, damper, Control("constant", current=0.5))
    scale = np.max(np.abs(passive.accel_m_s2))
    assert np.max(np.abs(passive.accel_m_s2 - table.accel_m_s2)) < 1e-3 * scale


def test_vehicle_table_current_and_lag(three_currents, tmp_path):
    from workbench.vehicle import Control, load_table_damper, paper, parse_road, simulate
    path = write_damper_table(three_currents, tmp_path / "t.csv")
    damper = load_table_damper(path)
    assert (damper.i_min, damper.i_max) == (0.0, 1.0)
    road = parse_road("bump:height=0.05,length=1,speed=10")
    soft = simulate(paper(), road, damper, Control("constant", current=0.0))
    hard = simulate(paper(), road, damper, Control("constant", current=1.0))
    assert np.max(np.abs(hard.damper_force_N)) > 2 * np.max(np.abs(soft.damper_force_N))
    sky = simulate(paper(), road, damper, Control("skyhook"))
    assert np.all((sky.command >= 0.0) & (sky.command <= 1.0)) and np.ptp(sky.command) > 0.5
    # the force is the table's at the link's velocity and field
    vr = soft.states[:, 12] - soft.states[:, 13]
    np.testing.assert_allclose(soft.damper_force_N, damper.force(vr, 0.0), rtol=1e-6, atol=1e-6)


# --------------------------------------------------------------------------------- CLI
@pytest.fixture(scope="module")
def lab_folder(tmp_path_factory):
    """A small simulated lab session: current steps, friction, characteristic points."""
    from drivers.simrig import simulate_session
    from sessions.store import write_session
    from workbench.protocol import Protocol, Step
    steps = [Step(0.0, 1.0, 0.01, cycles=3.0, settle_s=1.0, test="current_step"),
             Step(1.0, 1.0, 0.01, cycles=3.0, settle_s=0.0, test="current_step"),
             Step(0.0, 0.0637, 0.01, cycles=2.0, settle_s=2.0, test="friction"),
             Step(0.0, 0.0318, 0.01, cycles=2.0, settle_s=2.0, test="friction")]
    steps += [Step(i, f, 0.01, cycles=4.0, warmup_cycles=1.0, settle_s=0.5, test="characteristic")
              for i in (0.0, 1.0) for f in (1.0, 4.0)]
    samples, meta = simulate_session(Protocol(steps=tuple(steps), sample_rate_Hz=1000.0,
                                              ramp_s=1.0), seed=4)
    return write_session(tmp_path_factory.mktemp("lab") / "s", samples, meta).path


def test_cli_characterise_json_report_export(lab_folder, tmp_path, capsys):
    rc = main(["characterise", str(lab_folder), "--json", "--report", str(tmp_path / "rep"),
               "--pdf", "--export", str(tmp_path / "exp")])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert len(out["points"]) == 16 and len(out["step_response"]) == 1
    assert out["friction"]["friction_N"] > 0 and out["summary"]["dynamic_range_min"] > 1
    for name in ("index.html", "characteristic.png", "loops.png", "mr.png", "report.pdf"):
        assert (tmp_path / "rep" / name).is_file(), name
    assert (tmp_path / "rep" / "report.pdf").read_bytes().startswith(b"%PDF")
    assert read_damper_table(tmp_path / "exp" / "damper_table.csv").currents_A.tolist() == [0, 1]
    # the exported table drives the ride simulator
    rc = main(["simulate", "--damper", str(tmp_path / "exp" / "damper_table.csv"), "--json",
               "--control", "skyhook"])
    runs = json.loads(capsys.readouterr().out)["runs"]
    assert rc == 0 and "F–v table" in runs[1]["info"]["damper"]


def test_cli_spec_failure_is_exit_1_and_bad_input_exit_2(lab_folder, tmp_path, capsys):
    spec = tmp_path / "s.toml"
    spec.write_text("name = 'tight'\n[friction]\nmax_N = 1.0\n")
    assert main(["characterise", str(lab_folder), "--spec", str(spec)]) == 1
    assert "FAIL" in capsys.readouterr().out
    spec.write_text("[friction]\nmax_N = -1\n")
    assert main(["characterise", str(lab_folder), "--spec", str(spec)]) == 2
    assert main(["characterise", str(lab_folder), "--report", str(lab_folder / "r")]) == 2
    assert "session folder" in capsys.readouterr().err
    assert main(["characterise", str(tmp_path / "nothing")]) == 2
    assert main(["characterise", str(lab_folder), "--window-fraction", "0.9"]) == 2
    bad = tmp_path / "bad.csv"
    bad.write_text("not a table\n")
    assert main(["simulate", "--damper", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("workbench simulate: error: --damper:") and len(err) >= 1


def test_characterise_path_is_one_flat_row(lab_folder):
    row = characterise_path(str(lab_folder), {"window_fraction": 0.05})
    assert row["n_points"] == 16
    assert all(v is None or isinstance(v, (int, float, str)) for v in row.values())
    assert row["response_time_max_s"] > 0.0 and row["friction_N"] > 0.0


def test_random_strokes_and_short_steps_are_left_out_with_a_note():
    samples, meta = record([step(2.0, 0.01, viscous(1000.0)), step(2.0, 0.01, viscous(1000.0))])
    meta["segments"][1]["excitation"] = "random"
    r = characterise((samples, meta))
    assert {p.segment for p in r.points} == {0}
    assert any("random stroke" in n for n in r.notes)
    short = characterise(record([step(2.0, 0.01, viscous(1000.0), cycles=2, warmup_cycles=2)]))
    assert not short.points and any("no full cycle left" in n for n in short.notes)


def test_the_report_lists_only_files_it_wrote(tmp_path):
    """No figure and no table row: no PDF (matplotlib writes none), so none is listed, and an
    earlier report's PDF in the folder does not pass for this one's."""
    from fits.characterise.report import write_report

    short = characterise(record([step(2.0, 0.01, viscous(1000.0), cycles=2, warmup_cycles=2)]))
    (tmp_path / "report.pdf").write_bytes(b"%PDF- an earlier report")
    files = write_report(short, tmp_path, pdf=True)
    assert [p.name for p in files] == ["index.html"] and files[0].is_file()
    assert not (tmp_path / "report.pdf").exists()


def test_a_friction_limit_not_measured_names_the_sessions_own_low_speed(tmp_path):
    """The condition of a friction row with no friction stroke is the low speed the session
    was characterised with, not a fixed 5 mm/s."""
    f = tmp_path / "s.toml"
    f.write_text("[settings]\nlow_speed_m_s = 0.008\n[friction]\nmax_N = 50.0\n")
    r = characterise(record([step(2.0, 0.01, viscous(1000.0))]), spec=load_spec(f))
    (row,) = [row for row in r.spec.rows if row.item == "friction"]
    assert row.condition == "below 8 mm/s" and row.verdict == "NOT MEASURED"


def test_report_cells_are_escaped_for_html_only():
    """The PDF's tables are drawn text: an apostrophe in a note stays one (it showed as
    &#x27;)."""
    from fits.characterise.report import _f, cell_text

    note = "fluctuation > 15 % on the operator's step"
    assert cell_text(note) == note
    assert _f(note) == "fluctuation &gt; 15 % on the operator&#x27;s step"
    assert cell_text(None) == cell_text(math.nan) == "–" and cell_text(1234.5678) == "1235"
