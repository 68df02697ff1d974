"""Segmenting a test-rig record: current levels, the stroke of each level, and its transients.

Pure numpy/scipy functions on arrays in SI units, no I/O:

- `find_segments` splits a record where the coil current (or its command) steps.
- `stroke_conditions` tells a sinusoidal stroke from a random one and measures its frequency and
  amplitude over the steady cycles, so that the press's start-up and stop do not bias them.
- `transients` finds the run-in (rest, amplitude ramp and force settling) at the start of a
  segment and the stop at its end, as time intervals [a, b).

Cycles are cut at the upward crossings of the displacement through the middle of its 1–99 %
range, with a hysteresis of a quarter of the half-range so that noise never makes a crossing.
Each cycle is resampled on a grid of phase (a fixed number of points per cycle), so comparing
cycles costs O(cycles × points) and the only passes over every sample are numpy ones.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import median_filter

from sessions.signals import detect_levels, noise_sigma, smooth_signal_noise

MIN_LEVEL_S = 0.5            # a current level shorter than this (or 50 samples) is not a level
RAMP_SMOOTH_SAMPLES = 25     # median filter over the current when locating the start of a step
RAMP_WINDOW_S = 0.5          # ... searched for within this of the boundary detect_levels gives
HYSTERESIS = 0.25            # of the displacement's half-range, about its middle
STEADY_TOL = 0.01            # a steady cycle's amplitude and period are within 1 % of the stroke's
SINE_VARIANCE = 0.90         # a sine puts > 90 % of the steady part's variance in its harmonics
SINE_VARIANCE_ACTIVE = 0.50  # ... and > 50 % of the whole moving part's
HARMONICS = 5                # harmonics of the fundamental in the sine model
AGREE_FACTOR = 3.0           # consecutive cycles agree within 3 × their typical difference
RANDOM_RUN_IN_S = 0.5        # a random stroke's run-in after motion starts
MIN_REST_S = 0.1             # a rest shorter than this is not a rest
SPEED_WINDOW_S = 0.01        # half-width of the difference that estimates the speed
FIT_WINDOW_CYCLES = 20       # the sine is fitted over windows of at most 20 cycles ...
FIT_WINDOWS = 8              # ... at most 8 of them, spread over the span
FIT_WINDOW_POINTS = 20_000   # samples in one window's fit (strided beyond that)


@dataclass(frozen=True)
class Span:
    """Rows [start, stop) of a record at one coil current."""

    start: int
    stop: int                # exclusive
    current_A: float         # median of the signal that was split, over the span
    source: str              # "measured current" or "command"


@dataclass(frozen=True)
class Stroke:
    """What the press did: a sine of a frequency and amplitude, or random motion."""

    kind: str                        # "sine" or "random"
    frequency_Hz: float | None       # None for random
    amplitude_m: float | None        # sine: the fundamental's amplitude; random: half the 1–99 % range
    how: str                         # one sentence saying how it was found


@dataclass(frozen=True)
class Transients:
    """Time intervals [a, b) of a segment that are not steady; None where there is none."""

    run_in: tuple[float, float] | None
    stop: tuple[float, float] | None
    how: str


# --- helpers ----------------------------------------------------------------------------------

def _as_arrays(*arrays) -> list[np.ndarray]:
    out = [np.asarray(a, dtype=float) for a in arrays]
    n = len(out[0])
    for a in out:
        if a.ndim != 1 or len(a) != n:
            raise ValueError("the columns must be 1-D arrays of the same length")
        if not np.all(np.isfinite(a)):
            raise ValueError("the columns must be finite (no NaN or inf)")
    return out


def _interval(t: np.ndarray) -> float:
    if len(t) < 2:
        return 1.0
    dt = float(np.median(np.diff(t)))
    if not dt > 0:
        raise ValueError("time must be increasing")
    return dt


def _mm(metres: float) -> str:
    return f"{metres * 1e3:#.3g} mm"


def _length(metres: float) -> str:
    return f"{metres * 1e6:#.3g} µm" if abs(metres) < 1e-4 else _mm(metres)


def _s(seconds: float) -> str:
    return f"{seconds:.3f}".rstrip("0").rstrip(".") if abs(seconds) < 10 else f"{seconds:.2f}"


# --- 1. current levels ------------------------------------------------------------------------

def find_segments(time_s, current_A, command_A=None) -> list[Span]:
    """Spans of constant coil current.

    Splits the command when it is given (it is clean), else the measured current, with
    `sessions.signals.detect_levels`; a level shorter than MIN_LEVEL_S (or 50 samples) merges
    into a neighbour. Each boundary then moves back to where the current starts to leave the old
    level, so the coil's rise belongs to the new level (`transients` flags its rows with the rest
    of the start-up)."""
    t = np.asarray(time_s, dtype=float)
    if command_A is not None:
        t, sig = _as_arrays(t, command_A)
        source = "command"
    else:
        t, sig = _as_arrays(t, current_A)
        source = "measured current"
    n = len(sig)
    if n == 0:
        return []
    min_samples = max(50, int(round(MIN_LEVEL_S / _interval(t))))
    levels = detect_levels(sig, min_samples=min_samples)
    reach = max(4 * RAMP_SMOOTH_SAMPLES, int(round(RAMP_WINDOW_S / _interval(t))))
    starts = [0]
    for left, right in zip(levels[:-1], levels[1:]):
        starts.append(_step_start(sig, left, right, starts[-1], reach))
    stops = starts[1:] + [n]
    return [Span(a, b, float(np.median(sig[a:b])), source) for a, b in zip(starts, stops) if b > a]


def _step_start(sig: np.ndarray, left, right, floor: int, reach: int) -> int:
    """The first row of the step from level `left` to `right`.

    The median-filtered current locates the step by where it is half-way; before that, the
    change point is where a CUSUM of the raw current's excess over the old level (less one noise
    sigma per row) is lowest, i.e. where the current starts to climb and stays climbing. That
    is within a few rows of the true start for a first-order rise of any speed."""
    half = max(1, min(left.length // 2, right.length // 2, reach))
    lo, hi = max(floor + 1, right.start - half), min(len(sig), right.start + half)
    step = right.current_A - left.current_A
    if hi - lo < 3 or step == 0:
        return right.start
    window = sig[lo:hi]
    smooth = median_filter(window, size=min(RAMP_SMOOTH_SAMPLES, len(window)), mode="nearest")
    past_half = (smooth - left.current_A) / step >= 0.5
    if not past_half.any():
        return right.start
    mid = int(np.argmax(past_half))
    if mid == 0:
        return lo
    excess = np.sign(step) * (window[:mid] - left.current_A)
    sigma = 1.4826 * float(np.median(np.abs(excess - np.median(excess))))
    drift = max(sigma, 1e-3 * abs(step))
    cusum = np.concatenate(([0.0], np.cumsum(excess - drift)))
    return lo + int(np.argmin(cusum))


# --- cycles -----------------------------------------------------------------------------------

@dataclass(frozen=True)
class _Cycles:
    centre: float            # displacement the crossings are taken at
    half_range: float        # half the 1–99 % range of the displacement
    first: np.ndarray        # first sample of each cycle (after its upward crossing); len K + 1
    times: np.ndarray        # crossing times (linear interpolation); len K + 1

    @property
    def count(self) -> int:
        return max(0, len(self.times) - 1)


def _cycles(t: np.ndarray, x: np.ndarray) -> _Cycles:
    """Upward crossings of the displacement through its middle, one per cycle (with hysteresis)."""
    p1, p99 = np.percentile(x, [1.0, 99.0])
    centre, half = 0.5 * (p1 + p99), 0.5 * (p99 - p1)
    empty = np.zeros(0, dtype=np.int64)
    if not half > 0 or len(x) < 3:
        return _Cycles(float(centre), float(max(half, 0.0)), empty, np.zeros(0))
    h = HYSTERESIS * half
    state = (x > centre + h).astype(np.int8) - (x < centre - h).astype(np.int8)
    runs = np.concatenate(([0], np.flatnonzero(state[1:] != state[:-1]) + 1))
    run_state = state[runs]
    outside = run_state != 0
    runs, run_state = runs[outside], run_state[outside]
    rising = runs[1:][(run_state[1:] == 1) & (run_state[:-1] == -1)]   # first sample above the band
    crossing = np.flatnonzero((x[:-1] <= centre) & (x[1:] > centre))   # last sample at/below the middle
    j = crossing[np.searchsorted(crossing, rising) - 1]
    frac = (centre - x[j]) / (x[j + 1] - x[j])
    times = t[j] + frac * (t[j + 1] - t[j])
    return _Cycles(float(centre), float(half), (j + 1).astype(np.int64), times)


def _points_per_cycle(cyc: _Cycles) -> int:
    per_cycle = float(np.median(np.diff(cyc.first))) if cyc.count else 16.0
    return int(np.clip(per_cycle, 16, 128))


def _resample(t: np.ndarray, y: np.ndarray, cyc: _Cycles, m: int) -> np.ndarray:
    """Each full cycle of y on m points of phase: shape (cycles, m)."""
    phase = (np.arange(m) + 0.5) / m
    period = np.diff(cyc.times)
    query = cyc.times[:-1, None] + phase[None, :] * period[:, None]
    return np.interp(query.ravel(), t, y).reshape(cyc.count, m)


def _cycle_amplitudes(xr: np.ndarray, centre: float) -> np.ndarray:
    m = xr.shape[1]
    basis = np.exp(-2j * np.pi * (np.arange(m) + 0.5) / m)
    return np.abs(2.0 * ((xr - centre) @ basis) / m)


def _longest_run(mask: np.ndarray) -> tuple[int, int]:
    """[start, stop) of the longest run of True (0, 0 if none)."""
    if not mask.any():
        return 0, 0
    padded = np.concatenate(([False], mask, [False])).astype(np.int8)
    edges = np.flatnonzero(np.diff(padded))
    begins, ends = edges[::2], edges[1::2]
    k = int(np.argmax(ends - begins))
    return int(begins[k]), int(ends[k])


def _harmonic_fit(t: np.ndarray, x: np.ndarray, frequency: float, dt: float):
    """Least-squares mean + fundamental + harmonics at `frequency` over (t, x), strided to at most
    FIT_WINDOW_POINTS samples (at least 16 a cycle): (fundamental amplitude, residual sum of
    squares, total sum of squares about the mean)."""
    stride = max(1, int(np.ceil(len(x) / FIT_WINDOW_POINTS)))
    stride = max(1, min(stride, int(1.0 / (frequency * dt) // 16)))
    ts, xs = t[::stride], x[::stride]
    nyquist = 0.5 / (stride * dt)
    harmonics = int(max(1, min(HARMONICS, np.floor(0.9 * nyquist / frequency))))
    z = np.exp(2j * np.pi * frequency * (ts - ts[0]))
    cols = [np.ones_like(xs)]
    zh = z.copy()
    for _ in range(harmonics):
        cols += [zh.real, zh.imag]
        zh = zh * z                      # (not in place: .real and .imag are views)
    design = np.column_stack(cols)
    # Normal equations: over whole cycles the columns are nearly orthogonal, so they are well
    # conditioned, and much cheaper than an SVD.
    coef = np.linalg.solve(design.T @ design, design.T @ xs)
    resid = xs - design @ coef
    return float(np.hypot(coef[1], coef[2])), float(resid @ resid), float(np.sum((xs - xs.mean()) ** 2))


def _sine_fit(t, x, first: np.ndarray, k0: int, k1: int, frequency: float, dt: float):
    """The sine (with harmonics) fitted over cycles [k0, k1) in windows of at most
    FIT_WINDOW_CYCLES, at most FIT_WINDOWS of them spread evenly: (median fundamental amplitude,
    fraction of the variance explained). Each window has its own phase, so a slow wander of the
    press's frequency over a long record does not spoil the fit, and the cost is bounded."""
    width = min(FIT_WINDOW_CYCLES, k1 - k0)
    starts = np.unique(np.linspace(k0, k1 - width, min(FIT_WINDOWS, k1 - k0 - width + 1)).round().astype(int))
    amps, resid, total = [], 0.0, 0.0
    for k in starts:
        a, b = int(first[k]), int(first[k + width])
        amp, r, tot = _harmonic_fit(t[a:b], x[a:b], frequency, dt)
        amps.append(amp)
        resid, total = resid + r, total + tot
    return float(np.median(amps)), (1.0 - resid / total if total > 0 else 0.0)


# --- 2. stroke --------------------------------------------------------------------------------

def stroke_conditions(time_s, displacement_m) -> Stroke:
    """Sine or random stroke, with the sine's frequency and amplitude over its steady cycles.

    The steady cycles are the longest run whose amplitude (the fundamental of each cycle) and
    period are within 1 % of the most common ones; the ramps of the press's start and stop fall
    outside it. The frequency is the slope of the crossing times over that run; the amplitude is
    the fundamental's in a least-squares fit of the fundamental and its harmonics over it (in
    windows of at most 20 cycles, each with its own phase, at most 8 of them). The
    stroke is a sine when the run has at least 2 cycles and the fit explains more than 90 % of its
    variance (and more than half of the whole moving part's); otherwise it is random, with half
    the 1–99 % range as its amplitude. A few O(n) numpy passes plus bounded fits."""
    t, x = _as_arrays(time_s, displacement_m)
    if len(x) < 3:
        raise ValueError("need at least 3 samples")
    dt = _interval(t)
    cyc = _cycles(t, x)
    reason = "fewer than 2 cycles"
    if cyc.count >= 2:
        m = _points_per_cycle(cyc)
        amp = _cycle_amplitudes(_resample(t, x, cyc, m), cyc.centre)
        period = np.diff(cyc.times)
        ordered = np.sort(amp)
        near = (np.searchsorted(ordered, ordered * (1 + STEADY_TOL), "right")
                - np.searchsorted(ordered, ordered * (1 - STEADY_TOL), "left"))
        best = np.flatnonzero(near == near.max())[-1]          # the most common amplitude (largest on ties)
        a_ref = ordered[best]
        like = np.abs(amp / a_ref - 1) <= STEADY_TOL
        p_ref = float(np.median(period[like]))
        steady = like & (np.abs(period / p_ref - 1) <= STEADY_TOL)
        k0, k1 = _longest_run(steady)
        if k1 - k0 >= 2:
            ks = np.arange(k0, k1 + 1)
            frequency = 1.0 / float(np.polyfit(ks, cyc.times[k0:k1 + 1], 1)[0])
            amplitude, explained = _sine_fit(t, x, cyc.first, k0, k1, frequency, dt)
            _, explained_all = _sine_fit(t, x, cyc.first, 0, cyc.count, frequency, dt)
            if explained > SINE_VARIANCE and explained_all > SINE_VARIANCE_ACTIVE:
                return Stroke("sine", frequency, amplitude,
                              f"from the displacement: {frequency:#.4g} Hz sine, {_mm(amplitude)} amplitude"
                              f" over {k1 - k0} steady cycles")
            reason = (f"a {frequency:#.3g} Hz sine with harmonics holds {100 * explained:.0f} % of its"
                      f" {k1 - k0} steadiest cycles' variance and {100 * explained_all:.0f} % of the whole")
        else:
            reason = f"no 2 consecutive cycles of {cyc.count} repeat in amplitude and period"
    lo, hi = _moving_part(t, x)
    p1, p99 = np.percentile(x[lo:hi], [1.0, 99.0])
    amplitude = 0.5 * float(p99 - p1)
    return Stroke("random", None, amplitude,
                  f"from the displacement: random stroke, {_mm(amplitude)} amplitude (half the 1–99 % range);"
                  f" not periodic: {reason}")


# --- rest -------------------------------------------------------------------------------------

def _speed(t: np.ndarray, x: np.ndarray, dt: float) -> tuple[np.ndarray, float]:
    """|dx/dt| as a centred difference over ±SPEED_WINDOW_S, and the speed below which the
    press is at rest (2 % of the 99th percentile, at least 5 noise sigmas of that difference)."""
    n = len(x)
    w = max(1, int(round(SPEED_WINDOW_S / dt)))
    if n <= 2 * w + 1:
        w = max(1, (n - 1) // 2)
    speed = np.empty(n)
    speed[w:n - w] = np.abs(x[2 * w:] - x[:n - 2 * w]) / (t[2 * w:] - t[:n - 2 * w])
    speed[:w], speed[n - w:] = speed[w], speed[n - w - 1]
    noise = 5.0 * np.sqrt(2.0) * smooth_signal_noise(x) / (2 * w * dt)
    return speed, max(0.02 * float(np.percentile(speed, 99.0)), noise)


def _rest_ends(t: np.ndarray, x: np.ndarray, dt: float) -> tuple[int, int]:
    """(first moving row, one past the last moving row); rests shorter than MIN_REST_S count as
    motion. (0, 0) when the press never moves."""
    speed, limit = _speed(t, x, dt)
    moving = speed > limit
    if not moving.any():
        return 0, 0
    first = int(np.argmax(moving))
    last = len(x) - int(np.argmax(moving[::-1]))
    if first * dt < MIN_REST_S:
        first = 0
    if (len(x) - last) * dt < MIN_REST_S:
        last = len(x)
    return first, last


def _moving_part(t: np.ndarray, x: np.ndarray) -> tuple[int, int]:
    lo, hi = _rest_ends(t, x, _interval(t))
    return (lo, hi) if hi - lo >= 3 else (0, len(x))


# --- 3. transients ----------------------------------------------------------------------------

@dataclass(frozen=True)
class _Comparison:
    """Consecutive cycles compared on phase: pair k is cycles k and k + 1."""

    cycles: _Cycles
    steady_cycle: np.ndarray     # amplitude and period within STEADY_TOL of the stroke's
    force_rms: np.ndarray        # rms force difference of each pair [N]
    disp_rms: np.ndarray         # rms displacement difference of each pair [m]
    force_limit: float
    disp_limit: float
    force_typical: float | None  # median force difference of the steady pairs
    agree: np.ndarray


def _compare_cycles(t, x, f, stroke: Stroke, noise_N: float | None) -> _Comparison | None:
    cyc = _cycles(t, x)
    if cyc.count < 2:
        return None
    m = _points_per_cycle(cyc)
    xr, fr = _resample(t, x, cyc, m), _resample(t, f, cyc, m)
    amp = _cycle_amplitudes(xr, cyc.centre)
    period = np.diff(cyc.times)
    a_ref = stroke.amplitude_m if stroke.amplitude_m else float(np.median(amp))
    p_ref = 1.0 / stroke.frequency_Hz if stroke.frequency_Hz else float(np.median(period))
    steady = (np.abs(amp / a_ref - 1) <= STEADY_TOL) & (np.abs(period / p_ref - 1) <= STEADY_TOL)
    d_force = np.sqrt(np.mean(np.diff(fr, axis=0) ** 2, axis=1))
    d_disp = np.sqrt(np.mean(np.diff(xr, axis=0) ** 2, axis=1))
    candidates = steady[:-1] & steady[1:]
    typical_f = float(np.median(d_force[candidates])) if candidates.any() else None
    typical_x = float(np.median(d_disp[candidates])) if candidates.any() else None
    if noise_N is not None:
        force_limit = AGREE_FACTOR * np.sqrt(2.0) * float(noise_N)
    elif typical_f is not None:
        force_limit = AGREE_FACTOR * typical_f
    else:
        force_limit = AGREE_FACTOR * np.sqrt(2.0) * noise_sigma(f)
    disp_limit = (AGREE_FACTOR * typical_x if typical_x is not None
                  else AGREE_FACTOR * np.sqrt(2.0) * smooth_signal_noise(x))
    force_limit = max(force_limit, 1e-4 * float(np.std(f)), 1e-9)
    disp_limit = max(disp_limit, 1e-4 * a_ref, 1e-12)
    agree = candidates & (d_force <= force_limit) & (d_disp <= disp_limit)
    return _Comparison(cyc, steady, d_force, d_disp, float(force_limit), float(disp_limit),
                       typical_f, agree)


def _partial_repeats(t, x, f, lo: int, hi: int, shift: float, cmp: _Comparison) -> bool:
    """Whether rows [lo, hi) before the first or after the last full cycle repeat the same phases
    one period `shift` away. They are at most a cycle long unless the record starts (or ends)
    inside the hysteresis band, which hides one crossing: then up to two."""
    if hi <= lo:
        return True
    if abs(t[hi - 1] - t[lo]) > 2.0 * abs(shift):
        return False
    rows = np.arange(lo, hi, max(1, (hi - lo) // 256))
    there = t[rows] + shift
    d_force = np.sqrt(np.mean((f[rows] - np.interp(there, t, f)) ** 2))
    d_disp = np.sqrt(np.mean((x[rows] - np.interp(there, t, x)) ** 2))
    return bool(d_force <= cmp.force_limit and d_disp <= cmp.disp_limit)


def transients(time_s, displacement_m, force_N, stroke: Stroke, *,
               noise_N: float | None = None) -> Transients:
    """The run-in at the start of a segment and the stop at its end, as [a, b) in seconds.

    Sine: consecutive cycles are compared on phase (force and displacement, rms over the cycle).
    They agree when both cycles are steady (amplitude and period within 1 % of `stroke`) and the
    differences are within 3 × their median over the steady pairs (the record's own repeatability,
    noise and slow drift included) or, given `noise_N`, within 3 × √2 · noise_N. The run-in ends
    at the start of the first cycle that agrees with the next one, so it holds any rest, the
    amplitude ramp and the force settling; the stop starts after the last cycle that agrees with
    the one before, so it holds the ramp-down, the partial last cycle and any rest. A partial
    cycle at an end that repeats its neighbour is no transient: a segment cut from the steady
    middle of a record gets None for both.

    Random: the run-in is the leading rest plus RANDOM_RUN_IN_S after motion starts, the stop
    the trailing rest (rests shorter than MIN_REST_S do not count)."""
    t, x, f = _as_arrays(time_s, displacement_m, force_N)
    if len(t) < 3:
        raise ValueError("need at least 3 samples")
    dt = _interval(t)
    end = float(t[-1] + dt)
    if stroke.kind == "sine":
        if not stroke.frequency_Hz:
            raise ValueError("a sine stroke needs its frequency")
        cmp = _compare_cycles(t, x, f, stroke, noise_N)
        if cmp is not None:
            return _sine_transients(t, x, f, cmp, end)
        lo, hi = _rest_ends(t, x, dt)
        run_in, stop = _rest_intervals(t, lo, hi, end)
        return Transients(run_in, stop, "fewer than 2 full cycles to compare: only the rests are flagged"
                          if (run_in or stop) else "fewer than 2 full cycles to compare: nothing flagged")
    return _random_transients(t, x, dt, end)


def _rest_intervals(t, lo: int, hi: int, end: float):
    if hi <= lo:
        return (float(t[0]), end), None
    run_in = (float(t[0]), float(t[lo])) if lo > 0 else None
    stop = (float(t[hi]), end) if hi < len(t) else None
    return run_in, stop


def _sine_transients(t, x, f, cmp: _Comparison, end: float) -> Transients:
    cyc, n = cmp.cycles, len(t)
    k_count = cyc.count
    period = np.diff(cyc.times)
    limits = f"{cmp.force_limit:.3g} N and {_length(cmp.disp_limit)} rms"
    if cmp.agree.any():
        k_first = int(np.argmax(cmp.agree))
        k_last = len(cmp.agree) - 1 - int(np.argmax(cmp.agree[::-1]))
        note = ""
    else:
        # All transient: keep the pair that comes closest to agreeing, and say so.
        score = np.maximum(cmp.force_rms / cmp.force_limit, cmp.disp_rms / cmp.disp_limit)
        score = np.where(cmp.steady_cycle[:-1] & cmp.steady_cycle[1:], score, score + 1e6)
        k_first = k_last = int(np.argmin(score))
        note = (f"; no two consecutive cycles repeat, so full cycles {k_first + 1}–{k_first + 2} of {k_count}"
                f" (the closest, {cmp.force_rms[k_first]:.3g} N apart) are left as steady")
    start_row = int(cyc.first[k_first])
    if k_first == 0 and _partial_repeats(t, x, f, 0, start_row, float(period[0]), cmp):
        run_in = None
    else:
        run_in = (float(t[0]), float(t[start_row])) if start_row > 0 else None
    stop_cycle = k_last + 2                      # first cycle after the last agreeing pair
    if stop_cycle < k_count:
        stop_row = int(cyc.first[stop_cycle])
        stop = (float(t[stop_row]), end)
    else:
        stop_row = int(cyc.first[k_count])
        trailing_ok = _partial_repeats(t, x, f, stop_row, n, -float(period[-1]), cmp)
        stop = None if trailing_ok or stop_row >= n else (float(t[stop_row]), end)
    if run_in is None:
        said_in = "no run-in"
    else:
        cycles_in = "" if k_first == 0 else f" and {k_first} of {k_count} full cycles"
        said_in = f"run-in {_s(run_in[0])}–{_s(run_in[1])} s (the start-up{cycles_in})"
    if stop is None:
        said_stop = "no stop"
    else:
        cycles_out = k_count - min(stop_cycle, k_count)
        what = "the partial last cycle" if cycles_out == 0 else f"{cycles_out} full cycle(s) and the end"
        said_stop = f"stop {_s(stop[0])}–{_s(stop[1])} s ({what})"
    typical = ("" if cmp.force_typical is None
               else f"steady consecutive cycles differ by {cmp.force_typical:.3g} N rms, ")
    return Transients(run_in, stop, f"{said_in}, {said_stop}; {typical}agreeing within {limits}{note}")


def _random_transients(t, x, dt: float, end: float) -> Transients:
    lo, hi = _rest_ends(t, x, dt)
    if hi <= lo:
        return Transients((float(t[0]), end), None, "at rest throughout: the whole segment is a transient")
    _, stop = _rest_intervals(t, lo, hi, end)
    run_in, note = None, "moving from the first row: no run-in"
    if lo > 0:
        motion_s = float(t[hi - 1] - t[lo])
        if motion_s > RANDOM_RUN_IN_S:
            b = int(np.searchsorted(t, t[lo] + RANDOM_RUN_IN_S))
            run_in = (float(t[0]), float(t[b]) if b < len(t) else end)
            note = f"run-in {_s(run_in[0])}–{_s(run_in[1])} s (rest, then {RANDOM_RUN_IN_S} s of motion)"
        else:
            run_in = (float(t[0]), float(t[lo]))
            note = (f"run-in {_s(run_in[0])}–{_s(run_in[1])} s (the rest only: the motion lasts"
                    f" {motion_s:.2g} s, less than {RANDOM_RUN_IN_S} s)")
    stop_note = "no stop" if stop is None else f"stop {_s(stop[0])}–{_s(stop[1])} s (rest)"
    return Transients(run_in, stop, f"random stroke: {note}, {stop_note}")


#: after a current step the field keeps moving (the coil's rise, then the fluid's response)
#: for about as long again as the current takes to settle; that much more is flagged
FIELD_LAG_FACTOR = 1.0
CURRENT_SETTLED_A = 0.01      # ... the current is settled once within this of its level


def current_settling(time_s, current_A, level_A: float) -> tuple[float, float] | None:
    """The [start, stop) interval at the start of a segment while its current is still rising
    or falling to its level (a current step), None when it starts at its level.

    A per-level model holds the current constant: the samples of a coil's rise and of the
    field following it are a transient for it, as a run-in from rest is."""
    t, i = _as_arrays(time_s, current_A)
    if t.size < 3:
        return None
    head = int(min(t.size, max(3, np.searchsorted(t, t[0] + 2.0))))   # a step's rise: < 2 s
    tol = max(CURRENT_SETTLED_A, 4.0 * smooth_signal_noise(i[:head]))
    # a short median filter: one noisy sample is not a current still moving
    off = np.abs(median_filter(i[:head], size=min(9, head), mode="nearest") - level_A) > tol
    if not off.any():
        return None
    last = int(np.flatnonzero(off)[-1])
    settled = t[min(last + 1, t.size - 1)]
    stop = settled + FIELD_LAG_FACTOR * (settled - t[0])
    return float(t[0]), float(min(stop, t[-1]))
