"""The sample clock of a recorded time column: exact, rounded and jittered stamps give the steady
rate; gaps, stamps out of order and rate changes are one sentence naming where."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sessions.clock import ClockError, SampleClock, estimate_clock, uniform_clock


def test_exact_uniform():
    t = 2.5 + np.arange(5000) / 1000.0
    c = estimate_clock(t)
    assert c.kind == "uniform" and c.resolution_s is None
    assert c.rate_Hz == pytest.approx(1000.0, rel=1e-12)
    assert c.t0_s == 2.5
    assert c.max_deviation_s < 1e-12
    assert np.allclose(c.time_s(len(t)), t, rtol=0, atol=1e-12)
    assert "1000 Hz" in c.how and "5,000" in c.how


def test_rounded_to_a_tenth_of_a_millisecond():
    n = 200_000
    exact = 12.3456 + np.arange(n) / 3004.8
    t = np.round(exact, 4)
    assert set(np.round(np.diff(t), 7)) == {3e-4, 4e-4}           # steps alternate 0.3 / 0.4 ms
    c = estimate_clock(t)
    assert c.kind == "quantised"
    assert c.resolution_s == pytest.approx(1e-4, rel=1e-9)
    assert c.rate_Hz == pytest.approx(3004.8, rel=1e-6)
    assert c.t0_s == pytest.approx(12.3456, abs=1e-6)
    assert c.max_deviation_s <= 0.5e-4 * 1.01
    assert np.max(np.abs(c.time_s(n) - exact)) < 1e-6               # the rebuilt axis is the true one
    assert "rounded to 0.1 ms" in c.how and "3004.8 Hz" in c.how


def test_gaussian_jitter_is_accepted():
    rng = np.random.default_rng(7)
    n, dt = 100_000, 1e-3
    t = np.arange(n) * dt + rng.normal(0.0, 0.02 * dt, n)
    c = estimate_clock(t)
    assert c.kind == "jittered"
    assert c.rate_Hz == pytest.approx(1000.0, rel=1e-6)
    assert 0.05 * dt < c.max_deviation_s < 0.2 * dt
    assert "jittered" in c.how


def test_gap_names_its_length_and_where():
    t = np.arange(20_000) / 1000.0
    t[12_346:] += 0.5 - 0.001                                       # one step of 0.5 s
    with pytest.raises(ClockError) as info:
        estimate_clock(t)
    msg = str(info.value)
    assert "gap of 0.5000 s" in msg and "at 12.3450 s" in msg and "after sample 12345" in msg, msg
    assert "500 sample intervals of 1 ms" in msg and "\n" not in msg
    assert info.value.sample == 12_345


def test_stamp_out_of_order_names_the_sample():
    t = np.arange(3000) / 1000.0
    t[1203] = t[1202]
    with pytest.raises(ClockError, match=r"not strictly increasing at sample 1203 \(1\.2020 s after "
                                         r"1\.2020 s\)") as info:
        estimate_clock(t)
    assert info.value.sample == 1203
    t[1203] = t[1202] - 0.5
    with pytest.raises(ClockError, match="at sample 1203"):
        estimate_clock(t)


@pytest.mark.parametrize("t, words", [
    ([0.0, 0.001], "only 2 sample"),
    ([0.0, 0.001, np.nan, 0.003], "non-finite value at sample 2"),
    ([0.0, 0.001, np.inf], "non-finite value at sample 2"),
])
def test_too_short_or_non_finite(t, words):
    with pytest.raises(ClockError, match=words):
        estimate_clock(t)


def test_where_names_the_column():
    with pytest.raises(ClockError, match="^time_s in run.csv is not strictly"):
        estimate_clock([0.0, 1.0, 1.0, 2.0], where="time_s in run.csv")


def test_rate_change_halfway_is_an_error():
    n = 20_000
    first = np.arange(n // 2) / 1000.0
    t = np.concatenate([first, first[-1] + (1 + np.arange(n // 2)) / 1100.0])
    with pytest.raises(ClockError) as info:
        estimate_clock(t)
    msg = str(info.value)
    assert "changes sample rate" in msg and "1000 Hz before, 1100 Hz after" in msg, msg
    assert abs(info.value.sample - n // 2) <= 2


def test_clock_set_back_is_an_error():
    t = np.arange(20_000) / 1000.0
    t[7000:] -= 0.00095                                             # steps stay positive
    with pytest.raises(ClockError, match=r"jumps by -0\.95 ms at sample 7000 ") as info:
        estimate_clock(t)
    assert "rate unchanged (1000 Hz)" in str(info.value)


def test_drift_within_the_uniform_tolerance_is_told_not_refused():
    n = 20_000
    first = np.arange(n // 2) / 1000.0
    t = np.concatenate([first, first[-1] + (1 + np.arange(n // 2)) / 1005.0])     # steps within 1 %
    c = estimate_clock(t)
    assert c.kind == "uniform"                  # the importer keeps such stamps as they are
    assert c.max_deviation_s == pytest.approx(np.max(np.abs(t - t[0] - np.arange(n) / c.rate_Hz)))
    assert c.max_deviation_s > 0.01 and "stray up to" in c.how


def test_drift_beyond_the_uniform_tolerance_is_an_error():
    k = np.arange(20_000)
    t = (k + 2e-6 * k**2) / 1000.0              # the rate falls steadily to about 930 Hz
    with pytest.raises(ClockError, match="does not follow a steady sample rate"):
        estimate_clock(t)


def test_uniform_clock_from_sample_rate():
    c = uniform_clock(4, 5000.0, t0_s=1.0)
    assert isinstance(c, SampleClock) and c.kind == "given"
    assert c.how == "time axis rebuilt from --sample-rate 5000 Hz"
    assert np.allclose(c.time_s(4), [1.0, 1.0002, 1.0004, 1.0006])
    assert len(c.time_s()) == 4
    with pytest.raises(ClockError, match="positive"):
        uniform_clock(4, 0.0)


def test_ten_million_rounded_stamps():
    t = np.round(np.arange(10_000_000) / 3004.8, 4)      # its speed: benchmarks/long_records.py
    c = estimate_clock(t)
    assert c.kind == "quantised" and c.rate_Hz == pytest.approx(3004.8, rel=1e-9)


# Rounding to a quantum q cannot pin the rate better than about q / (n·dt) (a slowly beating
# rounding pattern looks like a slightly different rate), so n is large enough for 1e-6 with
# any q below dt/2.
@settings(max_examples=15, deadline=None)
@given(rate=st.floats(100.0, 20_000.0), fraction=st.floats(1e-4, 0.5, exclude_max=True),
       t0=st.floats(0.0, 100.0))
def test_rate_recovered_from_rounded_stamps(rate, fraction, t0):
    n = 600_000
    q = fraction / rate
    t = np.round((t0 + np.arange(n) / rate) / q) * q
    c = estimate_clock(t)
    assert c.rate_Hz == pytest.approx(rate, rel=1e-6)
    assert c.kind in ("uniform", "quantised")


def test_the_rebuilt_clock_is_the_same_whatever_blas_threads_run():
    """The time axis's line fit gives the same bits with one and two BLAS threads: a BLAS dot
    splits its sum by thread (generator B's current-lag seed 1 imported to other time stamps,
    and its diagnosis moved by 12 %)."""
    from threadpoolctl import threadpool_limits

    from sessions import clock
    rng = np.random.default_rng(1)
    for _ in range(5):
        n = 300_000
        t = np.round(12.3 + np.arange(n) / 2000.0 + rng.normal(0, 2e-6, n), 5)
        fits = []
        for threads in (1, 2):
            with threadpool_limits(threads, user_api="blas"):
                fits.append(clock._fit(t))
        assert fits[0] == fits[1]
