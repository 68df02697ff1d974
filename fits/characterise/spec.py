"""A damper spec: target forces at given speeds and currents with tolerances, and limits on
friction, gas force, loop quality and MR figures; evaluated against a characterisation it
gives pass/fail rows.

Format (TOML; forces are magnitudes in N, positive on both strokes, as labs write them):

    name = "MR-48 front"
    description = "production acceptance, 20 ± 5 °C"

    [settings]                      # optional: any `Settings` name (e.g. the sign convention)
    compression = "negative_velocity"

    [matching]                      # optional
    velocity_tolerance_pct = 5.0    # a target outside the measured speeds by more: not measured
    current_tolerance_A = 0.05
    gas_subtracted = true           # compare the net force when a gas curve was measured

    [[force]]                       # one table per (current, velocity)
    current_A = 0.0
    velocity_m_s = 0.13
    rebound_N = 450.0               # either or both
    compression_N = 300.0
    tolerance_pct = 15.0            # or tolerance_N = 50.0 (±); or lower_N / upper_N pairs:
    # rebound_lower_N = 400.0, rebound_upper_N = 520.0 (overrides the ± tolerance)

    [friction]
    max_N = 55.0                    # the friction at the lowest speed (QC/T 545: ≤ 55 N)
    [gas]
    min_N = 100.0                   # gas force at mid-stroke, pushing the rod out
    max_N = 200.0
    [quality]
    fluctuation_max_pct = 5.0       # δ of every step (QC/T 491: ≤ 5 %)
    empty_stroke_max_mm = 0.5       # of every step (or empty_stroke_max_pct of the stroke)
    [mr]
    dynamic_range_min = 4.0         # at every stroke and direction measured
    response_time_max_ms = 50.0     # t10 current → t90 force, every step
    overshoot_max_pct = 10.0
    hysteresis_max_pct = 5.0

A target's measured force is read off the measured curve of that current and direction,
interpolated linearly in speed between measured points (or taken at the nearest end point if
within `velocity_tolerance_pct` beyond it). The spec passes when every row passes; a row with
nothing measured is NOT MEASURED and leaves the verdict INCOMPLETE (never PASS). A limit table
left empty sets no limit, like an absent one.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from fits.characterise.settings import Settings, SettingsError
from sessions.textfiles import read_toml

PASS, FAIL, MISSING = "PASS", "FAIL", "NOT MEASURED"
SECTIONS = {"name", "description", "settings", "matching", "force", "friction", "gas",
            "quality", "mr"}
LIMIT_KEYS = {"friction": {"max_N"}, "gas": {"min_N", "max_N"},
              "quality": {"fluctuation_max_pct", "empty_stroke_max_mm", "empty_stroke_max_pct"},
              "mr": {"dynamic_range_min", "response_time_max_ms", "overshoot_max_pct",
                     "hysteresis_max_pct"}}
MATCHING_KEYS = {"velocity_tolerance_pct", "current_tolerance_A", "gas_subtracted"}
FORCE_KEYS = {"current_A", "velocity_m_s", "rebound_N", "compression_N", "tolerance_pct",
              "tolerance_N", "rebound_lower_N", "rebound_upper_N", "compression_lower_N",
              "compression_upper_N", "label"}


class SpecError(ValueError):
    """A spec file that cannot be used; one line naming the file and the field."""


@dataclass(frozen=True)
class ForceTarget:
    current_A: float
    velocity_m_s: float
    direction: str
    force_N: float                # the nominal magnitude
    lower_N: float
    upper_N: float
    label: str = ""


@dataclass
class SpecRow:
    item: str                     # e.g. "rebound force", "friction"
    condition: str                # e.g. "0 A, 0.13 m/s"
    target: str                   # e.g. "450 N ± 15 %"
    lower: float | None
    upper: float | None
    measured: float | None
    unit: str
    verdict: str
    note: str = ""
    current_A: float | None = None      # force rows: where to draw them
    velocity_m_s: float | None = None
    direction: str | None = None

    def to_dict(self) -> dict:
        return dict(self.__dict__)


@dataclass
class SpecReport:
    name: str
    description: str
    rows: list[SpecRow] = field(default_factory=list)

    @property
    def verdict(self) -> str:
        verdicts = {r.verdict for r in self.rows}
        if FAIL in verdicts:
            return FAIL
        if MISSING in verdicts or not self.rows:
            return "INCOMPLETE"
        return PASS

    def counts(self) -> dict[str, int]:
        return {v: sum(r.verdict == v for r in self.rows) for v in (PASS, FAIL, MISSING)}

    def to_dict(self) -> dict:
        return {"name": self.name, "description": self.description, "verdict": self.verdict,
                "counts": self.counts(), "rows": [r.to_dict() for r in self.rows]}


def _table(data: Mapping[str, Any], key: str, source: str) -> Mapping[str, Any]:
    """The spec's [key] table, empty when absent."""
    table = data.get(key, {})
    if not isinstance(table, Mapping):
        raise SpecError(f"{source}: [{key}] must be a table")
    return table


def _known_keys(table: Mapping[str, Any], known: set[str], where: str) -> None:
    unknown = sorted(set(table) - known)
    if unknown:
        raise SpecError(f"{where}: unknown key(s) {', '.join(unknown)}; known: "
                        f"{', '.join(sorted(known))}")


def _num(v: Any, where: str, *, allow_zero: bool = True) -> float:
    """A finite number ≥ 0 (> 0 unless `allow_zero`)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise SpecError(f"{where} = {v!r} is not a finite number")
    if v < 0 or (v == 0 and not allow_zero):
        raise SpecError(f"{where} = {v!r} must be {'≥' if allow_zero else '>'} 0")
    return float(v)


@dataclass
class Spec:
    name: str
    description: str = ""
    settings: dict[str, Any] = field(default_factory=dict)
    velocity_tolerance_pct: float = 5.0
    current_tolerance_A: float = 0.05
    gas_subtracted: bool = True
    targets: list[ForceTarget] = field(default_factory=list)
    limits: dict[str, dict[str, float]] = field(default_factory=dict)

    # ---------------------------------------------------------------------------- reading
    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], source: str = "spec") -> Spec:
        if not isinstance(data, Mapping):
            raise SpecError(f"{source}: is not a table of spec settings")
        _known_keys(data, SECTIONS, source)
        spec = cls(name=str(data.get("name") or Path(source).stem),
                   description=str(data.get("description") or ""))
        raw_settings = _table(data, "settings", source)
        try:
            Settings.from_mapping(raw_settings)
        except SettingsError as exc:
            raise SpecError(f"{source}: [settings]: {exc}") from None
        spec.settings = dict(raw_settings)
        m = _table(data, "matching", source)
        _known_keys(m, MATCHING_KEYS, f"{source}: [matching]")
        for key, allow_zero in (("velocity_tolerance_pct", True), ("current_tolerance_A", False)):
            if key in m:
                setattr(spec, key, _num(m[key], f"{source}: [matching] {key}",
                                        allow_zero=allow_zero))
        if "gas_subtracted" in m:
            if not isinstance(m["gas_subtracted"], bool):
                raise SpecError(f"{source}: [matching] gas_subtracted must be true or false")
            spec.gas_subtracted = m["gas_subtracted"]
        forces = data.get("force") or []
        if not isinstance(forces, list) or not all(isinstance(f, Mapping) for f in forces):
            raise SpecError(f"{source}: force must be a list of [[force]] tables")
        for k, f in enumerate(forces):
            spec.targets.extend(_targets(f, f"{source}: force {k + 1}"))
        for section, keys in LIMIT_KEYS.items():
            table = _table(data, section, source)
            _known_keys(table, keys, f"{source}: [{section}]")
            if table:                   # an empty table sets no limit, like an absent one
                spec.limits[section] = {k: _num(v, f"{source}: [{section}] {k}")
                                        for k, v in table.items()}
        if not spec.targets and not spec.limits:
            raise SpecError(f"{source}: names no target force and no limit")
        return spec

    def apply_settings(self, settings: Settings) -> Settings:
        """The settings with this spec's [settings] over them (its conventions win)."""
        if not self.settings:
            return settings
        mine = Settings.from_mapping(self.settings).to_dict()
        return replace(settings, **{k: mine[k] for k in self.settings})

    # ---------------------------------------------------------------------------- evaluating
    def evaluate(self, result) -> SpecReport:
        use_net = self.gas_subtracted and result.gas_subtracted
        return SpecReport(self.name, self.description,
                          [self._force_row(result, tg, use_net) for tg in self.targets]
                          + self._limit_rows(result))

    def _force_row(self, result, tg: ForceTarget, use_net: bool) -> SpecRow:
        cond = f"{tg.current_A:g} A, {tg.velocity_m_s:g} m/s"
        target = f"{tg.force_N:g} N ({tg.lower_N:g}–{tg.upper_N:g} N)"
        row = SpecRow(f"{tg.direction} force" + (f" ({tg.label})" if tg.label else ""), cond,
                      target, tg.lower_N, tg.upper_N, None, "N", MISSING,
                      current_A=tg.current_A, velocity_m_s=tg.velocity_m_s,
                      direction=tg.direction)
        curve = next((c for c in result.curves if c.direction == tg.direction
                      and abs(c.current_A - tg.current_A) <= self.current_tolerance_A), None)
        if curve is None:
            row.note = f"no {tg.direction} curve measured at {tg.current_A:g} A"
            return row
        speeds = curve.speed_m_s
        forces = np.abs(curve.force_net_N if use_net else curve.force_N)
        tol = self.velocity_tolerance_pct / 100.0
        v = tg.velocity_m_s
        if v < speeds[0] * (1 - tol) or v > speeds[-1] * (1 + tol):
            row.note = (f"measured speeds at {tg.current_A:g} A run "
                        f"{speeds[0]:.3g}–{speeds[-1]:.3g} m/s")
            return row
        row.measured = float(np.interp(v, speeds, forces))     # (one point: its force)
        row.verdict = PASS if tg.lower_N <= row.measured <= tg.upper_N else FAIL
        row.note = "gas force subtracted" if use_net else "force as recorded"
        return row

    def _limit_rows(self, result) -> list[SpecRow]:
        rows = []
        lim = self.limits

        def check(item, cond, value, lo, hi, unit, note=""):
            if value is None or not math.isfinite(value):
                rows.append(SpecRow(item, cond, _range(lo, hi, unit), lo, hi, None, unit,
                                    MISSING, note or "not measured in this session"))
                return
            ok = (lo is None or value >= lo) and (hi is None or value <= hi)
            rows.append(SpecRow(item, cond, _range(lo, hi, unit), lo, hi, float(value), unit,
                                PASS if ok else FAIL, note))

        if "friction" in lim:
            f = result.friction
            check("friction", f"lowest speed {f.speed_m_s * 1e3:.3g} mm/s" if f else
                  f"below {result.settings.low_speed_m_s * 1e3:.3g} mm/s",
                  f.friction_N if f else None, None, lim["friction"]["max_N"], "N")
        if "gas" in lim:
            g = result.gas
            check("gas force", "mid-stroke, pushing the rod out", g.gas_force_mid_N if g else None,
                  lim["gas"].get("min_N"), lim["gas"].get("max_N"), "N")
        q = lim.get("quality", {})
        # loop quality is judged on the characteristic steps (not the slow friction and gas
        # strokes, nor the current steps)
        seg_test = {p.segment: p.test for p in result.points}
        judged = [x for x in result.quality
                  if seg_test.get(x.segment, "") in ("", "characteristic")]
        where = {lp.segment: f"{lp.current_A:g} A, {lp.peak_velocity_m_s:.3g} m/s ({lp.label})"
                 for lp in result.loops}
        if "fluctuation_max_pct" in q:
            vals = [(where.get(x.segment, x.label), x.fluctuation_pct) for x in judged]
            for label, d in vals or [("every step", None)]:
                check("fluctuation δ", label, d, None, q["fluctuation_max_pct"], "%")
        if "empty_stroke_max_mm" in q or "empty_stroke_max_pct" in q:
            if not judged:
                check("empty stroke", "every step", None, None, None, "mm")
            for x in judged:
                label = where.get(x.segment, x.label)
                if "empty_stroke_max_mm" in q:
                    check("empty stroke", label, x.empty_stroke_max_m * 1e3, None,
                          q["empty_stroke_max_mm"], "mm")
                else:
                    check("empty stroke", label, 100.0 * x.empty_stroke_fraction, None,
                          q["empty_stroke_max_pct"], "% of stroke")
        m = lim.get("mr", {})
        if "dynamic_range_min" in m:
            for d in result.dynamic_range or [None]:
                cond = "every stroke" if d is None else \
                    f"{d.direction}, {d.speed_m_s:.3g} m/s, {d.current_high_A:g}/{d.current_low_A:g} A"
                check("dynamic range", cond, None if d is None else d.ratio,
                      m["dynamic_range_min"], None, "×")
        for key, item, unit, scale, attr in (
                ("response_time_max_ms", "step response time", "ms", 1e3, "response_time_s"),
                ("overshoot_max_pct", "step overshoot", "%", 1.0, "overshoot_pct")):
            if key in m:
                for s in result.steps or [None]:
                    cond = "every current step" if s is None else \
                        f"{s.current_from_A:g} → {s.current_to_A:g} A at {s.t10_current_s:.2f} s"
                    usable = s is not None and s.reliable
                    check(item, cond, getattr(s, attr) * scale if usable else None,
                          None, m[key], unit, note="" if s is None or usable else s.note)
        if "hysteresis_max_pct" in m:
            for h in result.hysteresis or [None]:
                cond = "every current" if h is None else f"{h.direction}, {h.current_A:g} A"
                check("hysteresis", cond, None if h is None else abs(h.share_of_range_pct),
                      None, m["hysteresis_max_pct"], "% of range")
        return rows


def _range(lo, hi, unit) -> str:
    if lo is not None and hi is not None:
        return f"{lo:g}–{hi:g} {unit}"
    if hi is not None:
        return f"≤ {hi:g} {unit}"
    if lo is not None:
        return f"≥ {lo:g} {unit}"
    return ""


def _targets(f: Mapping[str, Any], where: str) -> list[ForceTarget]:
    _known_keys(f, FORCE_KEYS, where)
    for key in ("current_A", "velocity_m_s"):
        if key not in f:
            raise SpecError(f"{where}: lacks {key}")
    current = _num(f["current_A"], f"{where}: current_A")
    velocity = _num(f["velocity_m_s"], f"{where}: velocity_m_s", allow_zero=False)
    if "tolerance_pct" in f and "tolerance_N" in f:
        raise SpecError(f"{where}: give tolerance_pct or tolerance_N, not both")
    out = []
    for direction in ("rebound", "compression"):
        key = f"{direction}_N"
        lo_key, hi_key = f"{direction}_lower_N", f"{direction}_upper_N"
        if key not in f and lo_key not in f and hi_key not in f:
            continue
        nominal, lo, hi = (_num(f[k], f"{where}: {k}") if k in f else None
                           for k in (key, lo_key, hi_key))
        if lo is None or hi is None:
            if nominal is None:
                raise SpecError(f"{where}: {direction} needs {key} or both {lo_key} and {hi_key}")
            if "tolerance_pct" in f:
                tol = _num(f["tolerance_pct"], f"{where}: tolerance_pct") / 100.0 * nominal
            elif "tolerance_N" in f:
                tol = _num(f["tolerance_N"], f"{where}: tolerance_N")
            else:
                raise SpecError(f"{where}: give tolerance_pct or tolerance_N (or "
                                f"{lo_key} and {hi_key})")
            lo = nominal - tol if lo is None else lo
            hi = nominal + tol if hi is None else hi
        if lo > hi:
            raise SpecError(f"{where}: {direction} lower bound {lo:g} N is above the upper "
                            f"{hi:g} N")
        out.append(ForceTarget(current, velocity, direction,
                               nominal if nominal is not None else 0.5 * (lo + hi), lo, hi,
                               str(f.get("label", ""))))
    if not out:
        raise SpecError(f"{where}: gives neither rebound_N nor compression_N")
    return out


def load_spec(path) -> Spec:
    """A spec file; SpecError (one line naming the file and the field) when it is wrong."""
    return Spec.from_mapping(read_toml(path, "spec file", SpecError), str(path))
