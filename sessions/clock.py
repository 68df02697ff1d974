"""The sample clock behind a recorded time column.

Rigs export time stamps that are exact, rounded to a coarse quantum (0.1 ms at 3004.8 Hz gives
steps of 0.3 and 0.4 ms), or jittered around a steady rate. `estimate_clock` finds the steady rate
and the time of sample 0 so the time axis can be rebuilt as `t0 + k / rate`, and refuses a column
that no steady clock explains (a gap, a change of rate, a stamp out of order) with one sentence
that says where.

    clock = estimate_clock(t)             # SampleClock(rate_Hz=3004.8, kind="quantised", ...)
    t_uniform = clock.time_s(len(t))
    clock = uniform_clock(len(t), 5000.0) # --sample-rate 5000

Everything is vectorised and O(n) in time; besides the input it holds about two float arrays of
its length at a time, so ten million stamps take well under a second.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: "uniform" when every step is within this fraction of the median step (as the importer has
#: always required).
UNIFORM_TOLERANCE = 0.01
_CHUNK = 1 << 20                 # samples per pass of the chunked loops (bounded temporaries)
_SAMPLE_STEPS = 200_000          # steps looked at to find the time-stamp quantum
_MAX_STEP_VALUES = 64            # more distinct steps than this: not a grid


class ClockError(ValueError):
    """One sentence for the user saying why the time column is not a steady clock.
    `sample` is the 0-based index of the sample it concerns, when there is one."""

    def __init__(self, message: str, sample: int | None = None):
        super().__init__(message)
        self.sample = sample


@dataclass(frozen=True)
class SampleClock:
    """A steady sample clock: sample k was taken at `t0_s + k / rate_Hz`.

    `kind` is "uniform" (every step within 1 % of the median), "quantised" (stamps rounded to a
    grid of `resolution_s`), "jittered" (stamps scattered around the clock) or "given" (from
    `--sample-rate`). `resolution_s` is the quantum of a quantised clock (None otherwise).
    `max_deviation_s` is the largest distance of a stamp from the rebuilt axis; `how` is one
    sentence for the metadata.
    """

    rate_Hz: float
    t0_s: float
    kind: str
    resolution_s: float | None
    max_deviation_s: float
    how: str
    n_samples: int = 0

    @property
    def dt_s(self) -> float:
        return 1.0 / self.rate_Hz

    def time_s(self, n: int | None = None) -> np.ndarray:
        """The rebuilt uniform time axis `t0 + k / rate` for k = 0 .. n-1 (n defaults to the
        number of stamps the clock was estimated from)."""
        n = self.n_samples if n is None else int(n)
        t = np.arange(n, dtype=np.float64)
        t /= self.rate_Hz
        t += self.t0_s
        return t


# --- formatting -------------------------------------------------------------------------------

def _duration(x: float) -> str:
    """'0.1 ms', '1 ms', '25 µs', '0.52 s': four significant digits in a readable unit."""
    ax = abs(x)
    if ax >= 1.0 or ax == 0.0:
        return f"{x:.4g} s"
    if ax >= 1e-4:
        return f"{x * 1e3:.4g} ms"
    if ax >= 1e-6:
        return f"{x * 1e6:.4g} µs"
    return f"{x * 1e9:.4g} ns"


def _stamp(x: float, dt: float) -> str:
    """A time stamp with enough decimals to tell neighbouring samples apart (at least 4)."""
    decimals = 4
    if dt > 0 and math.isfinite(dt):
        decimals = min(12, max(4, 1 - math.floor(math.log10(dt))))
    return f"{x:.{decimals}f} s"


def _rate(rate: float) -> str:
    return f"{rate:.7g} Hz"


def _count(n: int) -> str:
    return f"{n:,}"


# --- pieces -----------------------------------------------------------------------------------

def _check_order(t: np.ndarray, where: str) -> np.ndarray:
    """The steps of a finite, strictly increasing column of at least 3 stamps."""
    n = len(t)
    if n < 3:
        raise ClockError(f"{where} has only {n} sample(s); a sample clock needs at least 3")
    finite = np.isfinite(t)
    if not finite.all():
        k = int(np.argmin(finite))
        raise ClockError(f"{where} has a non-finite value at sample {k} ({t[k]})", k)
    del finite
    d = np.diff(t)
    increasing = d > 0
    if not increasing.all():
        k = int(np.argmin(increasing)) + 1
        dt = (t[-1] - t[0]) / (n - 1)
        raise ClockError(f"{where} is not strictly increasing at sample {k} "
                         f"({_stamp(t[k], dt)} after {_stamp(t[k - 1], dt)})", k)
    return d


def _median_in_place(d: np.ndarray) -> float:
    """The median of `d`, reordering `d` (no copy)."""
    m = len(d) // 2
    if len(d) % 2:
        d.partition(m)
        return float(d[m])
    d.partition([m - 1, m])
    return 0.5 * (float(d[m - 1]) + float(d[m]))


def _float_gcd(a: float, b: float, tol: float) -> float:
    """The largest quantum both are (nearly) integer multiples of; 0 when there is none
    above `tol`."""
    a, b = max(a, b), min(a, b)
    for _ in range(64):
        if b <= tol:
            return a
        r = math.fmod(a, b)
        if r <= tol or b - r <= tol:
            return b
        a, b = b, r
    return 0.0


def _nice(q: float) -> float:
    """Snap a quantum to 1, 2, 2.5 or 5 times a power of ten when it is that to 1e-6."""
    e = math.floor(math.log10(q))
    for m in (1.0, 2.0, 2.5, 5.0, 10.0):
        c = m * 10.0 ** e
        if abs(q / c - 1.0) < 1e-6:
            return c
    return q


def _grid(t: np.ndarray, d: np.ndarray, med: float) -> float | None:
    """The quantum the time stamps are rounded to, or None when they are not on a grid."""
    n = len(t)
    eps = 8 * np.finfo(float).eps * max(abs(float(t[0])), abs(float(t[-1])))   # stamp precision
    tol = max(4 * eps, 1e-9 * med)
    # The distinct step values, from up to _SAMPLE_STEPS steps spread over the record.
    s = np.sort(d[:: max(1, len(d) // _SAMPLE_STEPS)])
    breaks = np.flatnonzero(np.diff(s) > tol)
    if breaks.size >= _MAX_STEP_VALUES:
        return None
    starts = np.concatenate(([0], breaks + 1))
    values = s[starts]                         # smallest member of each cluster of equal steps
    q = float(values[0])
    for v in values[1:]:
        q = _float_gcd(q, float(v), max(tol, 1e-6 * q))
        if q < 1e-4 * med:                     # a "grid" this fine is no grid
            return None
    # Refine over ever longer stretches (each count exact while the quantum is good to far
    # better than one part in it), ending with the whole span; then check every stamp.
    j = 1
    while j < n - 1:
        j = min(n - 1, j * 64)
        q = float(t[j] - t[0]) / max(1, round(float(t[j] - t[0]) / q))
    q = _nice(q)
    limit = 1e-3 + eps / q
    t0 = float(t[0])
    for i in range(0, n, _CHUNK):
        x = t[i:i + _CHUNK] - t0
        x /= q
        frac = np.abs(x - np.rint(x))
        if frac.max() > limit:
            return None
    return q


def _fit(t: np.ndarray) -> tuple[float, float]:
    """Least-squares line t ≈ a + b·k over the sample number k; returns (a, b)."""
    n = len(t)
    km = (n - 1) / 2.0
    tm = float(t.mean())
    skt = 0.0
    for i in range(0, n, _CHUNK):
        k = np.arange(i, min(i + _CHUNK, n), dtype=np.float64)
        k -= km
        # numpy's pairwise sum, not BLAS's dot: the same bits whatever BLAS's thread count
        # (a multithreaded dot splits the sum differently with each)
        k *= t[i:i + _CHUNK] - tm
        skt += float(k.sum())
    skk = n * (n * n - 1.0) / 12.0
    b = skt / skk
    return tm - b * km, b


def _residuals(t: np.ndarray, a: float, b: float) -> tuple[float, int]:
    """Largest |t_k − (a + b·k)| and its sample k."""
    worst, at = -1.0, 0
    n = len(t)
    for i in range(0, n, _CHUNK):
        r = np.arange(i, min(i + _CHUNK, n), dtype=np.float64)
        r *= b
        r += a
        np.subtract(t[i:i + _CHUNK], r, out=r)
        np.abs(r, out=r)
        j = int(np.argmax(r))
        if r[j] > worst:
            worst, at = float(r[j]), i + j
    return worst, at


def _steady(t: np.ndarray, res: float) -> tuple[float, float] | None:
    """(a, b) of the steady clock through these stamps, or None when none explains them."""
    if len(t) < 3:
        return None
    a, b = _fit(t)
    dev, _ = _residuals(t, a, b)
    return (a, b) if dev <= _bound(t, b, res) else None


def _bound(t: np.ndarray, dt: float, res: float) -> float:
    """How far a stamp may stray from a steady clock: half an interval (jitter) or the quantum
    (rounding), whichever is larger, plus a little."""
    precision = 16 * np.finfo(float).eps * max(abs(float(t[0])), abs(float(t[-1])))
    return max(res, 0.5 * dt) + 0.02 * dt + precision


def _not_steady(t: np.ndarray, b: float, dev: float, res: float, where: str) -> ClockError:
    """The error for stamps that no steady clock explains: a change of rate, a jump, or a
    drift."""
    n = len(t)
    # The stamp farthest from the line through the first and last: where a single change of
    # rate (or a jump) happened.
    _, k = _residuals(t, float(t[0]), float(t[-1] - t[0]) / (n - 1))
    before, after = _steady(t[:k], res), _steady(t[k + 1:], res)
    if before and after:
        r1, r2 = 1.0 / before[1], 1.0 / after[1]
        if abs(r2 / r1 - 1.0) > 1e-3:
            return ClockError(f"{where} changes sample rate at sample {k} ({_stamp(t[k], b)}): "
                              f"{_rate(r1)} before, {_rate(r2)} after; split the file there", k)
        # the same rate on both sides: the clock jumps (by less than a gap of 1.5 intervals)
        a2 = after[0] - after[1] * (k + 1)
        jump = (a2 + after[1] * k) - (before[0] + before[1] * k)
        if abs(jump) > 0.5 * b:
            return ClockError(f"{where} jumps by {_duration(jump)} at sample {k} "
                              f"({_stamp(t[k], b)}) with the rate unchanged ({_rate(r1)}); split "
                              f"the file there", k)
    m = max(2, n // 10)
    r1 = m / (t[m] - t[0])
    r2 = m / (t[-1] - t[-1 - m])
    return ClockError(f"{where} does not follow a steady sample rate: stamps stray up to "
                      f"{_duration(dev)} from the best steady clock ({_rate(1.0 / b)}), which "
                      f"rounding or jitter does not explain (about {_rate(r1)} at the start, "
                      f"{_rate(r2)} at the end); resample the record")


# --- public -----------------------------------------------------------------------------------

def estimate_clock(time_s, *, where: str = "time") -> SampleClock:
    """The steady sample clock of a recorded time column (seconds), or a ClockError saying why
    there is none. `where` names the column in the messages."""
    t = np.asarray(time_s, dtype=np.float64)
    if t.ndim != 1:
        raise ClockError(f"{where} must be one column of time stamps")
    n = len(t)
    d = _check_order(t, where)
    span = float(t[-1] - t[0])
    mean_dt = span / (n - 1)
    gap_at = int(np.argmax(d))                   # before `d` loses its order
    lo, hi = float(d.min()), float(d[gap_at])
    med = _median_in_place(d)

    if hi - med <= UNIFORM_TOLERANCE * med and med - lo <= UNIFORM_TOLERANCE * med:
        del d
        rate = 1.0 / mean_dt
        dev, _ = _residuals(t, float(t[0]), mean_dt)
        # Steps within 1 % may still wander (a slow drift of the rate): the stamps stay the
        # record's time, so this is told, not refused.
        wander = (f"; the stamps stray up to {_duration(dev)} from a steady clock"
                  if dev > _bound(t, mean_dt, 0.0) else "")
        return SampleClock(rate, float(t[0]), "uniform", None, dev,
                           f"time stamps uniformly spaced; rate {_rate(rate)} from the first and "
                           f"last of {_count(n)} stamps{wander}", n)

    q = _grid(t, d, med)
    res = q or 0.0
    # A real gap: a step far beyond the steady interval (the median is within one quantum of it,
    # so a quantised clock's longest step never reaches this). Many such steps are no gaps but a
    # change of rate, told below.
    long_steps = d > 1.5 * med + res
    n_long = int(np.count_nonzero(long_steps))
    if n_long and n_long <= max(3, n // 1000):
        k = gap_at
        dt = (span - float(d[long_steps].sum())) / (n - 1 - n_long)
        more = f", and {n_long - 1} more gap(s)" if n_long > 1 else ""
        raise ClockError(f"{where} has a gap of {_stamp(hi, dt)} at {_stamp(t[k], dt)} (after "
                         f"sample {k}, {hi / dt:.0f} sample intervals of {_duration(dt)}){more}; "
                         f"split the file there or fill the gap", k)
    del long_steps
    del d

    a, b = _fit(t)
    dev, _ = _residuals(t, a, b)
    if dev > _bound(t, b, res):
        raise _not_steady(t, b, dev, res, where)
    rate = 1.0 / b
    if q is not None and dev <= q:
        return SampleClock(rate, a, "quantised", q, dev,
                           f"time stamps rounded to {_duration(q)}; rate {_rate(rate)} estimated "
                           f"from {_count(n)} stamps", n)
    return SampleClock(rate, a, "jittered", None, dev,
                       f"time stamps jittered by up to {_duration(dev)}; rate {_rate(rate)} "
                       f"estimated from {_count(n)} stamps", n)


def uniform_clock(n: int, rate_Hz: float, t0_s: float = 0.0) -> SampleClock:
    """The clock given by `--sample-rate HZ`: n samples at rate_Hz from t0_s."""
    rate = float(rate_Hz)
    if not (math.isfinite(rate) and rate > 0):
        raise ClockError(f"--sample-rate must be a positive number of Hz, not {rate_Hz!r}")
    return SampleClock(rate, float(t0_s), "given", None, 0.0,
                       f"time axis rebuilt from --sample-rate {rate:g} Hz", int(n))
