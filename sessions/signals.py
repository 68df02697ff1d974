"""Signal conditioning: derivatives without phase lag, and current levels from a noisy channel."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import median_filter
from scipy.signal import savgol_filter


def sample_interval(time_s: np.ndarray) -> float:
    """The sample interval of a uniformly sampled record; raises if it is not one.

    Steps within 1 % of the median are uniform. Stamps that a steady clock wrote rounded (a rig
    exporting 0.1 ms stamps at 800 Hz: steps of 1.2 and 1.3 ms) are too: the interval is the
    clock's (`sessions.clock.estimate_clock`), since the samples themselves are evenly spaced."""
    t = np.asarray(time_s, dtype=float)
    dt = np.diff(t)
    if dt.size == 0 or np.any(dt <= 0):
        raise ValueError("time must be strictly increasing with at least 2 samples")
    dt_s = float(np.median(dt))
    if np.max(np.abs(dt - dt_s)) <= 0.01 * dt_s + 1e-9:
        return dt_s
    from sessions.clock import ClockError, estimate_clock
    try:
        clock = estimate_clock(t)
    except ClockError:
        clock = None
    # a rounding quantum well below the step, and every stamp within half a quantum of the
    # clock (a handful of uneven stamps can pass for a coarse grid: not a clock)
    if (clock is None or clock.kind != "quantised" or clock.resolution_s > 0.25 * clock.dt_s
            or clock.max_deviation_s > 0.51 * clock.resolution_s):
        raise ValueError("record is not uniformly sampled; resample it first")
    return clock.dt_s


def _window_samples(window_s: float, dt_s: float, polyorder: int, n: int) -> int:
    w = max(polyorder + 2, int(round(window_s / dt_s)))
    w += (w + 1) % 2          # odd
    return min(w, n - 1 if n % 2 == 0 else n)


def derivative(time_s: np.ndarray, signal: np.ndarray, order: int = 1, window_s: float = 0.02,
               polyorder: int = 3) -> np.ndarray:
    """d^order signal / dt^order by a centred Savitzky–Golay filter (zero phase lag).

    `window_s` sets the smoothing span; 20 ms suits strokes up to about 10 Hz. Use a longer
    window for the second derivative of noisy data.
    """
    dt_s = sample_interval(time_s)
    y = np.asarray(signal, dtype=float)
    w = _window_samples(window_s, dt_s, max(polyorder, order), len(y))
    if w <= max(polyorder, order):
        if order == 0:
            return y.copy()
        return np.gradient(y, dt_s, edge_order=2) if order == 1 else np.gradient(
            np.gradient(y, dt_s, edge_order=2), dt_s, edge_order=2)
    return savgol_filter(y, w, max(polyorder, order), deriv=order, delta=dt_s, mode="interp")


def smoothed(time_s: np.ndarray, signal: np.ndarray, window_s: float = 0.02) -> np.ndarray:
    """The signal through a zero-lag Savitzky–Golay filter over the derivatives' window, of
    degree 5: it passes a 10 Hz stroke to 2e-6 of its amplitude (degree 3: 7e-4) and keeps
    0.41 of white noise at 1 kHz (degree 3: 0.33)."""
    return derivative(time_s, signal, 0, window_s, polyorder=5)


def smoothed_in_blocks(time_s: np.ndarray, signal: np.ndarray, blocks, window_s: float = 0.02
                       ) -> np.ndarray:
    """`smoothed` over each (start, stop) block on its own, so that a break in the record is
    never smeared; a block that is too short or not uniformly sampled is left as it is."""
    out = np.array(signal, dtype=float)
    for lo, hi in blocks:
        if hi - lo > 8:
            try:
                out[lo:hi] = smoothed(time_s[lo:hi], out[lo:hi], window_s)
            except ValueError:
                pass
    return out


def quiet_near_zero(time_s: np.ndarray, velocity: np.ndarray, window_s: float,
                    noise_multiple: float = 30.0) -> np.ndarray:
    """A velocity record with its noise taken out where the velocity itself is small: a
    zero-lag smoothing of degree 3 over `window_s` blended in with the weight exp(−(v/v_b)²),
    v_b = `noise_multiple` × the channel's noise (robust sigma of the velocity less its
    smoothing). At a reversal a seal's friction turns over within a fraction of a mm/s, so a
    tenth of a mm/s of noise there is tens of newtons of model error; away from it the stroke
    passes as recorded. A noiseless channel moves by no more than the smoothing's own error
    near zero (a 4 Hz stroke: 10⁻³ of the velocity); one not uniformly sampled is left as it
    is."""
    v = np.asarray(velocity, dtype=float)
    try:
        slow = derivative(time_s, v, 0, window_s=window_s, polyorder=3)
    except ValueError:
        return v.copy()
    noise = v - slow
    sigma = 1.4826 * float(np.median(np.abs(noise - np.median(noise))))
    if sigma <= 0.0:
        return v.copy()
    return v - noise * np.exp(-(slow / (noise_multiple * sigma)) ** 2)


def velocity_and_acceleration(time_s, displacement_m, window_s: float = 0.02):
    """Velocity and acceleration from LVDT displacement, both without phase lag."""
    v = derivative(time_s, displacement_m, 1, window_s)
    a = derivative(time_s, displacement_m, 2, 2.0 * window_s)
    return v, a


@dataclass(frozen=True)
class Level:
    start: int            # first sample index
    stop: int             # one past the last sample
    current_A: float      # median current over the level

    @property
    def length(self) -> int:
        return self.stop - self.start


def smooth_signal_noise(*pieces: np.ndarray) -> float:
    """Robust white-noise sigma from the second differences (MAD) of one or more pieces of a
    channel: blind to a smooth, oversampled signal, where first differences would still see its
    slope (a stroke at kHz rates moves its second difference by ~A·ω²·dt²). Coloured (low-pass)
    noise reads lower than its RMS."""
    d2 = [np.diff(np.asarray(p, dtype=float), 2) for p in pieces if len(p) > 3]
    if not d2:
        return 0.0
    d2 = np.concatenate(d2)
    return float(1.4826 * np.median(np.abs(d2 - np.median(d2))) / np.sqrt(6.0))


def noise_sigma(signal: np.ndarray) -> float:
    """Robust white-noise sigma from the first differences (MAD), insensitive to steps."""
    d = np.diff(np.asarray(signal, dtype=float))
    if d.size == 0:
        return 0.0
    return float(1.4826 * np.median(np.abs(d - np.median(d))) / np.sqrt(2.0))


def detect_levels(current_A: np.ndarray, *, min_step_A: float = 0.05, min_samples: int = 50,
                  smooth_samples: int = 25) -> list[Level]:
    """Split a noisy current record into constant levels.

    A level changes where the median-filtered current moves by more than the step threshold
    (the larger of `min_step_A` and 8 noise sigmas) from the level's running median; levels
    shorter than `min_samples` merge into a neighbour, and neighbours closer than the threshold
    merge. So ±0.01 A of noise never splits a level, while 0.25 A steps always do.
    """
    i = np.asarray(current_A, dtype=float)
    n = len(i)
    if n == 0:
        return []
    threshold = max(min_step_A, 8.0 * noise_sigma(i))
    smooth = median_filter(i, size=max(1, min(smooth_samples, n)), mode="nearest")
    edges = _level_edges(smooth, threshold)
    levels = [Level(a, b, float(np.median(i[a:b]))) for a, b in zip(edges[:-1], edges[1:])]
    return _merge_levels(i, levels, threshold, min_samples)


def _level_edges(smooth: np.ndarray, threshold: float) -> list[int]:
    """Where `smooth` leaves the band ±threshold about the current anchor (the value at the last
    edge), the anchor moving to each new edge: [0, edges..., n].

    Equivalent to scanning every sample, but the scan runs from edge to edge: each search looks
    at a block after the anchor with numpy and doubles the block until it finds the next edge,
    so the work is linear in the record and the Python loop runs once per edge."""
    n = len(smooth)
    edges = [0]
    pos, anchor, block = 0, smooth[0], 256
    while pos < n - 1:
        lo, size, found = pos + 1, block, -1
        while lo < n:
            hi = min(n, lo + size)
            out = np.abs(smooth[lo:hi] - anchor) > threshold
            k = int(np.argmax(out))
            if out[k]:
                found = lo + k
                break
            lo, size = hi, 2 * size
        if found < 0:
            break
        block = max(16, 2 * (found - pos))
        edges.append(found)
        pos, anchor = found, smooth[found]
    edges.append(n)
    return edges


def _merge_levels(i: np.ndarray, levels: list[Level], threshold: float,
                  min_samples: int) -> list[Level]:
    """Merge, first to last, each level that is shorter than `min_samples` or within the threshold
    of the next one into a neighbour (into the next one when close or first, the last level into
    the one before it, else into the neighbour nearer in current) until none is left to merge.

    A merge at positions k, j only changes whether the level just before them merges, so the scan
    steps back one level after each merge instead of starting again: `done` holds the levels
    already passed, `todo` (reversed) the level under scan and those after it."""
    done: list[Level] = []
    todo = levels[::-1]
    while todo and len(done) + len(todo) > 1:
        lev = todo[-1]
        nxt = todo[-2] if len(todo) > 1 else None
        short = lev.length < min_samples
        close = nxt is not None and abs(nxt.current_A - lev.current_A) <= threshold
        if not (short or close):
            done.append(todo.pop())
            continue
        if nxt is None:
            take_next = False
        elif not done or close:
            take_next = True
        else:
            prev = done[-1]
            take_next = not abs(prev.current_A - lev.current_A) < abs(nxt.current_A - lev.current_A)
        todo.pop()
        other = todo.pop() if take_next else done.pop()
        a, b = min(lev.start, other.start), max(lev.stop, other.stop)
        todo.append(Level(a, b, float(np.median(i[a:b]))))
        if done:
            todo.append(done.pop())
    return done + todo[::-1]


def segment_index(levels: list[Level], n: int) -> np.ndarray:
    """Per-sample segment number (0, 1, ...) from detected levels."""
    seg = np.empty(n, dtype=np.int32)
    for k, lev in enumerate(levels):
        seg[lev.start:lev.stop] = k
    return seg
