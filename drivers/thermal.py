"""The simulated rig's temperature channel: a lumped thermal model of the damper body.

    C·dT/dt = P_damper + I²·R_coil − (T − T_ambient)·C/τ

P_damper = F·v is the power the damper absorbs from the stroke (its dissipation; the gas
spring's reversible share averages out over a cycle), I²·R the coil's Joule heat, C the heat
capacity of body and oil and τ the cooling time constant. The power is held over each sample
interval and the equation integrated exactly, sample by sample, carrying T from block to block,
so any block sizes give the same temperatures.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from scipy.signal import lfilter


@dataclass(frozen=True)
class ThermalModel:
    ambient_C: float = 25.0
    heat_capacity_J_K: float = 2000.0      # ≈ 3 kg of steel and 0.3 kg of oil
    cooling_time_s: float = 900.0
    coil_resistance_ohm: float = 3.5       # the source paper's coil

    def __post_init__(self):
        for name in ("heat_capacity_J_K", "cooling_time_s", "coil_resistance_ohm"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"thermal model {name} must be a positive finite number")
        if not math.isfinite(self.ambient_C):
            raise ValueError("thermal model ambient_C must be finite")

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


class ThermalState:
    """T of the damper body, advanced block by block."""

    def __init__(self, model: ThermalModel, dt_s: float):
        self.model = model
        self.a = math.exp(-dt_s / model.cooling_time_s)
        # the rise r = T − T_amb obeys r[n+1] = a·r[n] + g·P[n] (P held over the interval)
        self.gain = (1.0 - self.a) * model.cooling_time_s / model.heat_capacity_J_K
        self.next_rise_K = 0.0           # the rise at the next sample to be produced

    def advance(self, force_N: np.ndarray, velocity_m_s: np.ndarray,
                current_A: np.ndarray) -> np.ndarray:
        """Temperature (°C) at each sample, reached with the heat of the samples before it."""
        m = self.model
        power = (np.asarray(force_N, dtype=float) * np.asarray(velocity_m_s, dtype=float)
                 + m.coil_resistance_ohm * np.asarray(current_A, dtype=float) ** 2)
        if power.size == 0:
            return np.zeros(0)
        after = lfilter([self.gain], [1.0, -self.a], power,
                        zi=np.array([self.a * self.next_rise_K]))[0]   # r[n + 1]
        rise = np.concatenate(([self.next_rise_K], after[:-1]))
        self.next_rise_K = float(after[-1])
        return m.ambient_C + rise
