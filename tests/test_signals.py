"""Signal conditioning: zero-lag derivatives and current-level detection."""
from __future__ import annotations

import numpy as np
import pytest

from sessions import signals


def test_savgol_velocity_has_no_phase_lag_and_small_error():
    fs = 1000.0
    t = np.arange(0, 4, 1 / fs)
    w = 2 * np.pi * 3.0
    rng = np.random.default_rng(1)
    x = 0.005 * np.sin(w * t) + rng.normal(0, 2e-6, t.size)
    v, a = signals.velocity_and_acceleration(t, x)
    inner = slice(100, -100)
    v_true = 0.005 * w * np.cos(w * t)
    a_true = -0.005 * w * w * np.sin(w * t)
    assert np.sqrt(np.mean((v - v_true)[inner] ** 2)) < 0.01 * np.ptp(v_true)
    assert np.sqrt(np.mean((a - a_true)[inner] ** 2)) < 0.03 * np.ptp(a_true)
    # Zero phase: the cross-correlation peak sits at lag 0.
    lags = np.arange(-20, 21)
    xc = [np.dot(v[inner], np.roll(v_true, k)[inner]) for k in lags]
    assert lags[int(np.argmax(xc))] == 0


def test_nonuniform_time_is_refused():
    t = np.array([0.0, 0.001, 0.0025, 0.003])
    with pytest.raises(ValueError):
        signals.derivative(t, np.zeros(4))


def test_stamps_a_steady_clock_wrote_rounded_are_uniform_samples():
    # an 800 Hz rig exporting 0.1 ms stamps: steps of 1.2 and 1.3 ms, evenly spaced samples
    k = np.arange(4000)
    t = np.round(k / 800.0, 4)
    assert signals.sample_interval(t) == pytest.approx(1 / 800.0, rel=1e-6)
    x = np.sin(2 * np.pi * 2.0 * k / 800.0)
    v = signals.derivative(t, x)
    inner = slice(50, -50)
    assert np.max(np.abs(v[inner] - 2 * np.pi * 2.0 * np.cos(2 * np.pi * 2.0 * k / 800.0)[inner])) \
        < 1e-3 * 2 * np.pi * 2.0
    # scattered stamps are not a clock: still refused
    jittered = k / 800.0 + np.random.default_rng(0).uniform(-3e-4, 3e-4, k.size)
    with pytest.raises(ValueError, match="not uniformly sampled"):
        signals.sample_interval(jittered)


def staircase(levels, samples_each, noise, seed=0, uniform=False):
    rng = np.random.default_rng(seed)
    clean = np.repeat(levels, samples_each)
    if uniform:
        return clean + rng.uniform(-noise, noise, clean.size), clean
    return clean + rng.normal(0.0, noise, clean.size), clean


@pytest.mark.parametrize("seed", range(5))
def test_noisy_steps_give_exactly_the_true_levels(seed):
    levels = [0.0, 0.25, 0.5, 0.75, 1.0, 0.5, 0.0]
    cur, _ = staircase(levels, 3000, 0.01, seed)
    found = signals.detect_levels(cur)
    assert [round(lv.current_A, 2) for lv in found] == levels
    for k, lv in enumerate(found):
        assert abs(lv.start - 3000 * k) <= 15          # step located within 15 samples


def test_uniform_noise_never_splits_a_level():
    cur, _ = staircase([0.4], 20000, 0.01, 3, uniform=True)
    assert len(signals.detect_levels(cur)) == 1


def test_short_glitch_does_not_make_a_level():
    cur, _ = staircase([0.25], 5000, 0.01, 4)
    cur[2000:2010] = 1.0
    found = signals.detect_levels(cur)
    assert len(found) == 1 and found[0].current_A == pytest.approx(0.25, abs=0.01)


def test_segment_index_labels_every_sample():
    cur, _ = staircase([0.0, 0.5, 1.0], 1000, 0.01, 5)
    seg = signals.segment_index(signals.detect_levels(cur), cur.size)
    assert seg[0] == 0 and seg[-1] == 2 and np.all(np.diff(seg) >= 0)


def test_smoothing_keeps_a_fast_stroke_and_takes_most_of_the_noise():
    t = np.arange(0, 2.0, 1e-3)
    x = 0.01 * np.sin(2 * np.pi * 10.0 * t)        # 10 Hz, ±10 mm: the fast end of a protocol
    inner = slice(50, -50)
    assert np.max(np.abs(signals.smoothed(t, x) - x)[inner]) < 1e-7     # < 10 nm
    noise = np.random.default_rng(0).normal(0, 2e-6, t.size)
    assert np.std(signals.smoothed(t, noise)[inner]) < 0.5 * 2e-6


def test_velocity_noise_is_taken_out_near_zero_and_the_stroke_kept_elsewhere():
    """`quiet_near_zero`: at the reversals (|v| under 1 mm/s), where a seal's friction turns
    over, the noise falls at least threefold; where the velocity is large the record passes
    as it was; a noiseless record moves by at most the smoothing's own error (5 µm/s)."""
    rng = np.random.default_rng(3)
    t = np.arange(8000) / 800.0
    true = 0.25 * np.cos(2 * np.pi * 4.0 * t)                  # 10 mm at 4 Hz, m/s
    noisy = true + 1e-4 * rng.standard_normal(t.size)
    quiet = signals.quiet_near_zero(t, noisy, window_s=0.05)
    inner = slice(100, -100)
    near = (np.abs(true) < 1e-3)[inner]
    fast = (np.abs(true) > 0.1)[inner]
    err_before = (noisy - true)[inner]
    err_after = (quiet - true)[inner]
    assert near.sum() > 20
    assert np.sqrt(np.mean(err_after[near] ** 2)) < np.sqrt(np.mean(err_before[near] ** 2)) / 3
    np.testing.assert_allclose(quiet[inner][fast], noisy[inner][fast], rtol=0, atol=1e-12)
    clean = signals.quiet_near_zero(t, true, window_s=0.05)
    np.testing.assert_allclose(clean[inner], true[inner], rtol=0, atol=2e-5 * 0.25)
