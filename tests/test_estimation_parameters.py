"""The one vocabulary of fitted numbers (fits/estimation/parameters.py) and the fit's use of it."""
from __future__ import annotations

import math

import numpy as np
import pytest

from fits.estimation.parameters import FreeParam, positive, to_lmfit, values_of
from fits.estimation.problem import Block, Problem
from fits.model.effects import EFFECTS


def test_log_and_linear_coordinates_round_trip_and_clip():
    c0 = positive("c0", 2000.0)
    assert c0.to_q(2000.0) == math.log(2000.0)
    assert c0.q_bounds == (math.log(2000.0) - 14.0, math.log(2000.0) + 14.0)
    assert c0.from_q(c0.to_q(0.01)) == pytest.approx(0.01)
    assert c0.from_q(c0.to_q(1e-3)) == pytest.approx(2000.0 * math.exp(-14.0))   # clipped
    assert c0.to_q(-1.0) == 0.0 and c0.to_q(math.nan) == 0.0        # not positive: q = 0
    assert c0.stderr_si(2000.0, 0.01) == pytest.approx(20.0)          # δ(e^q) ≈ e^q·δq
    k1 = FreeParam("k1", -500.0, 5000.0, False, 100.0, "N/m")
    assert k1.to_q(1e6) == 50.0 and k1.to_q(-1e6) == -5.0             # clipped to the bounds
    assert k1.stderr_si(0.0, 0.5) == 50.0
    gap = FreeParam("free_play__gap_m", 0.0, 2e-3, False, unit="m")
    assert gap.label == "free_play.gap_m" and not gap.is_state
    assert FreeParam("state__z0", -1, 1, False).is_state
    free = [c0, k1, gap]
    pars = to_lmfit(free, {"c0": 1500.0, "k1": 250.0, "free_play__gap_m": 1e-4})
    assert pars["c0"].min == c0.q_bounds[0] and pars["k1"].value == 2.5
    assert values_of(free, pars) == pytest.approx({"c0": 1500.0, "k1": 250.0,
                                                   "free_play__gap_m": 1e-4})


def two_block_problem(effects=None) -> Problem:
    t = np.arange(200) / 100.0
    blk = Block(t, 0.01 * np.sin(t), 0.01 * np.cos(t), np.full(t.size, 0.5), np.zeros(t.size),
                np.ones(t.size, bool), np.arange(t.size))
    return Problem([blk, blk], "per_level", force_scale=400.0, x_scale=0.01,
                   effects=effects or {})


def test_the_fit_decodes_what_it_encodes():
    prob = two_block_problem({"fluid_inertia": EFFECTS["fluid_inertia"]})
    start = {"alpha": 5e4, "c0": 2e3, "c1": 3e4, "k0": 4e3, "beta": 3e6, "gamma": 3e6,
             "k1": 600.0, "x0": 0.012, "fluid_inertia__mass_kg": 7.5}
    pars = prob.make_params(start)
    assert list(pars) == ["yield_N", "c0", "c1", "k0", "z_s", "beta_over_gamma", "k1", "f0",
                          "state__k0_force0", "state__z0", "state__k0_force1", "state__z1",
                          "fluid_inertia__mass_kg"]
    si = prob.si(pars)
    assert {k: si[k] for k in start if "__" not in k} == pytest.approx(
        {k: v for k, v in start.items() if "__" not in k}, rel=1e-12)
    assert si["A"] == 1.0 and si["n"] == 2.0
    assert prob.effect_values(pars) == {"fluid_inertia": pytest.approx({"mass_kg": 7.5})}
    model = prob.spencer_object(si)
    assert prob.block_state(pars, 1, model) == pytest.approx((0.0, 0.0))
    # a state is the k0 spring's force and z/z_s: 40 N on 4 kN/m is 1 cm off rest
    pars["state__k0_force1"].value = pars["state__k0_force1"].value + 40.0 / 4.0
    pars["state__z1"].value = 0.5
    z_s = (1.0 / 6e6) ** 0.5
    assert prob.block_state(pars, 1, model) == pytest.approx((0.01, 0.5 * z_s))
    # what a user reads: the offset as x0 (σ(x0) = σ(f0)/|k1|), states and effects dotted
    assert prob.label("f0") == "x0" and prob.label("state__z1") == "state.z1"
    assert prob.label("fluid_inertia__mass_kg") == "fluid_inertia.mass_kg"
    # the Bouc-Wen part in the coordinates the loop shows apart
    z_s = (1.0 / 6e6) ** 0.5
    assert prob.coordinate("yield_N").from_q(pars["yield_N"].value) == pytest.approx(5e4 * z_s)
    assert pars["beta_over_gamma"].value == pytest.approx(0.0)       # ln(β/γ)
    assert prob.stderr_per_q("f0", pars["f0"].value, si["k1"]) == pytest.approx(400.0 / 600.0)
    assert prob.stderr_per_q("c0", pars["c0"].value, si["k1"]) == pytest.approx(2e3)
    assert prob.stderr_per_q("k1", pars["k1"].value, si["k1"]) == pytest.approx(400.0 / 0.01)


def test_the_current_laws_standard_errors_carry_the_ends_correlation():
    """A global fit fits α, c0 and c1 at the lowest and highest current; the law's intercept
    and slope (what `spencer_object` reports) get their standard errors from the covariance of
    the fitted ends (`model_errors`): the spread of intercept and slope over correlated draws
    of the ends matches, and ignoring the correlation would not."""
    prob = Problem([], "global", 1.0, 1.0, i_lo=0.25, i_hi=1.25)
    pars = prob.make_params({"alpha_lo": 5e4, "alpha_hi": 2e5, "c0_lo": 100.0, "c0_hi": 300.0,
                             "c1_lo": 1e4, "c1_hi": 3e4, "k0": 1e3, "beta": 1e6,
                             "gamma": 1e6, "k1": 10.0})
    names = list(pars)
    j = [names.index("c0_lo"), names.index("c0_hi")]
    sd, rho = np.array([0.1, 0.04]), 0.8        # 10 N and 12 N at 100 and 300 N·s/m
    cov = np.zeros((len(names), len(names)))
    cov[np.ix_(j, j)] = np.array([[1.0, rho], [rho, 1.0]]) * np.outer(sd, sd)
    rng = np.random.default_rng(3)
    q0 = np.array([pars[k].value for k in names])
    laws = [prob.spencer_object(prob.si(dict(zip(names, q))))
            for q in rng.multivariate_normal(q0, cov, size=4000)]
    intercept = np.array([law.c0a for law in laws])
    slope = np.array([law.c0b for law in laws])
    got, _ = prob.model_errors(pars, cov, names)
    assert got["c0a"] == pytest.approx(intercept.std(), rel=0.05)
    assert got["c0b"] == pytest.approx(slope.std(), rel=0.05)
    plain, _ = prob.model_errors(pars, cov * np.eye(len(names)), names)
    assert abs(plain["c0b"] - slope.std()) > 0.3 * slope.std()


def test_alpha_beta_and_gamma_get_standard_errors_from_the_fitted_coordinates():
    """α, β, γ are fitted as the yield force α·z_s, z_s and ln(β/γ); their
    standard errors and correlations (`model_errors`) match the spread of α, β, γ over
    correlated draws of the coordinates."""
    prob = two_block_problem()
    start = {"alpha": 5e4, "c0": 2e3, "c1": 3e4, "k0": 4e3, "beta": 2e6, "gamma": 6e6,
             "k1": 600.0, "x0": 0.012}
    pars = prob.make_params(start)
    names = list(pars)
    j = [names.index(k) for k in ("yield_N", "z_s", "beta_over_gamma")]
    sd = np.array([0.02, 0.05, 0.03])
    corr = np.array([[1.0, 0.6, -0.3], [0.6, 1.0, 0.2], [-0.3, 0.2, 1.0]])
    cov = np.zeros((len(names), len(names)))
    cov[np.ix_(j, j)] = corr * np.outer(sd, sd)
    stderr, correlations = prob.model_errors(pars, cov, names)
    rng = np.random.default_rng(5)
    q0 = np.array([pars[k].value for k in names])
    draws = []
    for q in rng.multivariate_normal(q0, cov, size=4000):
        si = prob.si(dict(zip(names, q)))
        draws.append([si["alpha"], si["beta"], si["gamma"]])
    draws = np.array(draws)
    for k, name in enumerate(("alpha", "beta", "gamma")):
        assert stderr[name] == pytest.approx(draws[:, k].std(), rel=0.08), name
    assert correlations["beta"]["gamma"] == pytest.approx(
        np.corrcoef(draws[:, 1], draws[:, 2])[0, 1], abs=0.05)
    assert prob.model_errors(pars, None, names) == ({}, {})


def test_the_knee_coordinates_round_trip_with_suffixes_and_any_a_and_n():
    """The fit and the diagnosis free the Bouc-Wen part as the yield force α·z_s, z_s and
    β/γ; `spencer_from_knee` gives α, β, γ back: per level (suffix `_L1`), for a current law
    (intercept and slope share the one z_s) and for A and n other than 1 and 2."""
    from fits.estimation.parameters import knee_of, spencer_from_knee
    fixed = {"A_L1": 301.0, "n_L1": 2.0, "A": 1.0, "n": 1.5}
    z1, r1 = knee_of(3e6, 1e6, 301.0, 2.0)
    z, r = knee_of(2e3, 5e3, 1.0, 1.5)
    assert z1 == pytest.approx((301.0 / 4e6) ** 0.5) and r1 == pytest.approx(3.0)
    knee = {"yield_N_L1": 4e4 * z1, "z_s_L1": z1, "beta_over_gamma_L1": r1, "c0_L1": 7.0,
            "yield_N_a": 1e5 * z, "yield_N_b": 2e5 * z, "z_s": z, "beta_over_gamma": r}
    back = spencer_from_knee(knee, fixed)
    assert back == pytest.approx({"alpha_L1": 4e4, "beta_L1": 3e6, "gamma_L1": 1e6,
                                  "c0_L1": 7.0, "alpha_a": 1e5, "alpha_b": 2e5,
                                  "beta": 2e3, "gamma": 5e3}, rel=1e-12)
