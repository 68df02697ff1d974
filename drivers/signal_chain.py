"""The measuring chain of the simulated rig: sensor offsets, noise, ADC quantisation, and the
force channel's delay relative to displacement (channel skew).

The delay is applied where it happens physically: the force channel *samples the physics* at
t − τ (the simulator evaluates the damper on a time grid shifted by τ), so any fractional-sample
delay is exact and needs no interpolation filter. Noise comes from one random stream per channel
(numpy Generator, spawned from the seed), so reading the record in blocks of any size gives
exactly the same numbers as reading it at once.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace

import numpy as np


@dataclass(frozen=True)
class AdcChannel:
    """One conditioned channel: value = quantise(true + offset + noise)."""

    range_min: float
    range_max: float
    bits: int = 16
    noise_sigma: float = 0.0
    offset: float = 0.0

    @property
    def lsb(self) -> float:
        return (self.range_max - self.range_min) / (2**self.bits)

    def convert(self, true: np.ndarray, noise: np.ndarray) -> np.ndarray:
        v = true + self.offset + self.noise_sigma * noise
        v = np.clip(v, self.range_min, self.range_max - self.lsb)
        return self.range_min + (np.floor((v - self.range_min) / self.lsb) + 0.5) * self.lsb


def _default_channels() -> dict[str, AdcChannel]:
    # Ranges of a typical rig: ±10 kN load cell, ±50 mm LVDT, ±250 mm/s encoder velocity,
    # 0–5 A current monitor; 16-bit (cDAQ NI-9237/9215 class) converters; a type K
    # thermocouple on the damper body read to 0.05 K rms (NI-9211 class).
    return {
        "force_N": AdcChannel(-10_000.0, 10_000.0, 16, noise_sigma=2.0, offset=3.0),
        "displacement_m": AdcChannel(-0.05, 0.05, 16, noise_sigma=2e-6, offset=-20e-6),
        "velocity_m_s": AdcChannel(-1.0, 1.0, 16, noise_sigma=2e-4),
        "current_A": AdcChannel(-5.0, 5.0, 16, noise_sigma=2e-3),
        "temperature_C": AdcChannel(-50.0, 250.0, 16, noise_sigma=0.05),
    }


@dataclass(frozen=True)
class SignalChain:
    channels: dict[str, AdcChannel] = field(default_factory=_default_channels)
    force_delay_s: float = 0.0        # force sampled this much later than displacement

    @classmethod
    def ideal(cls) -> SignalChain:
        """No noise, offsets or delay; 24-bit converters (for tests of the physics)."""
        return cls({k: replace(c, bits=24, noise_sigma=0.0, offset=0.0)
                    for k, c in _default_channels().items()})

    def with_delay(self, tau_s: float) -> SignalChain:
        return replace(self, force_delay_s=float(tau_s))

    def to_dict(self) -> dict:
        return {"force_delay_s": self.force_delay_s,
                "channels": {k: {**asdict(c), "lsb": c.lsb} for k, c in self.channels.items()}}


class NoiseSource:
    """One independent standard-normal stream per channel."""

    def __init__(self, seed: int, names):
        seqs = np.random.SeedSequence(int(seed)).spawn(len(names))
        self._gens = {n: np.random.Generator(np.random.PCG64(s)) for n, s in zip(names, seqs)}

    def draw(self, name: str, n: int) -> np.ndarray:
        return self._gens[name].standard_normal(n)
