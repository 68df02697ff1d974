"""The characterisation's settings: the evaluation rule, the sign convention, the thresholds.

    s = Settings.from_mapping({"window_fraction": 0.05, "compression": "negative_velocity"})

Sign convention. The workbench records force and velocity with one sign convention per rig; by
default (`compression = "negative_velocity"`) a positive velocity is extension (rebound) and a
positive force is tension, as in the vehicle model and the Spencer preset's accumulator
(k1·(x − x0) < 0 at mid-stroke: the gas pushes the rod out). A rig wired the other way sets
`compression = "positive_velocity"`. Forces keep their recorded sign in every table; rebound
and compression are told apart by the sign of the velocity only.

The evaluation rule, for every step (protocol segment or imported file):
- skip the first `warmup_cycles` whole cycles after the settle (None: the step's own
  `warmup_cycles` from the protocol, else the protocol's `[evaluation]`, else 0);
- evaluate at most the last `max_cycles` of the rest (None: all);
- in each evaluated cycle, the samples within ±`window_fraction` of the stroke (peak to peak)
  around mid-stroke on each half-stroke: there a sine's velocity is within
  1 − √(1 − (2·0.05)²) = 0.5 % of its peak.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from typing import Any

COMPRESSION = ("negative_velocity", "positive_velocity")


class SettingsError(ValueError):
    """A setting that cannot be used; one line naming it."""


@dataclass(frozen=True)
class Settings:
    window_fraction: float = 0.05        # half-width of the window, fraction of the stroke
    warmup_cycles: int | None = None     # None: from the protocol (step, then [evaluation])
    max_cycles: int | None = None        # None: the protocol's [evaluation], else all
    compression: str = "negative_velocity"
    low_speed_m_s: float = 0.005         # friction/gas: steps with a peak velocity below this
    subtract_gas: bool = True            # forces net of the measured gas force (raw kept)
    gas_bins: int = 24                   # position bins of the gas force curve
    level_tol_A: float = 0.05            # currents closer than this are one level
    stroke_tol: float = 0.02             # strokes/frequencies within 2 % are the same condition
    step_min_A: float = 0.05             # smaller current steps are not step responses
    empty_stroke_band: float = 0.10      # of the half force swing: see quality.empty_stroke
    empty_stroke_max: float = 0.02       # of the stroke: flagged above (spec may set it)
    fluctuation_max_pct: float = 5.0     # δ above this is flagged (spec may set it)

    def __post_init__(self):
        for name, hi in (("window_fraction", 0.25), ("low_speed_m_s", 1.0), ("level_tol_A", 5.0),
                         ("stroke_tol", 0.5), ("step_min_A", 20.0), ("empty_stroke_band", 0.9),
                         ("empty_stroke_max", 1.0), ("fluctuation_max_pct", 1000.0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                    or v <= 0 or v > hi:
                raise SettingsError(f"setting {name} = {v!r} must be a number > 0 and ≤ {hi:g}")
        for name, lo in (("warmup_cycles", 0), ("max_cycles", 1)):
            v = getattr(self, name)
            if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float))
                                  or not math.isfinite(v) or v != int(v) or v < lo):
                raise SettingsError(f"setting {name} = {v!r} must be a whole number ≥ {lo}")
        if not isinstance(self.gas_bins, int) or isinstance(self.gas_bins, bool) \
                or not 4 <= self.gas_bins <= 1000:
            raise SettingsError(f"setting gas_bins = {self.gas_bins!r} must be a whole "
                                "number from 4 to 1000")
        if self.compression not in COMPRESSION:
            raise SettingsError(f"setting compression = {self.compression!r} must be one of "
                                f"{', '.join(COMPRESSION)}")
        if not isinstance(self.subtract_gas, bool):
            raise SettingsError("setting subtract_gas must be true or false")

    @property
    def compression_sign(self) -> int:
        """The sign of the velocity on the compression stroke."""
        return -1 if self.compression == "negative_velocity" else 1

    def direction(self, velocity_sign: float) -> str:
        return "compression" if velocity_sign * self.compression_sign > 0 else "rebound"

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any] | None) -> Settings:
        """Settings from a plain mapping (a batch runner's row, a spec's [settings] table);
        unknown names are refused in one line. Whole-number settings accept 3.0 for 3."""
        data = dict(data or {})
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise SettingsError(f"unknown setting(s) {', '.join(unknown)}; known: "
                                f"{', '.join(sorted(known))}")
        for name in ("warmup_cycles", "max_cycles", "gas_bins"):
            v = data.get(name)
            if isinstance(v, float) and math.isfinite(v) and v == int(v):
                data[name] = int(v)
        return cls(**data)
