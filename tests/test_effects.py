"""The effect catalogue: each effect is neutral at zero magnitude and leaves its documented
signature in the force residual (REFERENCE §6)."""
from __future__ import annotations

import numpy as np
import pytest

from fits.model.damper import DamperModel
from fits.model.effects import EFFECTS, KINDS, EffectParam
from fits.spencer.parameters import sim_rig_damper

pytestmark = pytest.mark.xdist_group("diagnosis")

REQUIRED = ("fluid_inertia", "coulomb_friction", "gas_spring", "asymmetric_damping",
            "valve_asymmetry", "free_play", "current_lag", "thermal_fade", "series_compliance",
            "channel_skew")


def stroke(freq_hz, amp_m=0.01, seconds=3.0, current=0.5, fs=1000.0, t0=0.0):
    t = t0 + np.arange(int(seconds * fs)) / fs
    w = 2 * np.pi * freq_hz
    ph = w * (t - t0)
    return (t, amp_m * np.sin(ph), amp_m * w * np.cos(ph), np.full(t.shape, current),
            -amp_m * w * w * np.sin(ph))


def run(effects, rec):
    t, x, v, c, a = rec
    out, _ = DamperModel(sim_rig_damper(), effects).simulate(t, x, v, c, acceleration_m_s2=a)
    return out


def residual(name, params, rec):
    return run({name: params}, rec).force_N - run({}, rec).force_N


def steady(rec, seconds=1.0, fs=1000.0):
    """Drop the start-up transient."""
    k = int(seconds * fs)
    return tuple(r[k:] for r in rec)


def test_catalogue_is_complete_and_described():
    for name in REQUIRED:
        eff = EFFECTS[name]
        assert eff.name == name and eff.kind in KINDS
        assert len(eff.explanation) > 40 and len(eff.signature) > 20
        assert all(isinstance(p, EffectParam) and p.lower <= p.default <= p.upper
                   for p in eff.params)
        assert eff.magnitude in eff.magnitude_names()
        assert set(eff.magnitude_names()) <= {p.name for p in eff.params}


@pytest.mark.parametrize("name", REQUIRED)
def test_zero_magnitude_leaves_force_unchanged(name):
    rec = stroke(2.0)
    steps = list(stroke(1.0, current=0.0, seconds=1.5, t0=10.0))
    rec = tuple(np.concatenate((r, s)) for r, s in zip(rec, steps))   # includes a current step
    base = run({}, rec).force_N
    assert np.array_equal(run({name: {}}, rec).force_N, base)
    eff = EFFECTS[name]
    for magnitude in eff.magnitude_names():        # each magnitude alone acts
        bump = {magnitude: 0.5 * eff.param(magnitude).upper}
        assert np.max(np.abs(run({name: bump}, rec).force_N - base)) > 1.0


def test_fluid_inertia_is_mass_times_acceleration_and_grows_with_f_squared():
    r1, r4 = steady(stroke(1.0)), steady(stroke(4.0))
    d1 = residual("fluid_inertia", {"mass_kg": 5.0}, r1)
    d4 = residual("fluid_inertia", {"mass_kg": 5.0}, r4)
    np.testing.assert_allclose(d4, 5.0 * r4[4], atol=1e-9)
    assert np.std(d4) / np.std(d1) == pytest.approx(16.0, rel=0.02)


def test_coulomb_step_at_zero_velocity_independent_of_current():
    heights = []
    for current in (0.0, 1.0):
        rec = steady(stroke(1.0, current=current))
        d = residual("coulomb_friction", {"force_N": 40.0}, rec)
        v = rec[2]
        heights.append(np.mean(d[v > 0.01]) - np.mean(d[v < -0.01]))
        near = np.abs(v) < 0.0005
        assert np.all(np.abs(d[near]) < 40.0)       # it switches at v = 0
    assert heights == pytest.approx([80.0, 80.0], rel=0.01)


def test_sticking_seals_break_away_above_their_sliding_force_just_after_reversal():
    rec = steady(stroke(1.0, current=0.5))
    v = rec[2]
    d = residual("coulomb_friction", {"force_N": 40.0, "breakaway_N": 30.0,
                                      "stribeck_m_s": 0.004}, rec)
    fast = v > 0.03                              # sliding
    assert np.mean(d[fast]) == pytest.approx(40.0, rel=0.01)
    # a peak above the sliding force just after each reversal, never above F_c + F_b
    peak = np.argmax(d)
    assert 48.0 < d[peak] < 70.0 and 0 < v[peak] < 0.01


def test_gas_spring_depends_on_displacement_only_and_is_nonlinear():
    curves = []
    for f in (1.0, 4.0):
        rec = steady(stroke(f))
        d = residual("gas_spring", {"stiffness_N_m": 5000.0, "gas_length_m": 0.03}, rec)
        order = np.argsort(rec[1])
        curves.append(np.interp(np.linspace(-0.009, 0.009, 50), rec[1][order], d[order]))
    np.testing.assert_allclose(curves[0], curves[1], atol=0.01)          # no frequency effect
    xs = np.linspace(-0.009, 0.009, 50)
    lin = np.polyval(np.polyfit(xs, curves[0], 1), xs)
    assert np.max(np.abs(curves[0] - lin)) > 0.05 * np.ptp(curves[0])    # curved
    assert curves[0][-1] > -curves[0][0] * 1.2      # stiffens in compression


def test_asymmetric_damping_residual_is_even_in_velocity():
    rec = steady(stroke(2.0, current=1.0))
    d = residual("asymmetric_damping", {"asymmetry": 0.05}, rec)
    v = rec[2]
    fast_up, fast_down = d[v > 0.05], d[v < -0.05]
    assert np.mean(fast_up) > 10 and np.mean(fast_down) > 10            # same sign both ways
    assert np.mean(fast_up) == pytest.approx(np.mean(fast_down), rel=0.25)


def test_free_play_is_relatively_strongest_at_small_amplitude():
    rel = []
    for amp in (0.001, 0.01):
        rec = steady(stroke(1.0, amp_m=amp))
        base = run({}, rec).force_N
        d = run({"free_play": {"gap_m": 0.0005}}, rec).force_N - base
        rel.append(np.sqrt(np.mean(d ** 2)) / np.ptp(base))
    assert rel[0] > 2.0 * rel[1]
    # no force passes while the rig crosses the gap after each reversal
    rec = steady(stroke(1.0))
    f = run({"free_play": {"gap_m": 0.001}}, rec).force_N
    v = rec[2]
    rev = np.flatnonzero((v[:-1] > 0) & (v[1:] <= 0))
    assert all(np.sum(f[i:i + 150] == 0.0) > 20 for i in rev)
    assert np.mean(f == 0.0) < 0.25                     # and only there


def test_free_play_at_1kHz_is_the_same_physics_as_at_40kHz():
    # the piston is taken up between samples: the integrator must see the velocity jump where
    # it happens (taking it up at the next sample: 3.7 N RMS, 80 N max at 1 Hz; weighting the
    # sample by the engaged fraction: 34 N RMS at 4 Hz)
    model = DamperModel(sim_rig_damper(), {"free_play": {"gap_m": 0.0003}})
    for f_hz, rms_N, max_N in ((1.0, 0.5, 5.0), (4.0, 2.5, 25.0)):
        t = np.arange(0, 3.0, 1 / 40000.0)
        w = 2 * np.pi * f_hz
        x, v, c = 0.01 * np.sin(w * t + 0.37), 0.01 * w * np.cos(w * t + 0.37), np.ones(t.size)
        fine = model.simulate(t, x, v, c)[0].force_N[::40]
        coarse = model.simulate(t[::40], x[::40], v[::40], c[::40])[0].force_N
        e = (coarse - fine)[1000:]
        assert np.sqrt(np.mean(e ** 2)) < rms_N and np.max(np.abs(e)) < max_N, f_hz


def test_free_play_force_is_robust_to_lvdt_noise_and_quantisation():
    # 2 µm of noise on a 1.5 µm-LSB displacement, conditioned as every model input is
    # (signals.smoothed), moves the take-up by a fraction of a sample; through a rigid contact
    # the force then rises from zero steeply, so the sample after it moves most (5 % of the
    # loop's height at most, 0.13 % RMS)
    from sessions.signals import smoothed
    rec = steady(stroke(1.0, current=1.0))
    t, x, v, c, a = rec
    clean = run({"free_play": {"gap_m": 0.0003}}, rec).force_N
    noisy_x = np.round((x + np.random.default_rng(0).normal(0, 2e-6, len(x))) / 1.5e-6) * 1.5e-6
    f = run({"free_play": {"gap_m": 0.0003}}, (t, smoothed(t, noisy_x), v, c, a)).force_N
    ptp = np.ptp(clean)
    assert np.max(np.abs(f - clean)) < 0.07 * ptp
    assert np.sqrt(np.mean((f - clean) ** 2)) < 0.002 * ptp


def test_free_play_passes_no_force_while_the_rod_crosses_the_gap():
    # a triangle stroke at ±20 mm/s: after each reversal the force falls to zero, the contact
    # opens and the rod crosses the 0.4 mm gap in 20 ms while the free piston, pushed by
    # nothing, moves only as its own oil lets it (the Bouc-Wen and gas forces relax)
    fs, speed, gap = 10000.0, 0.02, 0.0004
    t = np.arange(int(2.0 * fs)) / fs
    period = 0.5
    phase = (t % period) / period
    x = speed * period / 2 * np.where(phase < 0.5, phase, 1.0 - phase) * 2 - 0.0025
    v = np.where(phase < 0.5, speed, -speed)
    f = run({"free_play": {"gap_m": gap}}, (t, x, v, np.full(t.shape, 1.0), np.zeros_like(t))
            ).force_N
    open_s = []
    for k in range(1, 4):                       # the top reversals after the first cycle
        window = (t > k * period + 0.25) & (t < k * period + 0.45)
        open_s.append(np.sum(window & (f == 0.0)) / fs)
    assert open_s == pytest.approx([gap / speed] * 3, rel=0.25)


def test_channel_skew_of_half_a_sample_matches_the_damper_sampled_late():
    # the recorded force is the damper's force τ earlier; at 500 Hz a 1 ms delay falls between
    # samples (linear interpolation: 5.6 N RMS, 45 N max here)
    fs, tau, w = 500.0, 0.001, 2 * np.pi * 4.0
    t = np.arange(int(3 * fs)) / fs

    def rec_at(ts):
        return (t, 0.01 * np.sin(w * ts), 0.01 * w * np.cos(w * ts), np.full(t.shape, 1.0),
                -0.01 * w * w * np.sin(w * ts))
    exact = run({}, rec_at(t - tau)).force_N
    model = run({"channel_skew": {"delay_s": tau}}, rec_at(t)).force_N
    e = (model - exact)[int(fs):]
    assert np.sqrt(np.mean(e ** 2)) < 2.5 and np.max(np.abs(e)) < 20.0


def test_current_lag_acts_only_after_current_steps():
    const = steady(stroke(2.0, current=0.5, seconds=4.0))
    assert np.max(np.abs(residual("current_lag", {"tau_s": 0.03}, const))) < 1e-6
    t, x, v, c, a = stroke(2.0, current=0.0, seconds=4.0)
    c = np.where(t >= 2.0, 1.0, 0.0)
    d = residual("current_lag", {"tau_s": 0.03}, (t, x, v, c, a))
    assert np.max(np.abs(d[t < 2.0])) == 0.0
    just_after = np.abs(d[(t >= 2.0) & (t < 2.1)]).max()
    later = np.abs(d[t > 2.6]).max()
    assert just_after > 50.0 and later < 0.05 * just_after


def test_thermal_fade_drifts_down_with_dissipated_energy():
    rec = stroke(4.0, current=1.0, seconds=30.0)
    base = run({}, rec)
    out = run({"thermal_fade": {"fade_per_kJ": 0.02}}, rec)
    t = rec[0]
    # heat climbs over the run (the conservative spring parts make it wiggle within a cycle)
    assert out.heat_J[-1] > 1000.0 and out.heat_J[t > 29][0] > 1.8 * out.heat_J[t > 15][0]
    amp = lambda f, m: np.ptp(f[m])
    early, late = (t > 1) & (t < 2), (t > 28) & (t < 29)
    ratio_early = amp(out.force_N, early) / amp(base.force_N, early)
    ratio_late = amp(out.force_N, late) / amp(base.force_N, late)
    assert ratio_early > 0.99 and ratio_late < ratio_early - 0.02
    assert np.sqrt(np.mean((out.force_N - base.force_N)[late] ** 2)) < 0.1 * np.ptp(base.force_N)


def test_channel_skew_residual_is_minus_tau_dF_dt():
    rec = steady(stroke(2.0, current=0.25))
    base = run({}, rec).force_N
    d = run({"channel_skew": {"delay_s": 0.0005}}, rec).force_N - base
    dfdt = np.gradient(base, rec[0])
    inner = slice(10, -10)
    slope = np.dot(d[inner], dfdt[inner]) / np.dot(dfdt[inner], dfdt[inner])
    assert slope == pytest.approx(-0.0005, rel=0.1)
    assert np.corrcoef(d[inner], dfdt[inner])[0, 1] < -0.9


def test_valve_asymmetry_makes_rebound_stronger_and_compression_weaker_by_the_same_force():
    rec = steady(stroke(3.0, current=1.0))
    v = rec[2]
    comp, reb = v > 0.8 * v.max(), v < 0.8 * v.min()        # ẋ > 0 compresses
    base = run({}, rec).force_N
    for part in ("viscous_asymmetry", "yield_asymmetry"):
        d = run({"valve_asymmetry": {part: 0.2}}, rec).force_N - base
        # compression force lower, rebound force more negative: a residual even in velocity
        assert np.mean(d[comp]) < -0.03 * np.mean(base[comp])
        assert np.mean(d[reb]) == pytest.approx(np.mean(d[comp]), rel=0.15)
    # the viscous part acts through c0·ẋ: small near the reversals, where ẋ vanishes
    d = run({"valve_asymmetry": {"viscous_asymmetry": 0.2}}, rec).force_N - base
    slow = np.abs(v) < 0.1 * np.max(np.abs(v))
    assert np.sqrt(np.mean(d[slow] ** 2)) < 0.5 * np.sqrt(np.mean(d[comp | reb] ** 2))


def test_thermal_fade_of_the_yield_force_recovers_as_the_damper_cools():
    hot = stroke(4.0, current=1.0, seconds=20.0)
    rest = tuple(np.full(5000, r[-1]) if k else 20.0 + np.arange(1, 5001) / 1000.0
                 for k, r in enumerate(hot))
    rest = (rest[0], rest[1], np.zeros(5000), rest[3], np.zeros(5000))
    again = stroke(4.0, current=1.0, seconds=2.0, t0=25.001)
    again = (again[0], again[1] + hot[1][-1], *again[2:])
    rec = tuple(np.concatenate(parts) for parts in zip(hot, rest, again))
    t = rec[0]
    base = run({}, rec).force_N
    late_hot, after_rest = (t > 19) & (t < 20), (t > 26) & (t < 27)
    fade = lambda f, m: np.ptp(f[m]) / np.ptp(base[m])
    slow = run({"thermal_fade": {"yield_fade_per_kJ": 0.03, "cooling_time_s": 1e5}}, rec).force_N
    quick = run({"thermal_fade": {"yield_fade_per_kJ": 0.03, "cooling_time_s": 2.0}}, rec).force_N
    assert fade(slow, late_hot) < 0.97
    assert fade(slow, after_rest) < 0.97          # no cooling to speak of: still faded
    assert fade(quick, after_rest) > fade(slow, after_rest) + 0.02   # cooled in the rest


def test_series_compliance_acts_like_a_delay_that_changes_with_stroke_and_frequency():
    def effect(freq, amp):
        rec = steady(stroke(freq, amp_m=amp, current=1.0))
        base = run({}, rec).force_N
        d = run({"series_compliance": {"compliance_m_N": 3e-7}}, rec).force_N - base
        dfdt = np.gradient(base, rec[0])
        inner = slice(10, -10)
        delay = -np.dot(d[inner], dfdt[inner]) / np.dot(dfdt[inner], dfdt[inner])
        return np.sqrt(np.mean(d ** 2)) / np.ptp(base), delay
    small, large = effect(1.0, 0.002), effect(1.0, 0.01)
    assert small[0] > 1.2 * large[0]             # relatively stronger at small strokes
    fast = effect(5.0, 0.01)
    assert large[1] > 0 and fast[1] > 0          # the force lags, like a late force channel
    assert large[1] > 1.5 * fast[1]              # ... but by no constant time


def test_free_play_with_a_compliant_contact_tends_to_the_rigid_one_and_chunks_seamlessly():
    t, x, v, c, a = stroke(2.0, amp_m=0.005, current=1.0)
    rigid = run({"free_play": {"gap_m": 3e-4}}, (t, x, v, c, a)).force_N
    ptp = np.ptp(rigid[1000:])

    def soft(compliance, rec=(t, x, v, c, a)):
        return run({"free_play": {"gap_m": 3e-4, "contact_compliance_m_N": compliance}},
                   rec).force_N
    rms = {cm: np.sqrt(np.mean((soft(cm) - rigid)[1000:] ** 2)) / ptp for cm in (1e-9, 2e-7)}
    assert rms[1e-9] < 0.002 < 0.02 < rms[2e-7], rms      # 0.09 % and 4.4 %
    # the same physics sampled 20 times finer: the stiff three-state integration holds
    t20 = np.arange(int(3.0 * 20000)) / 20000.0
    w = 2 * np.pi * 2.0
    fine = soft(2e-7, (t20, 0.005 * np.sin(w * t20), 0.005 * w * np.cos(w * t20),
                       np.ones(t20.size), None))[::20]
    assert np.sqrt(np.mean((fine - soft(2e-7))[1000:] ** 2)) < 5e-4 * ptp     # 8e-5
    model = DamperModel(sim_rig_damper(), {"free_play": {"gap_m": 3e-4,
                                                          "contact_compliance_m_N": 2e-7}})
    whole = model.simulate(t, x, v, c, components=False)[0].force_N
    first, state = model.simulate(t[:1500], x[:1500], v[:1500], c[:1500], components=False)
    second, _ = model.simulate(t[1500:], x[1500:], v[1500:], c[1500:], state=state,
                               components=False)
    assert np.array_equal(np.r_[first.force_N, second.force_N], whole)


def test_a_compliant_contact_at_800_Hz_is_the_same_physics_as_at_40_kHz():
    """Through a 5 MN/m mount the chord between samples misses the stroke by A·ω²·Δt²/8 at its
    ends (1.2 µm at 4 Hz, 10 mm, 800 Hz): 2.4 N RMS of force; the rod's bent path 0.22 N."""
    model = DamperModel(sim_rig_damper(), {"free_play": {"gap_m": 2e-4,
                                                          "contact_compliance_m_N": 2e-7}})
    t = np.arange(0, 2.0, 1 / 40000.0)
    w = 2 * np.pi * 4.0
    x, v, c = 0.01 * np.sin(w * t + 0.37), 0.01 * w * np.cos(w * t + 0.37), np.ones(t.size)
    fine = model.simulate(t, x, v, c, components=False)[0].force_N[::50]
    coarse = model.simulate(t[::50], x[::50], v[::50], c[::50], components=False)[0].force_N
    assert np.sqrt(np.mean((coarse - fine)[800:] ** 2)) < 0.5


def test_free_play_without_a_gap_is_neutral_whatever_its_contact_and_sensor_zero():
    rec = stroke(2.0)
    assert np.array_equal(run({"free_play": {"contact_compliance_m_N": 2e-7,
                                             "sensor_zero_N": 5.0}}, rec).force_N,
                          run({}, rec).force_N)


def test_free_play_reads_the_load_cells_zero_while_its_gap_is_open():
    rec = stroke(2.0, amp_m=0.005, current=1.0)
    play = {"gap_m": 3e-4, "contact_compliance_m_N": 2e-7}
    tared = run({"free_play": play}, rec)
    zeroed = run({"free_play": {**play, "sensor_zero_N": -4.9}}, rec)
    assert np.allclose(zeroed.force_N, tared.force_N - 4.9, rtol=0, atol=1e-9)
    assert np.allclose(zeroed.components["free_play"], tared.components["free_play"] - 4.9,
                       rtol=0, atol=1e-9)


@pytest.mark.parametrize("name", ["series_compliance", "free_play", "channel_skew"])
def test_a_block_starts_from_a_given_state_with_every_kind_of_effect(name):
    """The fit and the diagnosis start each block from a fitted state (y(0) − rest, z(0)):
    every effect kind takes it (a series effect's two passes included), the rest state is
    the default to the last bit, and an offset y decays with the slow mode."""
    from fits.estimation.problem import Block, simulate_block
    t, x, v, c, a = stroke(2.0, current=1.0)
    eff = EFFECTS[name]
    p = {q.name: q.default for q in eff.params}
    p[eff.magnitude] = {"series_compliance": 2e-7, "free_play": 5e-4, "channel_skew": 2e-3}[name]
    model = DamperModel(sim_rig_damper(), {name: p})
    rest, _ = model.simulate(t, x, v, c, acceleration_m_s2=a, components=False)
    same, _ = model.simulate(t, x, v, c, acceleration_m_s2=a, components=False,
                             initial_state=(0.0, 0.0))
    moved, _ = model.simulate(t, x, v, c, acceleration_m_s2=a, components=False,
                              initial_state=(0.003, 0.0))
    assert np.array_equal(rest.force_N, same.force_N)
    gap = np.abs(moved.force_N - rest.force_N)
    assert 5.0 < gap[-100:].max() < gap[:100].max()
    blk = Block(t, x, v, c, rest.force_N, np.ones(len(t), bool), np.arange(len(t)))
    fit_path = simulate_block(sim_rig_damper(), {name: p}, blk, (x[0] + 0.003, 0.0), 1e-5)
    assert np.all(np.isfinite(fit_path))
