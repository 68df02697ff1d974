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

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

import numpy as np

from workbench.errors import UserError


class LimitError(UserError, ValueError):
    """A safety limit that is not a sane number, or a request to loosen one; one line."""


#: Each limit's unit and the absolute range any rig (built-in or configured) may set it in,
#: lo < value ≤ hi: positive for all but the ambient temperature (°C). A protocol may only move
#: a limit towards safety from its rig's value.
UNITS = {"stroke_m": "m", "force_N": "N", "current_A": "A", "coil_resistance_ohm": "Ω",
         "coil_thermal_resistance_K_W": "K/W", "coil_thermal_time_constant_s": "s",
         "coil_ambient_C": "°C", "coil_temperature_C": "°C", "max_duration_s": "s"}
BOUNDS = {"stroke_m": (0.0, 0.5), "force_N": (0.0, 1e6), "current_A": (0.0, 20.0),
          "coil_resistance_ohm": (0.01, 1e4), "coil_thermal_resistance_K_W": (0.01, 1e3),
          "coil_thermal_time_constant_s": (0.0, 1e5), "coil_ambient_C": (-50.0, 80.0),
          "coil_temperature_C": (0.0, 250.0), "max_duration_s": (0.0, 7 * 86400.0)}
# Raising these makes the thermal model predict a hotter coil, so it trips sooner; for every
# other limit the lower value is the safer one.
SAFER_WHEN_HIGHER = frozenset({"coil_resistance_ohm", "coil_thermal_resistance_K_W",
                               "coil_ambient_C"})
# Slack for values that went through a unit conversion (a GUI's 15.0 mm × 1e-3).
_ROUNDING = 1e-9


def limit_number(name: str, value: Any, who: str = "safety limit") -> float:
    """`value` as a float if it is a real, finite number; else LimitError naming it."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise LimitError(f"{who} {name} = {value!r} is not a number")
    try:
        v = float(value)
    except OverflowError:
        v = math.inf
    if not math.isfinite(v):
        raise LimitError(f"{who} {name} = {v} is not a finite number")
    return v


@dataclass(frozen=True)
class Limits:
    """The interlocks' thresholds (SI). Every instance is checked: finite, inside `BOUNDS`,
    and the coil temperature limit above the ambient temperature."""

    stroke_m: float = 0.015               # sim rig: ±15 mm (the protocol strokes ±10 mm)
    force_N: float = 5000.0               # load-cell safe load
    current_A: float = 1.5                # coil rating
    coil_resistance_ohm: float = 3.5      # the paper's coil: 200 turns, 3.5 Ω
    coil_thermal_resistance_K_W: float = 8.0
    coil_thermal_time_constant_s: float = 600.0
    coil_ambient_C: float = 25.0
    coil_temperature_C: float = 110.0     # class B insulation with margin
    max_duration_s: float = 4 * 3600.0

    def __post_init__(self):
        for f in fields(self):
            v = limit_number(f.name, getattr(self, f.name))
            lo, hi = BOUNDS[f.name]
            if not lo < v <= hi:
                unit = UNITS[f.name]
                raise LimitError(f"safety limit {f.name} = {v:g} {unit} must be > {lo:g} {unit} "
                                 f"and ≤ {hi:g} {unit}")
            object.__setattr__(self, f.name, v)
        if self.coil_temperature_C <= self.coil_ambient_C:
            raise LimitError(f"safety limit coil_temperature_C = {self.coil_temperature_C:g} °C "
                             f"is not above coil_ambient_C = {self.coil_ambient_C:g} °C")

    def to_dict(self) -> dict[str, float]:
        return asdict(self)

    def _overrides(self, overrides: Mapping[str, Any], who: str) -> dict[str, float]:
        if not isinstance(overrides, Mapping):
            raise LimitError(f"{who} must be a table of name = number")
        known = {f.name for f in fields(self)}
        unknown = [k for k in overrides if k not in known]
        if unknown:
            raise LimitError(f"unknown safety limit(s) {', '.join(sorted(map(repr, unknown)))} "
                             f"in {who}; known: {', '.join(sorted(known))}")
        return {k: limit_number(k, v, who) for k, v in overrides.items()}

    def updated(self, overrides: Mapping[str, Any] | None, *, who: str = "limits") -> Limits:
        """A copy with some limits replaced, each checked as in `__post_init__`. For a rig's
        own configuration; what may only tighten (a protocol, a GUI) uses `tightened`."""
        if not overrides:
            return self
        return self._replaced(self._overrides(overrides, who), who)

    def _replaced(self, values: Mapping[str, float], who: str) -> Limits:
        try:
            return replace(self, **values)
        except LimitError as exc:
            raise LimitError(f"{who}: {exc}") from None

    def tightened(self, overrides: Mapping[str, Any] | None, *, who: str = "protocol [limits]",
                  owner: str = "the rig's",
                  rule: str = "a protocol may only tighten limits") -> Limits:
        """A copy with some limits moved towards safety; LimitError (one line naming the limit)
        for any that would loosen this ceiling, or that is not a sane number."""
        if not overrides:
            return self
        new = {}
        for name, v in self._overrides(overrides, who).items():
            ceiling = getattr(self, name)
            unit = UNITS[name]
            higher = name in SAFER_WHEN_HIGHER
            slack = _ROUNDING * max(abs(ceiling), 1.0)
            if (v < ceiling - slack) if higher else (v > ceiling + slack):
                hint = (f" (a lower {name} lets the coil run hotter than the model predicts)"
                        if higher else "")
                raise LimitError(f"{who} {name} = {v:g} {unit} would loosen {owner} {ceiling:g} "
                                 f"{unit} limit{hint}; {rule}")
            if not higher and v <= 0:
                raise LimitError(f"{who} {name} = {v:g} {unit} must be positive")
            new[name] = max(v, ceiling) if higher else min(v, ceiling)
        return self._replaced(new, who)

    def safest(self, other: Limits) -> Limits:
        """Each limit at the safer of this one's and `other`'s."""
        pick = {f.name: (max if f.name in SAFER_WHEN_HIGHER else min)(getattr(self, f.name),
                                                                    getattr(other, f.name))
                for f in fields(self)}
        return self._replaced(pick, "the safer of two sets of limits")

    @classmethod
    def for_rig(cls, overrides: Mapping[str, Any] | None = None,
                hardware: Mapping[str, tuple[float, str]] | None = None) -> Limits:
        """A rig's ceiling: the built-in limits, replaced by its configuration's [limits] (any
        value inside `BOUNDS`), and never beyond what its sensors measure or its driver gives
        (`hardware`: name → (value, what sets it)). A built-in default beyond the hardware is
        lowered to it; a configured value beyond it is refused."""
        overrides = dict(overrides or {})
        lim = cls().updated(overrides, who="rig configuration [limits]")
        for name, (cap, what) in (hardware or {}).items():
            cap = limit_number(name, cap, f"rig hardware ({what})")
            if cap <= 0:
                raise LimitError(f"rig hardware: {what} is {cap:g} {UNITS[name]}, not positive")
            if getattr(lim, name) > cap:
                if name in overrides:
                    raise LimitError(f"rig configuration [limits] {name} = {getattr(lim, name):g} "
                                     f"{UNITS[name]} is beyond {what} ({cap:g} {UNITS[name]}); "
                                     f"the interlock could never trip")
                lim = replace(lim, **{name: cap})
        return lim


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
        # imported here, so that loading (and refusing) a protocol does not wait for scipy
        from scipy.signal import lfilter

        self._lfilter = lfilter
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
        temps, _ = self._lfilter([1.0 - a], [1.0, -a], lim.coil_ambient_C + rise,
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


