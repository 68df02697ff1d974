"""The Spencer model: closed-form limits, unit conversion, accuracy against Radau, robustness."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fits.spencer import parameters as spencer
from fits.spencer.parameters import CurrentTable, SpencerLevel
from fits.spencer.reference import simulate_scipy

pytestmark = pytest.mark.xdist_group("spencer")


def sine_stroke(freq_Hz=2.5, amp_m=0.015, fs_Hz=2000.0, duration_s=10.0):
    t = np.arange(0.0, duration_s, 1.0 / fs_Hz)
    w = 2 * np.pi * freq_Hz
    return t, amp_m * np.sin(w * t), amp_m * w * np.cos(w * t), (
        lambda s: amp_m * np.sin(w * s)), (lambda s: amp_m * w * np.cos(w * s))


def test_alpha_zero_is_linear_viscoelastic_closed_form():
    lev = SpencerLevel(alpha=0.0, c0=2100.0, c1=28300.0, k0=4690.0, k1=500.0, x0=0.02,
                       beta=3.63e6, gamma=3.63e6, A=301.0)
    t, x, v, *_ = sine_stroke(freq_Hz=1.5, amp_m=0.01, duration_s=4.0)
    res = spencer.simulate(t, x, v, 0.0, lev)
    w = 2 * np.pi * 1.5
    H = (lev.k0 + 1j * w * lev.c0) / (lev.k0 + 1j * w * (lev.c0 + lev.c1))
    tau = (lev.c0 + lev.c1) / lev.k0
    y_p = lambda s: 0.01 * abs(H) * np.sin(w * s + np.angle(H))
    y = y_p(t) - y_p(0.0) * np.exp(-t / tau)          # starts at rest: y(0) = x(0) = 0
    ydot = (lev.c0 * v + lev.k0 * (x - y)) / (lev.c0 + lev.c1)
    force = lev.c1 * ydot + lev.k1 * (x - lev.x0)
    assert np.max(np.abs(res.force_N - force)) < 1e-5 * np.ptp(force)
    assert np.max(np.abs(res.y_m - y)) < 1e-8


def test_steady_sliding_drives_z_to_its_bound():
    lev = SpencerLevel(alpha=5e4, c0=2000.0, c1=3e4, k0=0.0, k1=0.0, x0=0.0,
                       beta=2e6, gamma=1e6, A=120.0, n=2.0)
    t = np.linspace(0.0, 0.5, 5001)
    v = np.full_like(t, 0.3)
    res = spencer.simulate(t, 0.3 * t, v, 0.0, lev)
    assert res.z_m[-1] == pytest.approx(spencer.steady_z(lev), rel=1e-6)
    res_back = spencer.simulate(t, -0.3 * t, -v, 0.0, lev)
    assert res_back.z_m[-1] == pytest.approx(-spencer.steady_z(lev), rel=1e-6)


@pytest.mark.parametrize("n", [1.0, 2.0, 3.0])
def test_steady_z_for_other_exponents(n):
    lev = SpencerLevel(alpha=1e3, c0=2000.0, c1=3e4, k0=0.0, k1=0.0, x0=0.0,
                       beta=2e2 ** n, gamma=1e2 ** n, A=50.0, n=n)
    t = np.linspace(0.0, 1.0, 2001)
    res = spencer.simulate(t, 0.2 * t, np.full_like(t, 0.2), 0.0, lev)
    assert res.z_m[-1] == pytest.approx(spencer.steady_z(lev), rel=1e-5)


def test_cm_units_round_trip_and_known_values():
    lev = spencer.paper_table2().at(0.4)
    assert lev.alpha == pytest.approx(86665.0)
    assert lev.c1 == pytest.approx(2062650.0)
    assert lev.beta == pytest.approx(119842.0 * 1e4)       # cm^-2 → m^-2
    back = SpencerLevel.from_cm_units(**lev.to_cm_units())
    for name in spencer.LEVEL_PARAM_NAMES:
        assert getattr(back, name) == pytest.approx(getattr(lev, name), rel=1e-12)
    s97 = spencer.spencer_1997()
    assert s97.x0 == pytest.approx(0.143)
    assert s97.at(1.0).alpha == pytest.approx((140 + 695) * 100.0)


@given(st.floats(0.5, 4.0))
@settings(max_examples=20, deadline=None)
def test_cm_round_trip_any_exponent(n):
    lev = SpencerLevel(alpha=1.0, c0=2.0, c1=3.0, k0=4.0, k1=5.0, x0=0.06, beta=7.0,
                       gamma=8.0, A=9.0, n=n)
    back = SpencerLevel.from_cm_units(**lev.to_cm_units())
    assert back.beta == pytest.approx(lev.beta) and back.gamma == pytest.approx(lev.gamma)


@pytest.mark.parametrize("case", ["spencer97-0V", "spencer97-2.25V", "paper-table2"])
def test_kernel_matches_radau_within_0p2_percent_of_peak(case):
    params, u = {"spencer97-0V": (spencer.spencer_1997(), 0.0),
                 "spencer97-2.25V": (spencer.spencer_1997(), 2.25),
                 "paper-table2": (spencer.paper_table2(), 0.4)}[case]
    # 2 s: the start from rest and 4 steady cycles (the 10 s run is `benchmarks spencer`)
    t, x, v, xf, vf = sine_stroke(duration_s=2.0)
    level = params.at(u)
    ref = simulate_scipy(t, xf, vf, level, method="Radau", rtol=1e-9, atol=1e-12)
    for mode in ({}, spencer.SIMULATION_MODE):      # fit mode, simulation mode
        got = spencer.simulate(t, x, v, u, level, **mode).force_N
        err = np.max(np.abs(got - ref)) / np.max(np.abs(ref))
        assert err <= 0.002, mode                     # the limit
        # our own, tighter claim; steps that skip the kink of |ẋ − ẏ| at reversals give 1.7e-3
        assert err <= 5e-4, mode


def test_spencer_1997_force_magnitudes_match_the_literature():
    t, x, v, *_ = sine_stroke(duration_s=3.0)
    s97 = spencer.spencer_1997()
    f0 = spencer.simulate(t, x, v, 0.0, s97).force_N[t > 1.0]
    f225 = spencer.simulate(t, x, v, 2.25, s97, field0=2.25).force_N[t > 1.0]
    # REFERENCE §2: about ±0.5 kN at 0 V and ±1.6 kN at 2.25 V (x0 offsets the mean).
    assert 0.4e3 < np.ptp(f0) / 2 < 0.65e3
    assert 1.4e3 < np.ptp(f225) / 2 < 1.9e3


def test_field_lag_follows_first_order_response():
    t = np.linspace(0.0, 0.1, 1001)
    cmd = np.where(t > 0.02, 2.0, 0.0)
    u = spencer.field_from_command(t, cmd, eta=190.0, u0=0.0)
    late = t > 0.03
    expected = 2.0 * (1 - np.exp(-190.0 * (t[late] - 0.02)))
    assert np.max(np.abs(u[late] - expected)) < 0.02   # command ramps over one sample


def test_current_table_interpolates_and_holds_ends():
    a, b = spencer.sim_rig_damper().at(0.0), spencer.sim_rig_damper().at(1.0)
    table = CurrentTable.from_levels({0.0: a, 1.0: b})
    assert table.at(0.5).alpha == pytest.approx(0.5 * (a.alpha + b.alpha))
    assert table.at(2.0).alpha == pytest.approx(b.alpha)          # held, not extrapolated
    assert spencer.sim_rig_damper().table().at(2.0).alpha == pytest.approx(
        spencer.sim_rig_damper().at(2.0).alpha)                    # linear law extrapolates


def test_chunked_simulation_equals_whole_record():
    t, x, v, *_ = sine_stroke(duration_s=2.0)
    p = spencer.sim_rig_damper()
    cmd = np.where(t < 1.0, 0.2, 0.8)
    whole = spencer.simulate(t, x, v, cmd, p)
    first = spencer.simulate(t[:2001], x[:2001], v[:2001], cmd[:2001], p)
    y, z, u = first.final_state
    second = spencer.simulate(t[2000:], x[2000:], v[2000:], cmd[2000:], p, state0=(y, z), field0=u)
    joined = np.concatenate([first.force_N, second.force_N[1:]])
    assert np.max(np.abs(joined - whole.force_N)) < 1e-6 * np.ptp(whole.force_N)


def test_bad_inputs_are_refused():
    with pytest.raises(ValueError):
        spencer.simulate([0.0, 0.0], [0, 0], [0, 0], 0.0, spencer.paper_table2())
    with pytest.raises(ValueError):
        spencer.preset("nope")


BOUNDED = dict(alpha=st.floats(0, 1e7), c0=st.floats(10, 1e7), c1=st.floats(10, 1e8),
               k0=st.floats(0, 1e7), k1=st.floats(0, 1e5), x0=st.floats(-0.2, 0.2),
               beta=st.floats(0, 1e12), gamma=st.floats(0, 1e12), A=st.floats(0.1, 1e4),
               n=st.floats(1.0, 4.0))


@given(st.builds(SpencerLevel, **BOUNDED), st.floats(0.005, 0.05), st.floats(0.5, 8.0))
@settings(max_examples=60, deadline=None)
def test_never_returns_non_finite_inside_bounds(level, amp_m, freq_Hz):
    t, x, v, *_ = sine_stroke(freq_Hz=freq_Hz, amp_m=amp_m, fs_Hz=1000.0, duration_s=0.6)
    for steps in (1.0, 8.0):
        res = spencer.simulate(t, x, v, 0.0, level, max_step_samples=steps)
        assert np.all(np.isfinite(res.force_N)) and np.all(np.isfinite(res.z_m))


def test_z_stays_inside_its_invariant_bound_when_linearisation_at_zero_is_blind():
    # n > 1: ∂ż/∂z vanishes at z = 0, so an unguarded linearly implicit step from rest
    # overshoots (this set reached |z| ≈ 40 m and then stalled the integrator).
    level = SpencerLevel(alpha=80004.5, c0=1e7, c1=1.1035e7, k0=1.448e6, k1=9.28e4,
                         x0=-0.087, beta=5.4999e10, gamma=5.9548e11, A=8811.18, n=1.5477)
    t, x, v, *_ = sine_stroke(freq_Hz=3.86, amp_m=0.05, fs_Hz=1000.0, duration_s=0.2)
    for steps in (1.0, 8.0):
        res = spencer.simulate(t, x, v, 0.0, level, max_step_samples=steps)
        assert np.max(np.abs(res.z_m)) <= spencer.steady_z(level) * (1 + 1e-9)
        assert np.all(np.isfinite(res.force_N))
