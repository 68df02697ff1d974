"""The composite damper model: chunked simulation equals whole-record simulation, components
add up, flat parameters round-trip."""
from __future__ import annotations

import math

import numpy as np
import pytest

from fits.model.damper import DamperModel
from fits.model.effects import EFFECTS
from fits.spencer.parameters import CurrentTable, SpencerLevel, sim_rig_damper, simulate

pytestmark = pytest.mark.xdist_group("diagnosis")

ALL_ON = {"fluid_inertia": {"mass_kg": 3.0}, "coulomb_friction": {"force_N": 30.0},
          "gas_spring": {"stiffness_N_m": 4000.0}, "asymmetric_damping": {"asymmetry": 0.04},
          "free_play": {"gap_m": 0.0003}, "current_lag": {"tau_s": 0.02, "second_tau_s": 0.01},
          "thermal_fade": {"fade_per_kJ": 0.03, "yield_fade_per_kJ": 0.01},
          "valve_asymmetry": {"viscous_asymmetry": 0.1, "yield_asymmetry": -0.05},
          "channel_skew": {"delay_s": 0.001}}


def record(seconds=8.0, fs=1000.0):
    t = np.arange(int(seconds * fs)) / fs
    w = 2 * np.pi * np.where(t < seconds / 2, 1.0, 3.0)
    ph = np.cumsum(w) / fs
    x = 0.01 * np.sin(ph)
    v = 0.01 * w * np.cos(ph)
    a = -0.01 * w * w * np.sin(ph)
    c = np.floor(t / 1.5) % 2 * 0.8         # current steps every 1.5 s
    return t, x, v, c, a


def test_no_effects_equals_plain_spencer():
    t, x, v, c, a = record()
    out, _ = DamperModel(sim_rig_damper()).simulate(t, x, v, c)
    ref = simulate(t, x, v, c, sim_rig_damper()).force_N
    # without effects the model's loop takes the same `advance_c` steps as `simulate`
    np.testing.assert_array_equal(out.force_N, ref)


@pytest.mark.parametrize("effects", [ALL_ON, {**ALL_ON, "series_compliance": {"compliance_m_N": 3e-7}},
                                     {"thermal_fade": {"fade_per_kJ": 0.05}},
                                     {"free_play": {"gap_m": 0.001}, "current_lag": {"tau_s": 0.05}}],
                         ids=["all", "all+series", "fade", "play+lag"])
def test_chunked_equals_whole(effects):
    t, x, v, c, a = record()
    model = DamperModel(sim_rig_damper(), effects)
    whole, _ = model.simulate(t, x, v, c, acceleration_m_s2=a)
    rng = np.random.default_rng(1)
    cuts = np.sort(rng.choice(np.arange(1, len(t) - 1), 12, replace=False))
    state, parts, comps = None, [], {k: [] for k in whole.components}
    for lo, hi in zip(np.r_[0, cuts], np.r_[cuts, len(t)]):
        out, state = model.simulate(t[lo:hi], x[lo:hi], v[lo:hi], c[lo:hi],
                                    acceleration_m_s2=a[lo:hi], state=state)
        parts.append(out.force_N)
        for k in comps:
            comps[k].append(out.components[k])
    np.testing.assert_allclose(np.concatenate(parts), whole.force_N, rtol=0, atol=1e-9)
    for k in comps:
        np.testing.assert_allclose(np.concatenate(comps[k]), whole.components[k], atol=1e-9)


def test_components_sum_to_force_and_name_every_part():
    t, x, v, c, a = record()
    out, _ = DamperModel(sim_rig_damper(), ALL_ON).simulate(t, x, v, c, acceleration_m_s2=a)
    assert set(out.components) == {"spencer", *ALL_ON}
    np.testing.assert_allclose(sum(out.components.values()), out.force_N, atol=1e-8)
    np.testing.assert_allclose(out.components["fluid_inertia"], 3.0 * a)


def test_derived_acceleration_when_not_given():
    t, x, v, c, a = record()
    m = DamperModel(sim_rig_damper(), {"fluid_inertia": {"mass_kg": 3.0}})
    out, _ = m.simulate(t, x, v, c)
    inner = (t > 0.1) & (t < t[-1] - 0.1) & (np.abs(t - t[-1] / 2) > 0.1)   # off the edges
    np.testing.assert_allclose(out.components["fluid_inertia"][inner], 3.0 * a[inner],
                               atol=0.02 * np.max(np.abs(3.0 * a)))


def test_flat_values_round_trip_and_with_values():
    m = DamperModel(sim_rig_damper(), {"gas_spring": {"stiffness_N_m": 1000.0}})
    flat = m.flat_values()
    assert flat["gas_spring__stiffness_N_m"] == 1000.0 and "alpha_a" in flat and "eta" in flat
    m2 = m.with_values({"alpha_a": 2 * flat["alpha_a"], "fluid_inertia__mass_kg": 2.0})
    assert m2.flat_values()["alpha_a"] == 2 * flat["alpha_a"]
    assert m2.effects["fluid_inertia"]["mass_kg"] == 2.0 and m.effects.keys() == {"gas_spring"}
    table = CurrentTable.from_levels({0.0: sim_rig_damper().at(0.0), 1.0: sim_rig_damper().at(1.0)})
    mt = DamperModel(table, eta=50.0)
    ft = mt.flat_values()
    assert ft["eta"] == 50.0 and "c0_L1" in ft
    mt2 = mt.with_values({"c0_L1": 123.0})
    assert mt2.spencer.rows[1, 1] == 123.0 and mt2.eta == 50.0
    lev = DamperModel(sim_rig_damper().at(0.5)).with_values({"k1": 7.0})
    assert isinstance(lev.spencer, SpencerLevel) and lev.spencer.k1 == 7.0


def test_bad_names_fail_clearly():
    with pytest.raises(KeyError, match="unknown effect"):
        DamperModel(sim_rig_damper(), {"warp_drive": {}})
    with pytest.raises(KeyError, match="has no parameter"):
        DamperModel(sim_rig_damper(), {"gas_spring": {"pressure": 1.0}})
    with pytest.raises(KeyError, match="unknown model parameter"):
        DamperModel(sim_rig_damper()).with_values({"alpah": 1.0})


def test_every_catalogue_effect_has_exactly_its_kinds_hook():
    hooks = {"force": "force", "input": "transform", "parameter": "scaling", "output": "apply",
             "series": "deflection_m"}
    for eff in EFFECTS.values():
        assert hasattr(eff, hooks[eff.kind])
        assert not any(hasattr(eff, h) for k, h in hooks.items() if k != eff.kind)


def test_copies_keep_an_eta_that_overrides_the_spencer_objects_own():
    """`without` and `with_values` used to drop an explicit η for a SpencerParams, so a series
    model's inner copy lagged the field again."""
    from fits.model.damper import DamperModel
    from fits.spencer.parameters import sim_rig_damper
    sp = sim_rig_damper()
    assert math.isfinite(sp.eta)
    m = DamperModel(sp, {"series_compliance": {"compliance_m_N": 1e-7}}, eta=math.inf)
    assert m.eta == math.inf
    assert m.without("series_compliance").eta == math.inf
    assert m.with_values({"c0a": 2.0 * sp.c0a}).eta == math.inf
    assert m.with_values({"eta": 300.0}).eta == 300.0          # the Spencer's own, set, holds
    plain = DamperModel(sp)
    assert plain.without().eta == sp.eta and plain.with_values({"eta": 250.0}).eta == 250.0


@pytest.mark.parametrize("effects, same_spencer, changed", [
    ({"coulomb_friction": {"force_N": 30.0}}, True, {"coulomb_friction__force_N": 45.0}),
    ({"channel_skew": {"delay_s": 0.001}}, True, {"channel_skew__delay_s": 0.002}),
    ({"series_compliance": {"compliance_m_N": 3e-7}}, True,
     {"series_compliance__compliance_m_N": 5e-7}),
    ({"current_lag": {"tau_s": 0.02}}, False, {"current_lag__tau_s": 0.03}),
    ({"thermal_fade": {"fade_per_kJ": 0.03}}, False, {"thermal_fade__fade_per_kJ": 0.05}),
    ({}, False, {"c0a": 2000.0}),
], ids=["force", "output", "series", "input", "parameter", "spencer"])
def test_a_memo_of_spencer_runs_gives_the_same_numbers_and_is_used_only_where_they_are(
        effects, same_spencer, changed):
    """`reuse` (fits.model.reuse): a model whose change leaves the Spencer run as it was (a
    force or output effect, a series effect's first pass) takes that run from the memo; any
    change of what Spencer sees (its numbers, an input or parameter effect) runs anew; either
    way the force is the one a plain simulation gives, to the bit."""
    from fits.model.reuse import SpencerRuns
    t, x, v, c, a = record()
    memo = SpencerRuns()
    model = DamperModel(sim_rig_damper(), effects)
    other = model.with_values(changed)
    for m in (model, other):
        plain, _ = m.simulate(t, x, v, c, acceleration_m_s2=a, components=False)
        kept, _ = m.simulate(t, x, v, c, acceleration_m_s2=a, components=False, reuse=memo)
        np.testing.assert_array_equal(kept.force_N, plain.force_N)
    assert memo.hits == (1 if same_spencer else 0)
    assert not np.array_equal(plain.force_N, DamperModel(sim_rig_damper(), effects).simulate(
        t, x, v, c, acceleration_m_s2=a, components=False)[0].force_N)
    # a kept run cannot be changed behind the memo's back
    assert memo._runs and not any(part.flags.writeable for run in memo._runs.values()
                                  for part in run if isinstance(part, np.ndarray))
    # a chunk that continues a record is never taken from (or given to) the memo
    first, state = model.simulate(t[:100], x[:100], v[:100], c[:100], acceleration_m_s2=a[:100],
                                  components=False)
    before = (memo.hits, memo.misses)
    model.simulate(t[100:], x[100:], v[100:], c[100:], acceleration_m_s2=a[100:],
                   components=False, state=state, reuse=memo)
    assert (memo.hits, memo.misses) == before


def test_a_memo_of_spencer_runs_keeps_to_its_bounds():
    from fits.model.reuse import SpencerRuns
    t, x, v, c, a = record(seconds=2.0)
    memo = SpencerRuns(max_runs=3)
    for k in range(5):
        DamperModel(sim_rig_damper()).with_values({"c0a": 1000.0 + k}).simulate(
            t, x, v, c, components=False, reuse=memo)
    assert len(memo._runs) == 3 and memo.misses == 5
    run_bytes = memo._bytes / 3
    small = SpencerRuns(max_bytes=int(1.5 * run_bytes))
    for k in range(3):
        DamperModel(sim_rig_damper()).with_values({"c0a": 1000.0 + k}).simulate(
            t, x, v, c, components=False, reuse=small)
    assert len(small._runs) == 1
    tiny = SpencerRuns(max_bytes=int(0.5 * run_bytes))
    DamperModel(sim_rig_damper()).simulate(t, x, v, c, components=False, reuse=tiny)
    assert not tiny._runs and tiny._bytes == 0         # larger than the bounds: not kept
