"""The vehicle runs a fitted damper's effects with the fitting library's laws.

Each effect: at a realistic magnitude it changes the ride the way its physics says, at zero
magnitude the ride is the plain damper's to the bit, and the link force the vehicle records is
the force `fits.model.damper.DamperModel` gives for the motion and field the vehicle recorded.
"""
from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest
from scipy import signal

from fits.model.damper import DamperModel
from fits.spencer.parameters import sim_rig_damper, steady_z
from workbench.vehicle import kernel
from workbench.vehicle.comfort import body_metrics
from workbench.vehicle.control import Control, damper_from_fit
from workbench.vehicle.model import N_BODIES, SPRUNG, UNSPRUNG, paper
from workbench.vehicle.roads import HalfSineBump, ISO8608Road
from workbench.vehicle.simulator import simulate

pytestmark = pytest.mark.xdist_group("vehicle")

S = kernel.FIT_SIGN            # library stroke = S·(xs − xu), link force = S·(library force)
BUMP = HalfSineBump(0.05, 1.0, 10.0)          # flat until 0.5 s: the lead-in
LEAD_IN_S = BUMP.start_s
SMOOTH = ISO8608Road("A", 20.0, seed=1, duration_s_=6.0)

REALISTIC = {
    "current_lag": {"tau_s": 0.01, "second_tau_s": 0.02, "third_tau_s": 0.002},
    "fluid_inertia": {"mass_kg": 5.0},
    "coulomb_friction": {"force_N": 40.0, "breakaway_N": 20.0},
    "gas_spring": {"stiffness_N_m": 2.0e4, "gas_length_m": 0.1},
    "asymmetric_damping": {"asymmetry": 0.2},
    "valve_asymmetry": {"viscous_asymmetry": 0.3, "yield_asymmetry": 0.3},
    "thermal_fade": {"fade_per_kJ": 0.1, "yield_fade_per_kJ": 0.05, "cooling_time_s": 600.0},
    "free_play": {"gap_m": 0.001},
    "series_compliance": {"compliance_m_N": 2.0e-7},
}
#: each at zero magnitude, its other parameters away from their defaults
ZERO = {
    "current_lag": {"tau_s": 0.0, "second_tau_s": 0.0, "third_tau_s": 0.0},
    "fluid_inertia": {"mass_kg": 0.0},
    "coulomb_friction": {"force_N": 0.0, "breakaway_N": 0.0, "stribeck_m_s": 0.01},
    "gas_spring": {"stiffness_N_m": 0.0, "gas_length_m": 0.2},
    "asymmetric_damping": {"asymmetry": 0.0},
    "valve_asymmetry": {"viscous_asymmetry": 0.0, "yield_asymmetry": 0.0},
    "thermal_fade": {"fade_per_kJ": 0.0, "yield_fade_per_kJ": 0.0, "cooling_time_s": 60.0},
    "free_play": {"gap_m": 0.0, "contact_compliance_m_N": 2.0e-7},
    "series_compliance": {"compliance_m_N": 0.0},
}


def fit_damper(tmp_path, effects, name="fit.json", spencer=None):
    """The simulated rig's damper (or `spencer`) as a global fit file carrying `effects`,
    loaded as the vehicle loads it."""
    s = spencer or sim_rig_damper()
    levels = [{"current_A": i, "params": s.at(i).to_dict()} for i in (0.0, 0.5, 1.0)]
    data = {"format": "damper-workbench-fit/1", "mode": "global", "levels": levels,
            "global": s.to_dict(), "eta_1_s": 100.0, "effects": effects}
    path = tmp_path / name
    path.write_text(json.dumps(data))
    return damper_from_fit(path)


def ride(damper, road=BUMP, control=None, duration_s=2.0, **kw):
    return simulate(paper(), road, damper, control or Control("constant", 0.5),
                    duration_s=duration_s, **kw)


def travel(r):
    return r.states[:, SPRUNG] - r.states[:, UNSPRUNG]


def head_aw(r):
    return body_metrics(r.accel("head"), 1000.0).a_w_m_s2


# ----------------------------------------------------------------------------- what runs


def test_every_effect_runs_but_the_recording_chains_skew(tmp_path):
    d = fit_damper(tmp_path, {**REALISTIC, "channel_skew": {"delay_s": 0.001}})
    assert set(d.effect_names) == set(REALISTIC)
    left_out = [n for n in d.notes if "left out" in n]
    assert len(left_out) == 1 and "channel_skew" in left_out[0] and "recording chain" in left_out[0]
    assert all(name in d.describe() for name in REALISTIC)
    assert d.eta_1_s == 100.0                 # the lags run as stages of their own, not folded in
    v = d.effects
    assert v[kernel.PLAY_HALF_GAP_M] == 0.0005 and v[kernel.FADE_PER_J] == 1e-4
    assert v[kernel.LAG_SECOND_TAU_S] == 0.02 and v[kernel.SERIES_COMPLIANCE_M_N] == 2e-7
    r = ride(d, control=Control("skyhook"))
    assert np.all(np.isfinite(r.accel_m_s2)) and r.info["heat_J"][-1] > 0.0


def test_zero_magnitude_is_the_plain_damper_to_the_bit(tmp_path):
    plain = ride(fit_damper(tmp_path, {}, "plain.json"), control=Control("skyhook"))
    for name, values in ZERO.items():
        d = fit_damper(tmp_path, {name: values}, f"{name}.json")
        assert d.effects is None and any("zero magnitude" in n for n in d.notes), name
        r = ride(d, control=Control("skyhook"))
        assert np.array_equal(r.accel_m_s2, plain.accel_m_s2), name


# ------------------------------------------------------------------ the ride, by the physics


def test_current_lag_runs_the_exact_four_pole_chain(tmp_path):
    road = ISO8608Road("C", 20.0, seed=3, duration_s_=2.0)
    plain = ride(fit_damper(tmp_path, {}, "plain.json"), road, Control("skyhook-onoff"),
                 substeps=1)
    lag = REALISTIC["current_lag"]
    r = ride(fit_damper(tmp_path, {"current_lag": lag}), road, Control("skyhook-onoff"),
             substeps=1)
    # the field is the chain 1/((τ1 s + 1)(τ2 s + 1)(τ3 s + 1)(s/η + 1)) driven by the command
    # held over each step (the command recorded at sample k acts from k − 1 to k)
    den = [0.01, 1.0]
    for tau in (lag["tau_s"], lag["second_tau_s"], lag["third_tau_s"]):
        den = np.polymul(den, [tau, 1.0])
    system = signal.cont2discrete(signal.tf2ss([1.0], den), r.dt_s, method="zoh")
    c = r.command
    _, exact, _ = signal.dlsim(system[:4] + (r.dt_s,), c[1:] - c[0])
    assert np.abs(r.field[:-1] - (exact[:, 0] + c[0])).max() < 1e-9
    # slower than η alone: the field trails the switching command further
    assert np.mean(np.abs(r.command - r.field)) > 1.5 * np.mean(np.abs(plain.command - plain.field))


def test_friction_makes_a_smooth_road_harsh(tmp_path):
    plain = ride(fit_damper(tmp_path, {}, "plain.json"), SMOOTH, Control("constant", 0.0),
                 duration_s=6.0)
    r = ride(fit_damper(tmp_path, {"coulomb_friction": REALISTIC["coulomb_friction"]}), SMOOTH,
             Control("constant", 0.0), duration_s=6.0)
    assert head_aw(r) > 1.08 * head_aw(plain)        # 0.282 → 0.327 m/s²


def test_fluid_inertia_adds_mass_to_the_wheel(tmp_path):
    plain = ride(fit_damper(tmp_path, {}, "plain.json"), SMOOTH, Control("constant", 0.0),
                 duration_s=6.0)
    r = ride(fit_damper(tmp_path, {"fluid_inertia": REALISTIC["fluid_inertia"]}), SMOOTH,
             Control("constant", 0.0), duration_s=6.0)
    # an inertance between the bodies: the wheel, 45 kg, moves as if heavier

    def rms(a):
        return np.sqrt(np.mean(a ** 2))
    assert rms(r.accel("unsprung")) < 0.97 * rms(plain.accel("unsprung"))   # 2.72 → 2.60


def test_gas_spring_stiffens_compression_only(tmp_path):
    plain = travel(ride(fit_damper(tmp_path, {}, "plain.json")))
    gas = travel(ride(fit_damper(tmp_path, {"gas_spring": REALISTIC["gas_spring"]})))
    # compression (xs − xu < 0) compresses the gas: 41.8 → 37.2 mm; extension barely changes
    assert -gas.min() < 0.93 * -plain.min()
    assert abs(gas.max() / plain.max() - 1.0) < 0.06


@pytest.mark.parametrize("effect, stronger", [("asymmetric_damping", "compression"),
                                              ("valve_asymmetry", "rebound")])
def test_asymmetries_favour_one_stroke(tmp_path, effect, stronger):
    """Positive asymmetries of the catalogue: the output one strengthens compression
    (F + r·|F|, compression positive), the valves pass compression's flow more easily."""
    plain = ride(fit_damper(tmp_path, {}, "plain.json")).damper_force_N
    f = ride(fit_damper(tmp_path, {effect: REALISTIC[effect]})).damper_force_N
    rebound = f.max() / plain.max()                    # tension: the link extending
    compression = f.min() / plain.min()                # the link pushing the bodies apart
    if stronger == "compression":
        assert compression > 1.05 and rebound < 0.95
    else:
        assert rebound > 1.05 and compression < 0.95


def test_thermal_fade_weakens_the_damper_as_it_heats(tmp_path):
    road = ISO8608Road("D", 20.0, seed=1, duration_s_=10.0)
    plain = ride(fit_damper(tmp_path, {}, "plain.json"), road, duration_s=10.0)
    r = ride(fit_damper(tmp_path, {"thermal_fade": REALISTIC["thermal_fade"]}), road,
             duration_s=10.0)
    heat = r.info["heat_J"]
    assert heat[-1] > 2000.0 and heat[-1] > heat[len(heat) // 2] > 0.0

    def late(x):
        return np.sqrt(np.mean(x[-2000:] ** 2))
    assert late(r.damper_force_N) < 0.93 * late(plain.damper_force_N)     # 1129 → 960 N
    assert late(travel(r)) > 1.03 * late(travel(plain))


@pytest.mark.parametrize("compliance", [0.0, 2.0e-7])
def test_free_play_passes_no_force_through_the_open_gap(tmp_path, compliance):
    play = {"gap_m": 0.001, "contact_compliance_m_N": compliance}
    plain = ride(fit_damper(tmp_path, {}, "plain.json"), SMOOTH, Control("constant", 1.0),
                 duration_s=6.0)
    d = fit_damper(tmp_path, {"free_play": play})
    r = ride(d, SMOOTH, Control("constant", 1.0), duration_s=6.0)
    # the link force about static equilibrium plus the mount's preload at rest is the force
    # through the mount: exactly zero while the gap is open
    s = sim_rig_damper()
    k1, x0, half_gap = s.k1, S * s.x0, 0.5 * play["gap_m"]     # x0 in the link's frame
    side = np.sign(-k1 * x0)                   # the gas presses the piston to this end
    preload = k1 * (-side * half_gap - x0) / (1.0 + k1 * compliance)
    through = r.damper_force_N + preload
    through_plain = plain.damper_force_N + preload
    assert np.mean(np.abs(through) < 1e-9) > 0.2
    assert not np.any(np.abs(through_plain) < 1e-9)
    assert head_aw(r) < 0.9 * head_aw(plain)           # 0.80 → 0.66 m/s²


def test_a_preload_too_weak_to_hold_the_piston_leaves_the_gap_open_at_rest(tmp_path):
    s = replace(sim_rig_damper(), x0=2e-4)     # k1·x0 = 0.1 N, less than k1·(half gap) 0.25 N
    d = fit_damper(tmp_path, {"free_play": {"gap_m": 0.001}}, spencer=s)
    r = ride(d, substeps=1)
    xr, f = travel(r), r.damper_force_N
    # the piston rests where the gas force vanishes, x0 (S·x0 in the link's frame): no force
    # passes until the rod has crossed the gap's rest on the side the bump takes it
    first = int(np.argmax(f != 0.0))
    assert first > 0 and np.all(f[:first] == 0.0)
    gap_left = np.abs(xr[first - 1:first + 1] - S * s.x0) - 0.0005
    assert gap_left[0] < 0.0 <= gap_left[1]


def test_series_compliance_softens_the_locked_damper(tmp_path):
    control = Control("constant", 1.0)
    plain = ride(fit_damper(tmp_path, {}, "plain.json"), SMOOTH, control, duration_s=6.0)
    r = ride(fit_damper(tmp_path, {"series_compliance": REALISTIC["series_compliance"]}),
             SMOOTH, control, duration_s=6.0)
    assert head_aw(r) < 0.99 * head_aw(plain)          # 0.798 → 0.781 m/s²
    # one Newton iteration stays close to three: the damper's stroke moves with the end force
    # by C, and z's pre-yield stiffness (≈ α·A) in the slope keeps the iteration converging
    a3 = ride(fit_damper(tmp_path, {"series_compliance": REALISTIC["series_compliance"]}),
              n_iter=3).accel_m_s2
    a1 = ride(fit_damper(tmp_path, {"series_compliance": REALISTIC["series_compliance"]}),
              n_iter=1).accel_m_s2
    assert np.abs(a1 - a3).max() < 0.02 * np.abs(a3).max()


# ----------------------------------------------------- the strong check: the library's force


def recorded_motion(r):
    """The library's stroke, velocity and acceleration from the vehicle's record."""
    xr = travel(r)
    vr = r.states[:, N_BODIES + SPRUNG] - r.states[:, N_BODIES + UNSPRUNG]
    ar = r.accel("sprung") - r.accel("unsprung")
    return S * xr, S * vr, S * ar


def library_link_force(r, effects, x=None, v=None, at_rest_s=LEAD_IN_S - 0.01):
    """`DamperModel`'s force on the vehicle's recorded motion and field, as a link force about
    its force at rest at `at_rest_s` (the preload is carried statically). The field is the
    vehicle's own (command after every lag), so the library runs without η."""
    xs, vs, acc = recorded_motion(r)
    model = DamperModel(replace(sim_rig_damper(), eta=math.inf), effects, rtol=1e-6)
    out, _ = model.simulate(r.time_s, xs if x is None else x, vs if v is None else v, r.field,
                            acceleration_m_s2=acc, components=False)
    f = S * out.force_N
    return f - f[r.time_s <= at_rest_s][-1]


def agreement(r, f_lib):
    """RMS difference / RMS force over the ride after the lead-in (the library's compliant
    mount starts unloaded and takes the preload up within it; the vehicle starts at rest)."""
    keep = r.time_s >= LEAD_IN_S
    f = r.damper_force_N[keep]
    return float(np.sqrt(np.mean((f - f_lib[keep]) ** 2)) / np.sqrt(np.mean(f ** 2)))


#: Run at one substep per output sample, so that the library integrates over the very steps
#: the vehicle took, with its inputs linear in between as the vehicle's substep has them, and
#: three Newton iterations (one leaves 1e-4 of the RMS, the coupling's own residual). What is
#: left, 1e-7 to 2e-5 of the RMS, is the Newton residual and the valve's flow direction taken
#: from the extrapolated end velocity (the library knows it): the tolerance, 2e-4, is ten
#: times the worst and 80 times below the smallest effect checked.
STRONG = dict(substeps=1, n_iter=3, rtol=1e-6)
TOLERANCE = 2e-4


@pytest.mark.parametrize("effects", [
    {"coulomb_friction": REALISTIC["coulomb_friction"]},
    {"fluid_inertia": REALISTIC["fluid_inertia"]},
    {"gas_spring": REALISTIC["gas_spring"]},
    {"gas_spring": {"stiffness_N_m": 2.0e3, "gas_length_m": 0.012}},   # compressed to the clamp
    {"asymmetric_damping": REALISTIC["asymmetric_damping"]},
    {"valve_asymmetry": REALISTIC["valve_asymmetry"]},
    {"thermal_fade": REALISTIC["thermal_fade"]},
    {"free_play": REALISTIC["free_play"]},
    {"free_play": {"gap_m": 0.001, "contact_compliance_m_N": 2.0e-7}},
    {"coulomb_friction": REALISTIC["coulomb_friction"], "valve_asymmetry":
     REALISTIC["valve_asymmetry"], "free_play": REALISTIC["free_play"]},
], ids=["friction", "inertia", "gas", "gas-clamped", "output-asymmetry", "valves", "fade", "play",
        "compliant-play", "friction+valves+play"])
def test_the_vehicle_force_is_the_librarys(tmp_path, effects):
    r = ride(fit_damper(tmp_path, effects), control=Control("skyhook"), **STRONG)
    f_lib = library_link_force(r, effects)
    assert agreement(r, f_lib) < TOLERANCE
    # the check has teeth: the effect moves the library's force by far more than that
    assert agreement(r, library_link_force(r, {})) > 80 * TOLERANCE


def test_thermal_fade_is_the_librarys_over_a_long_rough_ride(tmp_path):
    # a bump heats the damper too little to show; a rough road puts 2 kJ into it in 6 s
    road = ISO8608Road("D", 20.0, seed=1, duration_s_=6.0)
    fade = {"thermal_fade": {"fade_per_kJ": 0.2, "yield_fade_per_kJ": 0.1, "cooling_time_s": 60.0}}
    r = ride(fit_damper(tmp_path, fade), road, Control("skyhook"), duration_s=6.0, **STRONG)
    assert agreement(r, library_link_force(r, fade, at_rest_s=0.0)) < TOLERANCE
    assert agreement(r, library_link_force(r, {}, at_rest_s=0.0)) > 0.2    # 26 % of the RMS
    slow = {"thermal_fade": dict(fade["thermal_fade"], cooling_time_s=1.0e5)}
    assert agreement(r, library_link_force(r, slow, at_rest_s=0.0)) > 20 * TOLERANCE  # cooling


def test_series_compliance_is_the_librarys_law_on_the_stroke_it_leaves(tmp_path):
    # A realistic mount (5 MN/m): the vehicle solves f = F(x − C·f, v − C·ḟ) implicitly, with ḟ
    # the backward difference over the step; the library's damper fed that stroke gives f back.
    # (DamperModel's own series pass is one fixed-point step, off by (k·C)² of the force where
    # the Bouc-Wen element is pre-yield, k ≈ α·A = 3e7 N/m: 3-5 % here, more than the effect.)
    c = REALISTIC["series_compliance"]["compliance_m_N"]
    r = ride(fit_damper(tmp_path, {"series_compliance": {"compliance_m_N": c}}),
             control=Control("skyhook"), **STRONG)
    xs, vs, _ = recorded_motion(r)
    f_lib = S * r.damper_force_N                   # the library's sign
    rate = np.diff(f_lib, prepend=f_lib[0]) / r.dt_s
    on_stroke = library_link_force(r, {}, x=xs - c * f_lib, v=vs - c * rate)
    assert agreement(r, on_stroke) < TOLERANCE
    assert agreement(r, library_link_force(r, {})) > 20 * TOLERANCE
    # and DamperModel with the effect itself, at a mount stiff enough (100 MN/m, k·C ≈ 0.3)
    # for its one pass: 2e-5 of the RMS, the effect 1.3e-3
    stiff = {"series_compliance": {"compliance_m_N": 1.0e-8}}
    r = ride(fit_damper(tmp_path, stiff, "stiff.json"), control=Control("skyhook"), **STRONG)
    assert agreement(r, library_link_force(r, stiff)) < TOLERANCE
    assert agreement(r, library_link_force(r, {})) > 5 * TOLERANCE


def test_the_vehicle_takes_a_stiff_contact_as_rigid_as_the_library_does():
    """A fitted contact stiffer than FreePlay.RIGID_M_N is rigid in the damper model; the
    vehicle runs it the same way (and a compliant one with its compliance)."""
    from fits.model.effects import FreePlay
    from workbench.vehicle.control import effect_vector
    for compliance, expected in ((0.2 * FreePlay.RIGID_M_N, 0.0), (2e-7, 2e-7)):
        vec, runs, _ = effect_vector({"free_play": {"gap_m": 3e-4,
                                                    "contact_compliance_m_N": compliance}})
        assert runs == ("free_play",)
        assert vec[kernel.PLAY_HALF_GAP_M] == 1.5e-4
        assert vec[kernel.PLAY_COMPLIANCE_M_N] == expected


def test_the_controller_asks_the_mr_part_only_for_what_friction_and_gas_leave():
    """A continuous law wants a link force; the damper's friction and gas spring give part of
    it whatever the current, so the command is the current at which the Spencer force plus
    theirs meets the want (without them in the inverse, 80 N of friction aligned with the want
    is supplied twice)."""
    from workbench.vehicle.control import effect_vector
    table = sim_rig_damper().table()
    ctrl = Control("skyhook", c_sky_Ns_m=4000.0).vector(0.0, 2.0)
    fx, _, _ = effect_vector({"coulomb_friction": {"force_N": 80.0},
                              "gas_spring": {"stiffness_N_m": 2.0e4, "gas_length_m": 0.1}})
    vs, vu, x, y = 0.3, 0.1, 0.004, 0.003                    # body faster than the wheel
    z = steady_z(sim_rig_damper().at(0.0))                    # yielding
    v = vs - vu
    p = np.empty(kernel.N_PARAMS)
    fixed = kernel._current_free_force(x, v, fx)
    assert abs(fixed) > 50.0

    def realised(current):
        kernel.interpolate_into(current, table.levels, table.rows, True, p)
        return kernel._damper_force(x, v, y, z, p) + fixed

    cmd = kernel._command(kernel.SKYHOOK, ctrl, vs, vu, x, v, y, z, table.levels, table.rows,
                          True, p, fixed)
    assert 0.0 < cmd < 2.0
    assert realised(cmd) == pytest.approx(4000.0 * vs, rel=0.02)
    plain = kernel._command(kernel.SKYHOOK, ctrl, vs, vu, x, v, y, z, table.levels,
                            table.rows, True, p, 0.0)
    assert plain > cmd and abs(realised(plain) - 4000.0 * vs) > 0.5 * abs(fixed)
