"""Road inputs: events, sweeps and ISO 8608 random roads."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import welch

from workbench.vehicle import roads
from workbench.vehicle.roads import HalfSineBump, HaversineBump, ISO8608Road, Pothole, SineSweep, parse_road

pytestmark = pytest.mark.xdist_group("vehicle")


@pytest.mark.parametrize("road", [HalfSineBump(0.1, 1.0, 10.0), HaversineBump(0.08, 2.0, 5.0),
                                  Pothole(0.05, 0.6, 8.0), SineSweep(0.01, 0.5, 10.0, 5.0),
                                  SineSweep(0.01, 0.5, 10.0, 5.0, log=True)])
def test_velocity_is_the_derivative_of_the_profile(road):
    t = np.arange(0, road.duration_s, 1e-5)
    q, qd = road.sample(t)
    num = np.gradient(q, t)
    inside = np.abs(qd) > 0
    # Ignore the samples at slope discontinuities (bump edges).
    err = np.abs(num - qd)
    assert np.percentile(err[inside], 99.5) < 1e-3 * np.abs(qd).max()


def test_iso8608_profile_and_velocity_match_the_exact_sum_of_sinusoids():
    road = ISO8608Road("C", 20.0, seed=5, duration_s_=5.0)
    n, amp, ph = road.components()
    t = np.random.default_rng(1).uniform(0, 5.0, 300)
    arg = 2 * np.pi * n[None, :] * (road.speed_m_s * t[:, None]) + ph[None, :]
    q_exact = (amp * np.sin(arg)).sum(axis=1)
    qd_exact = (amp * 2 * np.pi * n * road.speed_m_s * np.cos(arg)).sum(axis=1)
    q, qd = road.sample(t)
    assert np.max(np.abs(q - q_exact)) < 1e-3 * np.abs(q_exact).max()
    assert np.max(np.abs(qd - qd_exact)) < 3e-3 * np.abs(qd_exact).max()


def test_bump_geometry():
    b = HalfSineBump(height_m=0.1, length_m=1.0, speed_m_s=10.0, start_s=0.5)
    q, _ = b.sample(np.array([0.49, 0.55, 0.6, 0.651]))
    assert q[0] == 0 and q[1] == pytest.approx(0.1) and q[3] == 0
    h = HaversineBump(0.1, 1.0, 10.0, start_s=0.0)
    q, qd = h.sample(np.array([0.0, 0.05, 0.1]))
    assert q == pytest.approx([0, 0.1, 0]) and qd[0] == pytest.approx(0.0)
    p = Pothole(depth_m=0.05, length_m=0.5, speed_m_s=10.0, start_s=0.0)
    assert p.sample(np.array([0.025]))[0][0] == pytest.approx(-0.05)


def test_sweep_frequency():
    s = SineSweep(0.01, 1.0, 9.0, 8.0)
    assert s.frequency_Hz(4.0) == pytest.approx(5.0)
    assert SineSweep(0.01, 1.0, 9.0, 8.0, log=True).frequency_Hz(4.0) == pytest.approx(3.0)


def test_iso8608_class_means():
    assert roads.ISO8608_GD0_M3["A"] == pytest.approx(16e-6)
    assert roads.ISO8608_GD0_M3["C"] == pytest.approx(256e-6)
    assert roads.ISO8608_GD0_M3["H"] == pytest.approx(262144e-6)


@pytest.mark.parametrize("cls", ["A", "C", "E"])
def test_iso8608_psd_matches_the_class_mean(cls):
    road = ISO8608Road(cls, 20.0, seed=3, length_m=2000.0)
    s, q, _ = road.profile()
    ds = s[1] - s[0]
    f, P = welch(q, fs=1 / ds, nperseg=len(q) // 16)
    # Octave-band averages of the estimate against Gd(n) = Gd(n0)·(n/n0)^−2 within the band.
    for lo in (0.05, 0.1, 0.2, 0.4, 0.8):
        sel = (f >= lo) & (f < 2 * lo)
        ratio = np.mean(P[sel] / road.gd(f[sel]))
        assert ratio == pytest.approx(1.0, rel=0.2), (lo, ratio)
    # Displacement variance equals the integral of Gd over the band (exact for the sum).
    n, amp, _ = road.components()
    assert np.var(q) == pytest.approx(np.sum(amp**2) / 2, rel=1e-9)
    n_grid = np.linspace(road.n_min, road.n_max, 200000)
    # (a Riemann sum of the steep n^-2 law: a few % high with Δn = 1/2000 m⁻¹)
    assert np.sum(amp**2) / 2 == pytest.approx(np.trapezoid(road.gd(n_grid), n_grid), rel=0.05)


def test_iso8608_is_seeded_and_time_step_independent():
    a = ISO8608Road("C", 20.0, seed=1)
    b = ISO8608Road("C", 20.0, seed=1)
    c = ISO8608Road("C", 20.0, seed=2)
    t = np.linspace(0, 9.9, 1000)
    assert np.array_equal(a.sample(t)[0], b.sample(t)[0])
    assert not np.allclose(a.sample(t)[0], c.sample(t)[0])
    # The profile at a time does not depend on how finely it is sampled (spline error only).
    fine = a.sample(np.array([3.14159]))[0][0]
    s, q, _ = a.profile()
    n, amp, ph = a.components()
    exact = np.sum(amp * np.sin(2 * np.pi * n * 3.14159 * 20.0 + ph))
    assert fine == pytest.approx(exact, abs=1e-5 * np.abs(q).max())
    # Each class up doubles the amplitude.
    d = ISO8608Road("D", 20.0, seed=1)
    assert np.std(d.profile()[1]) == pytest.approx(2 * np.std(a.profile()[1]), rel=1e-9)


def test_parse_road_specs():
    assert parse_road("bump:height=0.1,length=1,speed=10") == HalfSineBump(0.1, 1.0, 10.0)
    r = parse_road("iso8608:C,speed=20,seed=4,length=300")
    assert (r.road_class, r.speed_m_s, r.seed, r.length_m) == ("C", 20.0, 4, 300.0)
    assert parse_road("sweep:amp=0.02,f0=1,f1=5,duration=3,log=1").log
    assert parse_road("pothole:depth=0.03").depth_m == 0.03
    for bad in ("ramp:height=1", "bump:height", "bump:height=a", "bump:foo=1", "iso8608:Q",
                "bump:speed=0", "pothole:length=0.05,edge=0.05"):
        with pytest.raises(ValueError):
            parse_road(bad)
