"""Safety interlocks, always armed during acquisition.

Checked on every block of samples (and on every current command before it is sent):

* stroke     |displacement| beyond the rig's stroke limit
* force      |force| beyond the load cell's safe capacity
* current    coil current (monitor or command) beyond the coil's rating
* coil_temperature   winding temperature estimated from the measured current by a first-order
             thermal model  C·dT/dt = I²·R − (T − T_amb)/R_th  (no temperature sensor needed);
             this is the coil's I²t limit with cooling
* time       acquisition running longer than allowed

A breach is reported as a `Breach`; the acquisition loop then sets the current to zero and stops
the shaker FIRST, and only then logs the event and tells the user (workbench/acquire.py).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace
from typing import Any, Mapping

import numpy as np
from scipy.signal import lfilter


@dataclass(frozen=True)
class Limits:
    stroke_m: float = 0.015               # sim rig: ±15 mm (the protocol strokes ±10 mm)
    force_N: float = 5000.0               # load-cell safe load
    current_A: float = 1.5                # coil rating
    coil_resistance_ohm: float = 3.5      # the paper's coil: 200 turns, 3.5 Ω
    coil_thermal_resistance_K_W: float = 8.0
    coil_thermal_time_constant_s: float = 600.0
    coil_ambient_C: float = 25.0
    coil_temperature_C: float = 110.0     # class B insulation with margin
    max_duration_s: float = 4 * 3600.0

    def to_dict(self) -> dict[str, float]:
        return asdict(self)

    def updated(self, overrides: Mapping[str, float] | None) -> "Limits":
        """A copy with some limits replaced (protocol [limits] or rig configuration)."""
        if not overrides:
            return self
        known = {f.name for f in fields(self)}
        unknown = set(overrides) - known
        if unknown:
            raise ValueError(f"unknown safety limit(s) {', '.join(sorted(unknown))}; "
                             f"known: {', '.join(sorted(known))}")
        return replace(self, **{k: float(v) for k, v in overrides.items()})


@dataclass(frozen=True)
class Breach:
    kind: str
    time_s: float
    value: float
    limit: float
    message: str

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


class Interlocks:
    """Stateful checker (the coil temperature integrates over the session)."""

    def __init__(self, limits: Limits | None = None):
        self.limits = limits or Limits()
        self.coil_temperature_C = self.limits.coil_ambient_C
        self._last_t: float | None = None

    def check_command(self, current_A: float, time_s: float) -> Breach | None:
        """Refuse a current command over the coil rating before it reaches the driver."""
        lim = self.limits.current_A
        if abs(current_A) > lim:
            return Breach("current", time_s, float(current_A), lim,
                          f"commanded coil current {current_A:g} A exceeds the {lim:g} A limit; "
                          f"the command was not sent")
        return None

    def _first(self, t: np.ndarray, values: np.ndarray, limit: float, kind: str, what: str,
               unit: str, scale: float = 1.0) -> Breach | None:
        over = np.abs(values) > limit
        if not over.any():
            return None
        k = int(np.argmax(over))
        v = float(values[k])
        return Breach(kind, float(t[k]), v, limit,
                      f"{what} {v * scale:.4g} {unit} at t = {t[k]:.3f} s exceeded the "
                      f"{limit * scale:.4g} {unit} limit")

    def check(self, time_s: np.ndarray, data: Mapping[str, np.ndarray]) -> Breach | None:
        """The first breach in a block (by sample time), or None. Updates the thermal model."""
        lim = self.limits
        t = np.asarray(time_s, dtype=float)
        found = []
        if "displacement_m" in data:
            found.append(self._first(t, data["displacement_m"], lim.stroke_m, "stroke",
                                     "stroke", "mm", 1e3))
        if "force_N" in data:
            found.append(self._first(t, data["force_N"], lim.force_N, "force", "force", "N"))
        current = data.get("current_A", data.get("command_A"))
        if current is not None:
            found.append(self._first(t, current, lim.current_A, "current", "coil current", "A"))
            found.append(self._thermal(t, np.asarray(current, dtype=float)))
        if t.size and t[-1] > lim.max_duration_s:
            k = int(np.argmax(t > lim.max_duration_s))
            found.append(Breach("time", float(t[k]), float(t[k]), lim.max_duration_s,
                                f"acquisition ran {t[k]:.0f} s, beyond the "
                                f"{lim.max_duration_s:.0f} s time limit"))
        found = [b for b in found if b is not None]
        return min(found, key=lambda b: b.time_s) if found else None

    def _thermal(self, t: np.ndarray, current: np.ndarray) -> Breach | None:
        """First-order thermal model, exact for a uniformly sampled block (hardware clock)."""
        lim = self.limits
        if t.size == 0:
            return None
        if t.size > 1:
            dt = float(np.median(np.diff(t)))
        else:
            dt = float(t[0] - self._last_t) if self._last_t is not None else 0.0
        self._last_t = float(t[-1])
        rise = current**2 * lim.coil_resistance_ohm * lim.coil_thermal_resistance_K_W
        a = float(np.exp(-max(dt, 0.0) / lim.coil_thermal_time_constant_s))
        # T_k = a·T_{k-1} + (1 − a)·(T_amb + rise_k), as a one-pole filter carrying its state
        temps, _ = lfilter([1.0 - a], [1.0, -a], lim.coil_ambient_C + rise,
                           zi=[a * self.coil_temperature_C])
        self.coil_temperature_C = float(temps[-1])
        over = temps > lim.coil_temperature_C
        if not over.any():
            return None
        k = int(np.argmax(over))
        return Breach("coil_temperature", float(t[k]), float(temps[k]), lim.coil_temperature_C,
                      f"estimated coil temperature {temps[k]:.0f} °C at t = {t[k]:.1f} s exceeded "
                      f"the {lim.coil_temperature_C:.0f} °C limit (too much current for too long)")

    def steady_temperature_C(self, current_A: float) -> float:
        lim = self.limits
        return lim.coil_ambient_C + current_A**2 * lim.coil_resistance_ohm * lim.coil_thermal_resistance_K_W


