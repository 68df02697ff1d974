"""Simulated rig: protocol → session table, determinism, block independence, signal chain."""
from __future__ import annotations

import numpy as np
import pytest

import sessions
from drivers.shaker import SliderCrank
from drivers.signal_chain import SignalChain
from drivers.simrig import SimRigEngine, simulate_session
from fits.spencer import parameters as spencer
from sessions.schema import validate_samples
from workbench.protocol import Protocol, Step, standard_protocol

pytestmark = pytest.mark.xdist_group("simrig")


def _short():
    return Protocol(steps=(Step(0.0, 2.0, 0.01, duration_s=1.0, settle_s=0.5),
                           Step(1.0, 2.0, 0.01, duration_s=1.0, settle_s=0.5)), ramp_s=0.4)


def test_standard_protocol_session_shape(tmp_path):
    samples, meta = simulate_session(standard_protocol(), seed=1)
    validate_samples(samples)
    assert len(samples) == 105_000
    s = sessions.write_session(tmp_path / "sim", samples, meta)
    assert s.fit_mask().sum() == 90_000            # settle seconds flagged, 6 s × 15 fitted
    assert len(s.segments) == 15
    seg = s.segments[14]
    assert (seg["current_A"], seg["frequency_Hz"], seg["amplitude_m"]) == (1.0, 4.0, 0.01)
    # the damper works harder at 1 A than at 0 A (same 4 Hz stroke)
    f0 = s.segment_samples(2)["force_N"]
    f1 = s.segment_samples(14)["force_N"]
    assert np.ptp(f1) > 2.2 * np.ptp(f0)
    # stroke follows the protocol's 10 mm amplitude after the ramp
    assert s.segment_samples(0)["displacement_m"].abs().max() == pytest.approx(0.010, rel=0.03)


def test_deterministic_with_seed():
    a, _ = simulate_session(_short(), seed=3)
    b, _ = simulate_session(_short(), seed=3)
    c, _ = simulate_session(_short(), seed=4)
    assert a.equals(b)
    assert not np.array_equal(a["force_N"], c["force_N"])


def test_blocks_give_the_same_record():
    whole, _ = simulate_session(_short(), seed=2)
    blocks, _ = simulate_session(_short(), seed=2, block_samples=37)
    assert np.array_equal(whole["displacement_m"], blocks["displacement_m"])
    # the adaptive integrator restarts at block edges: ≤ 1 LSB after quantisation
    lsb = SignalChain().channels["force_N"].lsb
    assert np.max(np.abs(whole["force_N"] - blocks["force_N"])) <= 1.01 * lsb


def test_physics_is_spencer_on_the_shaker_motion():
    e = SimRigEngine(1000.0, signal_chain=SignalChain.ideal())
    e.set_current(0.5)
    e.set_motion(2.0, 0.01, 0.5)
    out = e.read(3000)
    t = out["time_s"]
    direct = spencer.simulate(t, out["true_displacement_m"], out["true_velocity_m_s"],
                              out["command_A"], spencer.sim_rig_damper())
    np.testing.assert_allclose(out["force_N"], direct.force_N, atol=0.05)


def test_channel_skew_delays_force_exactly():
    tau = 0.0023       # 2.3 samples at 1 kHz: a fractional delay
    plain, _ = simulate_session(_short(), signal_chain=SignalChain.ideal())
    skew, meta = simulate_session(_short(), signal_chain=SignalChain.ideal(),
                                  effects={"channel_skew": {"delay_s": tau}})
    assert meta["channels"]["force_N"]["extra"]["delay_s"] == tau
    assert np.array_equal(plain["displacement_m"], skew["displacement_m"])
    t = plain["time_s"].to_numpy()
    k = slice(1000, 2900)
    delayed = np.interp(t[k] - tau, t, plain["force_N"].to_numpy())
    err = np.abs(skew["force_N"].to_numpy()[k] - delayed)
    assert np.median(err) < 0.5 and np.ptp(plain["force_N"][k]) > 200


def test_signal_chain_noise_offset_quantisation():
    ideal, _ = simulate_session(_short(), signal_chain=SignalChain.ideal())
    real, meta = simulate_session(_short(), seed=0)
    lsb = SignalChain().channels["force_N"].lsb
    resid = (real["force_N"] - ideal["force_N"]).to_numpy()
    assert np.mean(resid) == pytest.approx(3.0, abs=0.5)           # load-cell offset
    assert np.std(resid) == pytest.approx(np.hypot(2.0, lsb / np.sqrt(12)), rel=0.1)
    steps = np.unique(np.round(np.diff(np.unique(real["force_N"])) / lsb, 6))
    assert steps.min() == 1.0                                       # values on the ADC grid


def test_bad_effects_are_refused():
    with pytest.raises(ValueError):
        simulate_session(_short(), effects={"channel_skew": {"bogus": 1.0}})
    with pytest.raises(ValueError, match="unknown effect"):
        simulate_session(_short(), effects={"warp_drive": {}})


def test_catalogue_effects_go_through_the_composite_model():
    """Coulomb friction adds ±F_c with the sign of the stroke velocity; chunking is seamless."""
    plain, _ = simulate_session(_short(), signal_chain=SignalChain.ideal())
    fric, meta = simulate_session(_short(), signal_chain=SignalChain.ideal(),
                                  effects={"coulomb_friction": {"force_N": 150.0}})
    assert meta["simulation"]["effects"] == {"coulomb_friction": {"force_N": 150.0}}
    d = (fric["force_N"] - plain["force_N"]).to_numpy()
    fast = np.abs(plain["velocity_m_s"].to_numpy()) > 0.05
    np.testing.assert_allclose(np.abs(d[fast]), 150.0, rtol=0.02)
    assert np.all(np.sign(d[fast]) == np.sign(plain["velocity_m_s"].to_numpy()[fast]))
    chunked, _ = simulate_session(_short(), signal_chain=SignalChain.ideal(), block_samples=33,
                                  effects={"coulomb_friction": {"force_N": 150.0}})
    np.testing.assert_allclose(chunked["force_N"], fric["force_N"], atol=1e-6)


def test_slider_crank_kinematics_and_end_stop():
    s = SliderCrank(rod_length_m=0.1, end_stop_m=0.012)
    s.command(0.0, 1.0, 0.01, 0.0)
    t = np.linspace(0, 2, 20001)
    x, v, hit = s.motion(t)
    assert not hit.any()
    assert x.max() == pytest.approx(0.01 + 0.01**2 / 0.4, rel=1e-4)   # rod adds r²/4L at TDC
    np.testing.assert_allclose(np.gradient(x, t)[1:-1], v[1:-1], atol=2e-4)
    s.command(2.0, 1.0, 0.015, 0.0)                                   # beyond the end stop
    x, v, hit = s.motion(np.linspace(2, 3, 1001))
    assert hit.any() and np.abs(x).max() == pytest.approx(0.012)


def test_temperature_channel_heats_with_damper_and_coil_power():
    """The thermocouple reads the lumped model C·dT/dt = F·v + I²R − (T − T_amb)·C/τ: a hard
    stroke at 1 A warms the damper more than the same stroke at 0 A, and both cool back."""
    from drivers.thermal import ThermalModel
    p = Protocol(steps=(Step(1.0, 2.0, 0.01, duration_s=60.0, settle_s=0.5),
                        Step(0.0, 2.0, 0.01, duration_s=60.0, settle_s=0.5)),
                 sample_rate_Hz=200.0)
    samples, meta = simulate_session(p, signal_chain=SignalChain.ideal(), seed=1)
    validate_samples(samples)
    assert "temperature_C" in samples.columns and meta["simulation"]["thermal"]["ambient_C"] == 25
    t = samples["temperature_C"].to_numpy()
    first = samples["segment"].to_numpy() == 0
    # (the gas spring returns a little of its work each stroke: a ripple of mK at most)
    assert t[0] == pytest.approx(25.0, abs=0.01) and np.all(np.diff(t[first]) >= -1e-3)
    # the heat is the damper's absorbed energy plus the coil's: check the energy balance
    m = ThermalModel()
    power = samples["force_N"] * samples["velocity_m_s"] + m.coil_resistance_ohm * \
        samples["command_A"] ** 2
    dt = 1.0 / p.sample_rate_Hz
    heat_J = float(np.sum(power[first]) * dt)
    rise = t[first][-1] - 25.0
    # with cooling the rise falls short of Q/C, by less than t/τ at these durations
    assert heat_J / m.heat_capacity_J_K * (1 - 61.0 / m.cooling_time_s) < rise < \
        heat_J / m.heat_capacity_J_K
    assert t[~first][-1] - t[~first][0] < 0.5 * rise          # 0 A works the damper less
    cold, _ = simulate_session(p, thermal=None)
    assert "temperature_C" not in cold.columns
    np.testing.assert_array_equal(cold["force_N"], simulate_session(p)[0]["force_N"])


def test_temperature_is_the_same_in_blocks_and_through_acquisition(tmp_path):
    from drivers.simbackend import SimBackend
    from workbench.acquire import run_acquisition
    whole, _ = simulate_session(_short(), seed=2)
    blocks, _ = simulate_session(_short(), seed=2, block_samples=37)
    np.testing.assert_array_equal(whole["temperature_C"], blocks["temperature_C"])
    r = run_acquisition(SimBackend(1000.0, seed=2), _short(), tmp_path / "acq", fsync=False)
    got = r.session.samples
    assert "temperature_C" in got.columns
    np.testing.assert_allclose(got["temperature_C"], whole["temperature_C"], atol=1e-9)
    # the segment metadata carries the protocol's lab keys
    lab = Protocol(steps=(Step(0.0, 2.0, 0.01, cycles=4.0, settle_s=0.5, warmup_cycles=1.0,
                               test="characteristic"),), ramp_s=0.4)
    _, meta = simulate_session(lab)
    assert meta["segments"][0]["test"] == "characteristic"
    assert meta["segments"][0]["warmup_cycles"] == 1.0
    r = run_acquisition(SimBackend(1000.0), lab, tmp_path / "lab", fsync=False)
    assert r.session.segments[0]["test"] == "characteristic"
