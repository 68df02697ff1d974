"""Ride comfort by ISO 2631-1:1997 (vertical, seated): Wk weighting and its metrics.

Wk = band limit (2nd-order high-pass f1 0.4 Hz and low-pass f2 100 Hz, Q 1/√2)
   × acceleration–velocity transition (f3 = f4 12.5 Hz, Q4 0.63)
   × upward step (f5 2.37 Hz, Q5 0.91, f6 3.35 Hz, Q6 0.91)        (REFERENCE §4)

Two realisations of the analogue Wk:
- `method="fft"` (default): the record, zero-padded by ≥ 10 s, is multiplied in the frequency
  domain by the analogue response; this is the causal filter's output (the padding takes the
  impulse response's tail; pre-echo of a step < 1e-4) with no frequency warping, so it matches
  the tabled factors within 0.3 % at any sample rate above 200 Hz (tested with sines at 1 kHz
  and 500 Hz).
- `method="iir"`: second-order sections, each the bilinear transform of an analogue section
  prewarped at its own characteristic frequency, for streaming. Warping of the 100 Hz low-pass
  and the 12.5 Hz transition makes it 1.1 % low at 80 Hz at 1 kHz and 5 % low at 500 Hz;
  within 1 % up to 31.5 Hz at 1 kHz. Use it at ≥ 2 kHz for the whole band (0.12 %).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from functools import lru_cache

import numpy as np
from scipy import signal

F1, F2 = 0.4, 100.0
F3 = F4 = 12.5
Q4 = 0.63
F5, Q5, F6, Q6 = 2.37, 0.91, 3.35, 0.91
Q12 = 1.0 / math.sqrt(2.0)

#: ISO 2631-1 Table 3 Wk factors (REFERENCE §4), frequency Hz → factor.
WK_TABLE = {0.5: 0.418, 1.0: 0.482, 2.0: 0.531, 4.0: 0.967, 5.0: 1.039, 6.3: 1.054, 8.0: 1.036,
            10.0: 0.988, 16.0: 0.768, 31.5: 0.405, 80.0: 0.132}

#: Comfort reactions (ISO 2631-1 Annex C), a_w bounds m/s²; the bands overlap on purpose.
COMFORT_SCALE = (("not uncomfortable", 0.0, 0.315), ("a little uncomfortable", 0.315, 0.63),
                 ("fairly uncomfortable", 0.5, 1.0), ("uncomfortable", 0.8, 1.6),
                 ("very uncomfortable", 1.25, 2.5), ("extremely uncomfortable", 2.0, math.inf))


def _sections():
    """Analogue sections as (numerator, denominator) in s, each with its prewarp frequency."""
    w1, w2, w3, w4, w5, w6 = (2 * math.pi * f for f in (F1, F2, F3, F4, F5, F6))
    return [
        # high-pass: s² / (s² + ω1/Q·s + ω1²)
        ([1.0, 0.0, 0.0], [1.0, w1 / Q12, w1**2], F1),
        # low-pass: ω2² / (s² + ω2/Q·s + ω2²)
        ([0.0, 0.0, w2**2], [1.0, w2 / Q12, w2**2], F2),
        # a-v transition: (1 + s/ω3) / (1 + s/(Q4ω4) + s²/ω4²), written in s-polynomials
        ([0.0, w4**2 / w3, w4**2], [1.0, w4 / Q4, w4**2], F4),
        # upward step: (s² + ω5/Q5·s + ω5²) / (s² + ω6/Q6·s + ω6²), gain (f5/f6)² → 1
        ([1.0, w5 / Q5, w5**2], [1.0, w6 / Q6, w6**2], math.sqrt(F5 * F6)),
    ]


def wk_analog(freq_Hz) -> np.ndarray:
    """Complex analogue Wk at the given frequencies."""
    f = np.asarray(freq_Hz, dtype=float)
    w = 2 * np.pi * f.reshape(-1)
    h = np.ones(w.shape, dtype=complex)
    for num, den, _ in _sections():
        h *= signal.freqs(num, den, worN=w)[1]
    return h.reshape(f.shape)


def wk_sos(fs_Hz: float) -> np.ndarray:
    """Second-order sections of the digital Wk filter at sample rate fs."""
    if fs_Hz <= 2 * F2:
        raise ValueError(f"Wk needs a sample rate above {2 * F2:g} Hz, got {fs_Hz:g}")
    sos = []
    for num, den, f_warp in _sections():
        b, a = _bilinear_prewarped(num, den, fs_Hz, f_warp)
        sos.append(np.concatenate([b / a[0], a / a[0]]))
    return np.array(sos)


def _bilinear_prewarped(num, den, fs, f_warp):
    # Substitute s → k·(z − 1)/(z + 1) with k = ω_w / tan(ω_w / (2 fs)), so the digital
    # response equals the analogue one exactly at f_warp.
    ww = 2 * math.pi * f_warp
    k = ww / math.tan(ww / (2 * fs))
    # scipy.signal.bilinear uses k = 2·fs; an equivalent sample rate gives our k.
    return signal.bilinear(num, den, fs=k / 2.0)


def wk_digital_response(freq_Hz, fs_Hz: float) -> np.ndarray:
    f = np.asarray(freq_Hz, dtype=float)
    _, h = signal.sosfreqz(wk_sos(fs_Hz), worN=f.reshape(-1), fs=fs_Hz)
    return h.reshape(f.shape)


PAD_S = 10.0


@lru_cache(maxsize=16)
def _wk_on_grid(m: int, fs_Hz: float) -> np.ndarray:
    h = wk_analog(np.fft.rfftfreq(m, 1.0 / fs_Hz))
    h.setflags(write=False)
    return h


def weight(accel_m_s2: np.ndarray, fs_Hz: float, method: str = "fft") -> np.ndarray:
    """Wk-weighted acceleration along axis 0 (causal; the record starts from rest)."""
    a = np.asarray(accel_m_s2, dtype=float)
    if method == "iir":
        return signal.sosfilt(wk_sos(fs_Hz), a, axis=0)
    if method != "fft":
        raise ValueError(f"unknown Wk method {method!r}; use 'fft' or 'iir'")
    if fs_Hz <= 2 * F2:
        raise ValueError(f"Wk needs a sample rate above {2 * F2:g} Hz, got {fs_Hz:g}")
    n = a.shape[0]
    m = 1 << int(math.ceil(math.log2(n + int(PAD_S * fs_Hz))))
    h = _wk_on_grid(m, float(fs_Hz))
    shape = (-1,) + (1,) * (a.ndim - 1)
    out = np.fft.irfft(np.fft.rfft(a, m, axis=0) * h.reshape(shape), m, axis=0)
    return out[:n]


def running_rms(a_w: np.ndarray, fs_Hz: float, window_s: float = 1.0) -> np.ndarray:
    """Linear-integration running r.m.s. over the trailing `window_s` (ISO 2631-1 §6.3.1)."""
    a2 = np.asarray(a_w, dtype=float) ** 2
    n = max(1, int(round(window_s * fs_Hz)))
    c = np.concatenate([[0.0], np.cumsum(a2)])
    idx = np.arange(1, a2.size + 1)
    lo = np.maximum(0, idx - n)
    # Until a full window has elapsed, divide by the full window (the meter started at rest).
    return np.sqrt(np.maximum(c[idx] - c[lo], 0.0) / n)


def comfort_class(a_w_m_s2: float) -> str:
    """The ISO 2631-1 Annex C reaction(s) for an overall a_w; overlaps are joined by ' / '."""
    names = [name for name, lo, hi in COMFORT_SCALE if lo <= a_w_m_s2 < hi]
    return " / ".join(names)


@dataclass(frozen=True)
class BodyMetrics:
    """Comfort numbers of one body's vertical acceleration (m/s², VDV m/s^1.75)."""

    peak_m_s2: float          # max |a| unweighted
    rms_m_s2: float           # unweighted r.m.s.
    a_w_m_s2: float           # Wk-weighted r.m.s. over the record
    mtvv_m_s2: float          # max of the 1 s running r.m.s. of a_w
    vdv_m_s175: float         # (∫ a_w⁴ dt)^¼
    crest_factor: float       # max |a_w| / a_w
    weighted_peak_m_s2: float
    comfort: str

    def to_dict(self) -> dict:
        return asdict(self)

    @property
    def crest_exceeds_9(self) -> bool:
        """ISO 2631-1: above 9 the r.m.s. method underestimates; use MTVV and VDV."""
        return self.crest_factor > 9.0


def body_metrics(accel_m_s2: np.ndarray, fs_Hz: float, weighted: np.ndarray | None = None
                 ) -> BodyMetrics:
    """Metrics of one acceleration record; pass `weighted` if a_w(t) is already computed."""
    a = np.asarray(accel_m_s2, dtype=float)
    aw = weight(a, fs_Hz) if weighted is None else weighted
    a_w = float(np.sqrt(np.mean(aw**2)))
    mtvv = float(np.max(running_rms(aw, fs_Hz)))
    vdv = float((np.sum(aw**4) / fs_Hz) ** 0.25)
    wpk = float(np.max(np.abs(aw)))
    return BodyMetrics(peak_m_s2=float(np.max(np.abs(a))), rms_m_s2=float(np.sqrt(np.mean(a**2))),
                       a_w_m_s2=a_w, mtvv_m_s2=mtvv, vdv_m_s175=vdv,
                       crest_factor=wpk / a_w if a_w > 0 else float("nan"),
                       weighted_peak_m_s2=wpk, comfort=comfort_class(a_w))


@dataclass(frozen=True)
class RideMetrics:
    """Comfort for every body plus the handling/safety numbers of the suspension and tyre."""

    bodies: dict
    travel_max_m: float           # max extension (xs − xu)
    travel_min_m: float           # max compression (negative)
    travel_rms_m: float
    tyre_load_rms_N: float        # dynamic tyre load r.m.s.
    tyre_load_peak_N: float       # max |dynamic tyre load|
    tyre_load_ratio_rms: float    # r.m.s. dynamic / static tyre load
    wheel_lift: bool              # dynamic load ever below −static (the tyre leaves the road)
    damper_force_peak_N: float

    def to_dict(self) -> dict:
        out = asdict(self)
        out["bodies"] = {k: v.to_dict() for k, v in self.bodies.items()}
        return out


def ride_metrics(result) -> RideMetrics:
    """Metrics of a `SimResult` (every body, suspension travel, tyre load)."""
    from workbench.vehicle.model import BODIES

    fs = 1.0 / result.dt_s
    aw = weight(result.accel_m_s2, fs)          # all bodies in one transform
    bodies = {name: body_metrics(result.accel_m_s2[:, i], fs, aw[:, i])
              for i, name in enumerate(BODIES)}
    travel = result.suspension_travel_m
    tyre = result.tyre_force_N
    static = result.vehicle.static_tyre_load_N
    return RideMetrics(bodies=bodies, travel_max_m=float(travel.max()),
                       travel_min_m=float(travel.min()),
                       travel_rms_m=float(np.sqrt(np.mean(travel**2))),
                       tyre_load_rms_N=float(np.sqrt(np.mean(tyre**2))),
                       tyre_load_peak_N=float(np.max(np.abs(tyre))),
                       tyre_load_ratio_rms=float(np.sqrt(np.mean(tyre**2)) / static),
                       wheel_lift=bool(np.min(tyre) < -static),
                       damper_force_peak_N=float(np.max(np.abs(result.damper_force_N))))
