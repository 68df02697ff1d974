"""Generator B's measuring chain: sensors, noise, quantisation, sampling, derived velocity.

- load cell: ±10 kN into a 16-bit ADC; coloured noise (AR(1), φ = 0.8) plus mains hum at
  50 Hz and its third harmonic (random phases per seed), and a zero offset;
- LVDT: ±25 mm into 16 bits, white noise, a zero offset (its conditioner's low-pass is the
  phase-lead case, applied on the fine grid in session.py);
- coil current monitor: the driver's current, ±5 A into 16 bits, white noise; the command is
  recorded as it was set;
- velocity: from the recorded displacement, a zero-phase differentiator (4th-order Butterworth
  low-pass run forwards and backwards, then a central difference);
- time stamps: rounded to 0.1 ms (what the rig's export file carries; a session's time axis
  is the clock they were taken on, k / rate, as the importer rebuilds it).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.signal import butter, lfilter, sosfiltfilt


@dataclass(frozen=True)
class Adc:
    lo: float
    hi: float
    bits: int = 16

    @property
    def lsb(self) -> float:
        return (self.hi - self.lo) / 2 ** self.bits

    def convert(self, v) -> np.ndarray:
        """Mid-riser quantisation, clipped to the range."""
        code = np.clip(np.floor((np.asarray(v) - self.lo) / self.lsb), 0, 2 ** self.bits - 1)
        return self.lo + (code + 0.5) * self.lsb


@dataclass(frozen=True)
class Chain:
    force_adc: Adc = Adc(-10_000.0, 10_000.0)
    force_ar: float = 0.8              # AR(1) coefficient of the load cell's noise
    force_sigma_N: float = 1.4         # its stationary standard deviation
    hum_N: float = 0.8                 # 50 Hz amplitude
    hum3_N: float = 0.25               # 150 Hz amplitude
    mains_Hz: float = 50.0
    force_offset_N: float = 6.0        # ± this, drawn per seed
    lvdt_adc: Adc = Adc(-0.025, 0.025)
    lvdt_sigma_m: float = 1.2e-6
    lvdt_offset_m: float = 20e-6       # ± this, drawn per seed
    current_adc: Adc = Adc(-5.0, 5.0)
    current_sigma_A: float = 2.5e-3
    velocity_cutoff_Hz: float = 60.0
    time_resolution_s: float = 1e-4

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class ChainNoise:
    """The chain's random parts for one recording, drawn once so that the recording with
    the effect and the one without share them."""

    force_N: np.ndarray
    lvdt_m: np.ndarray
    current_A: np.ndarray


def draw_noise(chain: Chain, n: int, rate_Hz: float, rng: np.random.Generator) -> ChainNoise:
    t = np.arange(n) / rate_Hz
    phi = chain.force_ar
    innov = rng.standard_normal(n) * chain.force_sigma_N * np.sqrt(1.0 - phi * phi)
    innov[0] = rng.standard_normal() * chain.force_sigma_N      # stationary from the start
    ar = lfilter([1.0], [1.0, -phi], innov)
    p1, p3 = rng.uniform(0.0, 2.0 * np.pi, 2)
    w = 2.0 * np.pi * chain.mains_Hz
    hum = chain.hum_N * np.sin(w * t + p1) + chain.hum3_N * np.sin(3.0 * w * t + p3)
    offset = rng.uniform(-1.0, 1.0) * chain.force_offset_N
    lvdt = rng.standard_normal(n) * chain.lvdt_sigma_m + rng.uniform(-1, 1) * chain.lvdt_offset_m
    cur = rng.standard_normal(n) * chain.current_sigma_A
    return ChainNoise(ar + hum + offset, lvdt, cur)


def zero_phase_velocity(x: np.ndarray, rate_Hz: float, cutoff_Hz: float) -> np.ndarray:
    """dx/dt by a zero-phase low-pass (Butterworth, 4th order, forwards and backwards) and a
    central difference."""
    sos = butter(4, cutoff_Hz, fs=rate_Hz, output="sos")
    smooth = sosfiltfilt(sos, x, padtype="even", padlen=min(len(x) - 1, int(3 * rate_Hz
                                                                           / cutoff_Hz)))
    return np.gradient(smooth, 1.0 / rate_Hz)


def record(chain: Chain, noise: ChainNoise, rate_Hz: float, force_N, stroke_m, coil_A,
           command_A) -> dict[str, np.ndarray]:
    """The recorded channels, SI, from the true signals at the recorded instants."""
    n = len(force_N)
    t = np.round(np.arange(n) / rate_Hz / chain.time_resolution_s) * chain.time_resolution_s
    x = chain.lvdt_adc.convert(np.asarray(stroke_m) + noise.lvdt_m)
    return {
        "time_stamp_s": t,
        "displacement_m": x,
        "velocity_m_s": zero_phase_velocity(x, rate_Hz, chain.velocity_cutoff_Hz),
        "force_N": chain.force_adc.convert(np.asarray(force_N) + noise.force_N),
        "current_A": chain.current_adc.convert(np.asarray(coil_A) + noise.current_A),
        "command_A": np.asarray(command_A, dtype=np.float64).copy(),
    }


def recorded_force(chain: Chain, noise: ChainNoise, force_N) -> np.ndarray:
    return chain.force_adc.convert(np.asarray(force_N) + noise.force_N)
