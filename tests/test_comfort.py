"""ISO 2631-1 Wk weighting and comfort metrics."""
from __future__ import annotations

import math

import numpy as np
import pytest

from workbench.vehicle import comfort

pytestmark = pytest.mark.xdist_group("vehicle")

TABLE = list(comfort.WK_TABLE.items())


def test_analogue_wk_matches_the_tabled_factors():
    f = np.array([k for k, _ in TABLE])
    ref = np.array([v for _, v in TABLE])
    assert np.max(np.abs(np.abs(comfort.wk_analog(f)) / ref - 1)) < 0.005


@pytest.mark.parametrize("fs", [1000.0, 500.0])
@pytest.mark.parametrize("f, factor", TABLE)
def test_weighting_of_a_sine_matches_the_table_within_1_percent(fs, f, factor):
    """The implementation itself (not the formula) at the sample rates the simulator uses."""
    t = np.arange(0, 30.0, 1 / fs)
    aw = comfort.weight(np.sin(2 * np.pi * f * t), fs)
    gain = math.sqrt(2 * np.mean(aw[t > 15] ** 2))
    assert gain == pytest.approx(factor, rel=0.01)


def test_weighting_removes_dc_and_is_causal():
    fs = 1000.0
    a = np.zeros(20000)
    a[5000:] = 1.0                       # a step: DC must die out, nothing before the step
    aw = comfort.weight(a, fs)
    # Frequency-sampled analogue filter: any pre-echo before the step stays below 1e-4.
    assert np.max(np.abs(aw[:4990])) < 1e-4
    assert abs(aw[-1]) < 1e-3


def test_iir_realisation_is_documented_accuracy():
    f = np.array([k for k, _ in TABLE])
    ref = np.array([v for _, v in TABLE])
    err1k = np.abs(np.abs(comfort.wk_digital_response(f, 1000.0)) / ref - 1)
    assert np.all(err1k[f <= 31.5] < 0.01)
    err2k = np.abs(np.abs(comfort.wk_digital_response(f, 2000.0)) / ref - 1)
    assert np.all(err2k < 0.01)
    # IIR and FFT weightings agree on a broadband signal at 2 kHz.
    rng = np.random.default_rng(0)
    x = rng.standard_normal(20000)
    a = comfort.weight(x, 2000.0, "iir")
    b = comfort.weight(x, 2000.0, "fft")
    assert np.sqrt(np.mean(a**2)) == pytest.approx(np.sqrt(np.mean(b**2)), rel=0.01)


def test_metrics_of_a_known_signal():
    fs = 1000.0
    t = np.arange(0, 20.0, 1 / fs)
    amp = 1.0
    a = amp * np.sin(2 * np.pi * 5.0 * t)
    m = comfort.body_metrics(a, fs)
    w = comfort.WK_TABLE[5.0]
    assert m.peak_m_s2 == pytest.approx(amp, rel=1e-6)
    assert m.a_w_m_s2 == pytest.approx(w * amp / math.sqrt(2), rel=0.01)
    assert m.mtvv_m_s2 == pytest.approx(m.a_w_m_s2, rel=0.02)      # stationary signal
    # VDV of a sine: (3/8·A⁴·T)^¼
    assert m.vdv_m_s175 == pytest.approx((3 / 8 * (w * amp) ** 4 * 20.0) ** 0.25, rel=0.02)
    # √2 for a sine, plus the high-pass's start-up overshoot.
    assert m.crest_factor == pytest.approx(math.sqrt(2), rel=0.05)
    assert m.comfort == "fairly uncomfortable"          # a_w 0.73 m/s²


def test_mtvv_catches_a_shock_that_the_overall_rms_dilutes():
    fs = 1000.0
    t = np.arange(0, 60.0, 1 / fs)
    a = 0.05 * np.sin(2 * np.pi * 5 * t)
    a[30000:30200] += 20.0 * np.sin(2 * np.pi * 5 * t[:200])
    m = comfort.body_metrics(a, fs)
    assert m.mtvv_m_s2 > 4 * m.a_w_m_s2
    assert m.crest_exceeds_9


def test_running_rms_window():
    fs = 100.0
    x = np.ones(500)
    r = comfort.running_rms(x, fs, 1.0)
    assert r[99] == pytest.approx(1.0) and r[49] == pytest.approx(math.sqrt(0.5))


@pytest.mark.parametrize("aw, label", [(0.2, "not uncomfortable"),
                                       (0.4, "a little uncomfortable"),
                                       (0.55, "a little uncomfortable / fairly uncomfortable"),
                                       (1.1, "uncomfortable"),
                                       (3.0, "extremely uncomfortable")])
def test_comfort_scale(aw, label):
    assert comfort.comfort_class(aw) == label


def test_ride_metrics_cover_every_body_and_the_tyre():
    from workbench.vehicle.model import BODIES, paper
    from workbench.vehicle.roads import HaversineBump
    from workbench.vehicle.simulator import simulate

    r = simulate(paper(), HaversineBump(0.02, 1.0, 5.0), duration_s=3.0)
    m = comfort.ride_metrics(r)
    assert set(m.bodies) == set(BODIES)
    assert m.travel_min_m < 0 < m.travel_max_m
    assert 0 < m.tyre_load_ratio_rms < 1 and not m.wheel_lift
    # Dynamic tyre load = −(total mass-weighted acceleration): Newton on the whole chain.
    total = (r.accel_m_s2 * paper().masses_kg).sum(axis=1)
    assert np.allclose(r.tyre_force_N, total, atol=1e-6 * np.abs(total).max())
