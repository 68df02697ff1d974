"""Segmenting a rig record: current levels, the stroke of each level and its start-up and stop.

Synthetic records are built here: a sine stroke from rest with a smooth amplitude ramp over two
cycles, steady cycles and a ramp down to rest; force = c·v + f_y·tanh(v/v0) + noise; the coil
current steps 0 → 0.25 → 0.5 → 0.75 → 1 A with a 20 ms first-order rise and noise. The last
test reads the real Quiroz/UTFSM files and skips when they are not beside the project."""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import curve_fit
from scipy.signal import butter, chirp, lfilter, sosfiltfilt

from sessions import signals
from sessions.segmenting import Span, Stroke, Transients, find_segments, stroke_conditions, transients

LEVELS = (0.0, 0.25, 0.5, 0.75, 1.0)
RISE_S = 0.02


# --- synthetic records ------------------------------------------------------------------------

def _envelope(t, t_on, t_up, t_dn, t_off):
    """Raised-cosine ramp up over [t_on, t_up), 1 until t_dn, ramp down to 0 at t_off; and its
    derivative."""
    env, denv = np.zeros_like(t), np.zeros_like(t)
    up = (t >= t_on) & (t < t_up)
    w = np.pi / (t_up - t_on)
    env[up] = 0.5 * (1 - np.cos(w * (t[up] - t_on)))
    denv[up] = 0.5 * w * np.sin(w * (t[up] - t_on))
    env[(t >= t_up) & (t < t_dn)] = 1.0
    dn = (t >= t_dn) & (t < t_off)
    w = np.pi / (t_off - t_dn)
    env[dn] = 0.5 * (1 + np.cos(w * (t[dn] - t_dn)))
    denv[dn] = -0.5 * w * np.sin(w * (t[dn] - t_dn))
    return env, denv


def _force(v, current, rng, v_peak, noise_N=2.0):
    damping = 1500.0 * v + (150.0 + 850.0 * current) * np.tanh(v / (0.05 * v_peak))
    return damping + rng.normal(0, noise_N, v.size)


def sine_record(freq, *, fs=1000.0, amp=0.01, rest_s=0.5, up=2.0, steady=8, down=1.0, phase=0.0,
                current=0.5, seed=0, noise_x=2e-6, noise_N=2.0):
    """Rest, ramp up over `up` cycles, `steady` cycles, ramp down over `down` cycles, rest."""
    rng = np.random.default_rng(seed)
    period = 1.0 / freq
    t_on = rest_s
    t_up = t_on + up * period
    t_dn = t_up + steady * period
    t_off = t_dn + down * period
    t = np.arange(0.0, t_off + rest_s, 1.0 / fs)
    env, denv = _envelope(t, t_on, t_up, t_dn, t_off)
    w = 2 * np.pi * freq
    s, c = np.sin(w * (t - t_on) + phase), np.cos(w * (t - t_on) + phase)
    x = amp * env * s
    v = amp * (denv * s + env * w * c)
    return dict(t=t, x=x + rng.normal(0, noise_x, t.size), F=_force(v, current, rng, amp * w, noise_N),
                t_up=t_up, t_dn=t_dn, P=period)


def steady_record(freq, *, cycles, phase, fs=1000.0, amp=0.01, seed=0):
    """A piece cut from the steady middle of a record: no rest, no ramp, arbitrary ends."""
    rng = np.random.default_rng(seed)
    t = 3.21 + np.arange(0.0, cycles / freq, 1.0 / fs)
    w = 2 * np.pi * freq
    x = amp * np.sin(w * t + phase)
    v = amp * w * np.cos(w * t + phase)
    return t, x + rng.normal(0, 2e-6, t.size), _force(v, 0.5, rng, amp * w)


def random_record(*, seed, fs=1000.0, duration_s=60.0, rest=(0.0, 0.0), rms=0.008):
    """Band-limited (0.5–5 Hz) random stroke, faded in and out over 0.3 s after/before rests."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration_s, 1.0 / fs)
    sos = butter(4, (0.5, 5.0), btype="band", fs=fs, output="sos")
    x = sosfiltfilt(sos, rng.normal(0, 1, t.size))
    x *= rms / np.std(x)
    lead, trail = rest
    x *= np.clip((t - lead) / 0.3, 0, 1) * np.clip((duration_s - trail - t) / 0.3, 0, 1)
    v = np.gradient(x, t)
    return t, x + rng.normal(0, 2e-6, t.size), _force(v, 0.5, rng, np.percentile(np.abs(v), 99))


def protocol(*, freq=1.0, fs=1000.0, seed=0, noise_A=0.01):
    """One file for a whole protocol: at each current level the press starts from rest, strokes
    and stops; the coil current steps at the start of each level's rest with a 20 ms rise."""
    rng = np.random.default_rng(seed)
    xs, fs_, cmd, marks, t0 = [], [], [], [], 0.0
    for k, cur in enumerate(LEVELS):
        r = sine_record(freq, fs=fs, current=cur, seed=seed + k)
        n = r["t"].size
        xs.append(r["x"])
        fs_.append(r["F"])
        cmd.append(np.full(n, cur))
        marks.append(dict(step=t0, t_up=t0 + r["t_up"], t_dn=t0 + r["t_dn"], P=r["P"]))
        t0 += n / fs
    command = np.concatenate(cmd)
    a = np.exp(-1.0 / (fs * RISE_S))
    measured = lfilter([1 - a], [1, -a], command) + rng.normal(0, noise_A, command.size)
    t = np.arange(command.size) / fs
    return dict(t=t, x=np.concatenate(xs), F=np.concatenate(fs_), command=command, current=measured,
                marks=marks)


# --- 1. current levels ------------------------------------------------------------------------

@pytest.mark.parametrize("seed", range(3))
def test_measured_current_gives_five_spans_with_the_rise_in_the_new_level(seed):
    r = protocol(seed=seed)
    t = r["t"]
    spans = find_segments(t, r["current"])
    assert len(spans) == 5
    assert all(isinstance(s, Span) and s.source == "measured current" for s in spans)
    assert [s.current_A for s in spans] == pytest.approx(LEVELS, abs=0.01)
    assert spans[0].start == 0 and spans[-1].stop == t.size
    assert all(a.stop == b.start for a, b in zip(spans[:-1], spans[1:]))
    for span, mark in zip(spans[1:], r["marks"][1:]):
        step = t[span.start] - mark["step"]
        # Within the rise time, and at its start: the coil's rise belongs to the new level.
        assert -RISE_S <= step <= 0.005, step


def test_command_splits_exactly_at_the_steps():
    r = protocol(seed=4)
    spans = find_segments(r["t"], r["current"], command_A=r["command"])
    assert [s.source for s in spans] == ["command"] * 5
    assert [r["t"][s.start] for s in spans] == pytest.approx([m["step"] for m in r["marks"]])
    assert [s.current_A for s in spans] == pytest.approx(LEVELS)


def test_noisy_constant_current_is_one_span():
    rng = np.random.default_rng(2)
    t = np.arange(0, 30.0, 1e-3)
    spans = find_segments(t, 0.5 + rng.normal(0, 0.01, t.size))
    assert len(spans) == 1
    assert (spans[0].start, spans[0].stop) == (0, t.size)
    assert spans[0].current_A == pytest.approx(0.5, abs=0.005)


def test_a_level_shorter_than_a_second_merges_into_its_neighbours():
    rng = np.random.default_rng(3)
    t = np.arange(0, 10.0, 1e-3)
    cur = np.where((t >= 5.0) & (t < 5.4), 0.5, 0.0) + rng.normal(0, 0.01, t.size)
    assert len(signals.detect_levels(cur)) == 3          # 400 samples is a level for detect_levels ...
    assert len(find_segments(t, cur)) == 1               # ... but not a second long


def _detect_levels_by_the_sample(current, min_step_A=0.05, min_samples=50, smooth_samples=25):
    """The per-sample scan and restart-from-the-first merge that `detect_levels` replaced."""
    from scipy.ndimage import median_filter

    i = np.asarray(current, dtype=float)
    n = len(i)
    threshold = max(min_step_A, 8.0 * signals.noise_sigma(i))
    smooth = median_filter(i, size=max(1, min(smooth_samples, n)), mode="nearest")
    edges, anchor = [0], smooth[0]
    for k in range(1, n):
        if abs(smooth[k] - anchor) > threshold:
            edges.append(k)
            anchor = smooth[k]
    edges.append(n)
    levels = [(a, b, float(np.median(i[a:b]))) for a, b in zip(edges[:-1], edges[1:])]
    changed = True
    while changed and len(levels) > 1:
        changed = False
        for k, (a0, b0, c0) in enumerate(levels):
            nxt = levels[k + 1] if k + 1 < len(levels) else None
            close = nxt is not None and abs(nxt[2] - c0) <= threshold
            if b0 - a0 < min_samples or close:
                if nxt is None:
                    j = k - 1
                elif k == 0 or close:
                    j = k + 1
                else:
                    j = k - 1 if abs(levels[k - 1][2] - c0) < abs(nxt[2] - c0) else k + 1
                a, b = min(a0, levels[j][0]), max(b0, levels[j][1])
                lo, hi = min(k, j), max(k, j)
                levels = levels[:lo] + [(a, b, float(np.median(i[a:b])))] + levels[hi + 1:]
                changed = True
                break
    return levels


@pytest.mark.parametrize("seed", range(16))
def test_vectorised_detect_levels_matches_the_per_sample_scan(seed):
    rng = np.random.default_rng(seed)
    kind = seed % 4
    if kind == 0:                                   # a random walk: many edges and merges
        cur = np.cumsum(rng.normal(0, 0.02, 3000))
    elif kind == 1:                                 # random staircase with short levels
        lv = rng.choice([0.0, 0.25, 0.5, 1.0], size=30)
        cur = np.repeat(lv, rng.integers(1, 300, size=30))
        cur = cur + rng.normal(0, 0.01, cur.size)
    elif kind == 2:                                 # a slow sweep
        cur = np.linspace(0, 3, 4000) + rng.normal(0, 0.005, 4000)
    else:                                           # quantised (ADC steps): exact ties
        lv = rng.choice([0.0, 0.05, 0.5, 1.0], size=30)
        cur = np.repeat(lv, rng.integers(1, 120, size=30))
        cur = np.round((cur + rng.normal(0, 0.004, cur.size)) / 0.025) * 0.025
    kw = dict(min_samples=int(rng.integers(1, 100)), smooth_samples=int(rng.integers(1, 40)))
    got = [(lv.start, lv.stop, lv.current_A) for lv in signals.detect_levels(cur, **kw)]
    assert got == _detect_levels_by_the_sample(cur, **kw)


def test_detect_levels_merges_thousands_of_short_levels():
    # 12 000 steps of 30 samples (shorter than min_samples); the merge's speed on them is
    # measured in benchmarks/long_records.py, never asserted here
    rng = np.random.default_rng(0)
    lv = np.tile([0.0, 0.2, 0.4, 0.6, 0.8, 1.0, 0.8, 0.6, 0.4, 0.2], 1200)
    cur = np.repeat(lv, 30) + rng.normal(0, 0.005, lv.size * 30)
    found = signals.detect_levels(cur)
    assert all(lv.length >= 50 for lv in found)


# --- 2. stroke --------------------------------------------------------------------------------

@pytest.mark.parametrize("freq,fs", [(0.1, 200.0), (1.0, 1000.0), (5.0, 1000.0), (15.0, 2000.0)])
def test_sine_frequency_and_amplitude_ignore_the_ramps(freq, fs):
    # Ramps as long as the steady part: the whole record's rms amplitude is ~15 % low.
    r = sine_record(freq, fs=fs, up=2, steady=4, down=2, phase=0.7, seed=int(freq * 10))
    s = stroke_conditions(r["t"], r["x"])
    assert isinstance(s, Stroke) and s.kind == "sine"
    assert s.frequency_Hz == pytest.approx(freq, rel=0.005)
    assert s.amplitude_m == pytest.approx(0.01, rel=0.02)
    assert np.sqrt(2) * np.std(r["x"]) < 0.9 * 0.01                # a naive estimate would fail
    assert "Hz sine" in s.how and "steady cycles" in s.how


@pytest.mark.parametrize("seed", range(3))
def test_band_limited_random_stroke_is_random(seed):
    t, x, _ = random_record(seed=seed)
    s = stroke_conditions(t, x)
    assert s.kind == "random" and s.frequency_Hz is None
    p1, p99 = np.percentile(x, [1, 99])
    assert s.amplitude_m == pytest.approx(0.5 * (p99 - p1), rel=1e-6)
    assert "1–99 %" in s.how


def test_a_swept_sine_is_not_periodic():
    # 1 → 2 Hz over 60 s: neighbouring cycles repeat to within 1 %, but no single line holds the
    # variance of the record.
    t = np.arange(0, 60.0, 1e-3)
    s = stroke_conditions(t, 0.01 * chirp(t, 1.0, 60.0, 2.0))
    assert s.kind == "random" and s.frequency_Hz is None
    assert s.amplitude_m == pytest.approx(0.01, rel=0.01)


def test_a_sine_of_less_than_two_cycles_is_not_called_periodic():
    t = np.arange(0, 1.5, 1e-3)
    s = stroke_conditions(t, 0.01 * np.sin(2 * np.pi * t))
    assert s.kind == "random" and "fewer than 2 cycles" in s.how


# --- 3. transients ----------------------------------------------------------------------------

@pytest.mark.parametrize("freq,fs,phase,up,down", [(1.0, 1000.0, 0.0, 2.0, 1.0), (5.0, 200.0, 0.0, 2.0, 1.0),
                                                   (1.0, 1000.0, 1.3, 2.0, 1.0),
                                                   (2.0, 1000.0, 2.5, 2.3, 1.7)])
def test_run_in_and_stop_bracket_the_ramps(freq, fs, phase, up, down):
    r = sine_record(freq, fs=fs, phase=phase, up=up, down=down, seed=7)
    t, period = r["t"], r["P"]
    s = stroke_conditions(t, r["x"])
    tr = transients(t, r["x"], r["F"], s)
    assert isinstance(tr, Transients)
    assert tr.run_in is not None and tr.stop is not None
    assert tr.run_in[0] == t[0]
    assert r["t_up"] - 0.05 * period <= tr.run_in[1] <= r["t_up"] + period     # rest + ramp-up
    assert r["t_dn"] - period <= tr.stop[0] <= r["t_dn"] + 0.05 * period       # ramp-down + rest
    assert tr.stop[1] > t[-1]


@pytest.mark.parametrize("freq,cycles,phase", [(0.1, 4.4, 0.3), (1.0, 6.37, 2.0), (5.0, 9.9, 4.4),
                                               (15.0, 7.1, 5.1)])
def test_a_steady_record_has_no_transient(freq, cycles, phase):
    t, x, f = steady_record(freq, cycles=cycles, phase=phase, fs=2000.0 if freq > 10 else 1000.0)
    s = stroke_conditions(t, x)
    tr = transients(t, x, f, s)
    assert s.kind == "sine"
    assert tr.run_in is None and tr.stop is None, tr.how


def test_each_protocol_segment_gets_its_rise_rest_and_ramps_flagged():
    r = protocol(seed=5)
    t = r["t"]
    for span, mark in zip(find_segments(t, r["current"]), r["marks"]):
        rows = slice(span.start, span.stop)
        s = stroke_conditions(t[rows], r["x"][rows])
        tr = transients(t[rows], r["x"][rows], r["F"][rows], s, noise_N=2.0)
        assert s.kind == "sine" and s.frequency_Hz == pytest.approx(1.0, rel=0.005)
        assert tr.run_in[0] == t[span.start]                        # the coil's rise and the rest
        assert mark["t_up"] - 0.05 <= tr.run_in[1] <= mark["t_up"] + 1.0
        assert mark["t_dn"] - 1.0 <= tr.stop[0] <= mark["t_dn"] + 0.05


def test_a_record_that_never_repeats_still_leaves_its_closest_cycles():
    # The force grows 3 % a cycle: with noise_N given, no two consecutive cycles agree.
    r = sine_record(1.0, up=1, steady=8, down=1, noise_N=0.5, seed=9)
    t = r["t"]
    f = r["F"] * (1 + 0.03 * np.clip(t - 0.5, 0, None))
    tr = transients(t, r["x"], f, stroke_conditions(t, r["x"]), noise_N=0.5)
    assert "no two consecutive cycles repeat" in tr.how
    assert tr.run_in is not None and tr.stop is not None
    assert tr.stop[0] - tr.run_in[1] >= 1.9                         # two cycles left as steady


def test_random_stroke_transients_are_the_rests_and_half_a_second():
    t, x, f = random_record(seed=1, rest=(2.0, 1.5))
    s = stroke_conditions(t, x)
    tr = transients(t, x, f, s)
    assert s.kind == "random"
    assert tr.run_in[0] == t[0] and tr.run_in[1] == pytest.approx(2.5, abs=0.05)
    assert tr.stop[0] == pytest.approx(58.5, abs=0.05) and tr.stop[1] > t[-1]
    t, x, f = random_record(seed=2)                                # moving from the first row
    tr = transients(t, x, f, stroke_conditions(t, x))
    assert tr.run_in is None and tr.stop is None


def test_a_million_sample_segment():
    r = sine_record(2.0, fs=5000.0, steady=395, seed=11)           # ~1e6 samples
    assert r["t"].size > 990_000
    s = stroke_conditions(r["t"], r["x"])
    tr = transients(r["t"], r["x"], r["F"], s)
    assert s.kind == "sine" and tr.run_in is not None


# --- real measurements ------------------------------------------------------------------------

QUIROZ = Path(__file__).resolve().parents[2] / "shared" / "data" / "quiroz-utfsm-sinusoidal"
QUIROZ_NAMES = [f"{stroke}{cur}A"
                for stroke in ("2mm5Hz", "5mm3Hz", "10mm1Hz", "25mm0x1Hz", "25mm0x25Hz", "25mm0x5Hz")
                for cur in ("0", "0x25", "0x5", "0x75", "1")]


@pytest.mark.realdata
@pytest.mark.parametrize("name", QUIROZ_NAMES)
def test_quiroz_files_run_in_covers_the_start_up_and_frequency_is_measured(name):
    path = QUIROZ / f"{name}.txt"
    if not path.is_file():
        pytest.skip(f"real data not found at {path} (it lives in ../shared/data, outside the project)")
    t, x_mm, _, force = np.loadtxt(path, unpack=True)
    x = x_mm * 1e-3
    nominal = float(re.match(r"\d+mm([\dx]+)Hz", name).group(1).replace("x", "."))
    s = stroke_conditions(t, x)
    assert s.kind == "sine"
    # The files run 1.6–2.0 % faster than their names say (in their own time column), so the
    # name only bounds the frequency; an independent sine fit of the middle checks it to 0.5 %.
    assert s.frequency_Hz == pytest.approx(nominal, rel=0.025)
    middle = (t > t[0] + 1.5 / nominal) & (t < t[-1] - 1.5 / nominal)

    def sine(tt, f, a, b, c):
        return a * np.sin(2 * np.pi * f * tt) + b * np.cos(2 * np.pi * f * tt) + c

    fitted, *_ = curve_fit(sine, t[middle], x[middle], p0=[nominal, 0.01, 0.01, 0.0])[0]
    assert s.frequency_Hz == pytest.approx(fitted, rel=0.005)

    tr = transients(t, x, force, s)
    period = 1.0 / s.frequency_Hz
    centre = 0.5 * (np.percentile(x, 1) + np.percentile(x, 99))
    assert tr.run_in is not None and tr.run_in[0] == t[0]
    assert tr.stop is not None and tr.stop[1] > t[-1]
    # The run-in holds the start-up cycle: from rest to the first upward crossing after the
    # stroke has been down by a quarter of its amplitude.
    down = np.argmax(x < centre - 0.25 * s.amplitude_m)
    first_up = down + np.argmax(x[down:] > centre)
    assert tr.run_in[1] >= t[first_up]
    # Between run-in and stop every period reaches the full stroke (the ramps are outside) ...
    steady = (t >= tr.run_in[1]) & (t < tr.stop[0])
    assert t[steady][-1] - t[steady][0] >= 2 * period                 # at least two cycles left
    chunk = np.floor((t[steady] - tr.run_in[1]) / period).astype(int)
    peaks = np.zeros(chunk.max() + 1)
    np.maximum.at(peaks, chunk, np.abs(x[steady] - centre))
    assert np.all(peaks[:-1] >= 0.99 * s.amplitude_m)
    # ... and the stop holds the decay: after it starts, the stroke reaches full amplitude at
    # most for the rest of the cycle it starts in.
    full = np.abs(x - centre) >= 0.99 * s.amplitude_m
    last_full = t[len(t) - 1 - np.argmax(full[::-1])]
    assert tr.stop[0] <= last_full + 0.3 * period


def test_current_settling_flags_a_rise_at_the_start_and_nothing_at_its_level():
    from sessions.segmenting import current_settling
    t = np.arange(3000) / 1000.0
    rng = np.random.default_rng(3)
    rise = 0.5 - 0.25 * np.exp(-t / 0.02) + rng.normal(0, 0.003, t.size)   # 0.25 → 0.5 A
    a, b = current_settling(t, rise, 0.5)
    assert a == 0.0 and 0.12 <= b <= 0.3          # settled within 0.01 A after ~0.06 s, ×2
    steady = 0.5 + rng.normal(0, 0.003, t.size)
    assert current_settling(t, steady, 0.5) is None
