"""Test protocols: a sequence of steps (coil current, stroke frequency, amplitude, duration or
cycles, settle time), read from and written to TOML.

A step first *settles* for `settle_s` (the new current and amplitude take hold; recorded but
flagged in the session's segment metadata and left out of fits), then *records* for `duration_s`
(or `cycles / frequency_Hz`). A protocol file either lists `[[steps]]` explicitly or gives a
`[sweep]` of current_A × frequency_Hz (× amplitude_m) lists, current as the outer loop; values
missing from a step come from `[defaults]`. `[limits]` may tighten the rig's safety limits.
"""
from __future__ import annotations

import itertools
import math
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any, Mapping

from sessions.textfiles import read_toml

PROTOCOL_DIR = Path(__file__).resolve().parent / "protocols"
STEP_KEYS = ("current_A", "frequency_Hz", "amplitude_m", "duration_s", "cycles", "settle_s")


class ProtocolError(ValueError):
    """A protocol that cannot be run; one sentence naming the file and the step."""


@dataclass(frozen=True)
class Step:
    current_A: float
    frequency_Hz: float
    amplitude_m: float
    duration_s: float | None = None
    cycles: float | None = None
    settle_s: float = 1.0

    @property
    def record_s(self) -> float:
        """Recorded (fitted) time of the step."""
        if self.duration_s is not None:
            return float(self.duration_s)
        return float(self.cycles) / float(self.frequency_Hz)

    @property
    def total_s(self) -> float:
        return self.settle_s + self.record_s

    def to_dict(self) -> dict[str, float]:
        return {k: v for k, v in asdict(self).items() if v is not None}


@dataclass(frozen=True)
class Protocol:
    steps: tuple[Step, ...]
    name: str = "protocol"
    description: str = ""
    sample_rate_Hz: float = 1000.0
    ramp_s: float = 1.0
    limits: dict[str, float] = field(default_factory=dict)

    def __post_init__(self):
        object.__setattr__(self, "steps", tuple(self.steps))
        _check(self, "protocol")

    @property
    def total_s(self) -> float:
        return sum(s.total_s for s in self.steps)

    @property
    def recorded_s(self) -> float:
        return sum(s.record_s for s in self.steps)

    def n_samples(self, *, include_settle: bool = True) -> int:
        """Samples the protocol records (each part rounded to whole samples)."""
        per = [(s.total_s if include_settle else s.record_s) for s in self.steps]
        return sum(int(round(p * self.sample_rate_Hz)) for p in per)

    def step_times(self) -> list[tuple[float, float, float]]:
        """(start_s, record_start_s, stop_s) of every step, on the sample grid."""
        out, t = [], 0
        rate = self.sample_rate_Hz
        for s in self.steps:
            n_settle = int(round(s.settle_s * rate))
            n_total = n_settle + int(round(s.record_s * rate))
            out.append((t / rate, (t + n_settle) / rate, (t + n_total) / rate))
            t += n_total
        return out

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "description": self.description,
                "sample_rate_Hz": self.sample_rate_Hz, "ramp_s": self.ramp_s,
                "limits": dict(self.limits), "steps": [s.to_dict() for s in self.steps]}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, source: str = "protocol") -> "Protocol":
        return _from_mapping(data, source)


def _check(p: Protocol, source: str) -> None:
    if not p.steps:
        raise ProtocolError(f"{source}: has no steps")
    if not (p.sample_rate_Hz > 0 and math.isfinite(p.sample_rate_Hz)):
        raise ProtocolError(f"{source}: sample_rate_Hz must be positive")
    for k, s in enumerate(p.steps):
        where = f"{source}: step {k + 1}"
        for name in ("current_A", "frequency_Hz", "amplitude_m", "settle_s"):
            v = getattr(s, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ProtocolError(f"{where}: {name} must be a number")
        if s.current_A < 0:
            raise ProtocolError(f"{where}: current_A must be ≥ 0")
        if s.frequency_Hz <= 0 or s.amplitude_m < 0 or s.settle_s < 0:
            raise ProtocolError(f"{where}: frequency must be > 0, amplitude and settle ≥ 0")
        if (s.duration_s is None) == (s.cycles is None):
            raise ProtocolError(f"{where}: give exactly one of duration_s or cycles")
        if s.record_s <= 0:
            raise ProtocolError(f"{where}: recorded time must be > 0")


def _from_mapping(data: Mapping[str, Any], source: str) -> Protocol:
    defaults = dict(data.get("defaults", {}))
    unknown = set(defaults) - set(STEP_KEYS)
    if unknown:
        raise ProtocolError(f"{source}: unknown key(s) in [defaults]: {', '.join(sorted(unknown))}")
    raw_steps: list[dict[str, Any]] = []
    if "steps" in data:
        raw_steps.extend(dict(s) for s in data["steps"])
    if "sweep" in data:
        sweep = dict(data["sweep"])
        axes = []
        for key in ("current_A", "frequency_Hz", "amplitude_m"):
            vals = sweep.pop(key, None)
            if vals is None:
                vals = [defaults[key]] if key in defaults else None
            if vals is None:
                raise ProtocolError(f"{source}: [sweep] needs {key} (or a default)")
            axes.append([float(v) for v in (vals if isinstance(vals, list) else [vals])])
        if sweep:
            raise ProtocolError(f"{source}: unknown key(s) in [sweep]: {', '.join(sorted(sweep))}")
        for cur, freq, amp in itertools.product(*axes):
            raw_steps.append({"current_A": cur, "frequency_Hz": freq, "amplitude_m": amp})
    steps = []
    for k, raw in enumerate(raw_steps):
        merged = {**defaults, **raw}
        if "duration_s" in raw and "cycles" not in raw:
            merged.pop("cycles", None)
        if "cycles" in raw and "duration_s" not in raw:
            merged.pop("duration_s", None)
        unknown = set(merged) - set(STEP_KEYS)
        if unknown:
            raise ProtocolError(f"{source}: step {k + 1} has unknown key(s) "
                                f"{', '.join(sorted(unknown))}")
        missing = [key for key in ("current_A", "frequency_Hz", "amplitude_m") if key not in merged]
        if missing:
            raise ProtocolError(f"{source}: step {k + 1} lacks {', '.join(missing)}")
        try:
            steps.append(Step(**{key: (float(v) if v is not None else None)
                                 for key, v in merged.items()}))
        except (TypeError, ValueError):
            raise ProtocolError(f"{source}: step {k + 1} has a value that is not a number") from None
    known = {f.name for f in fields(Protocol)} | {"defaults", "sweep"}
    extra = set(data) - known
    if extra:
        raise ProtocolError(f"{source}: unknown key(s) {', '.join(sorted(extra))}")
    try:
        return Protocol(steps=tuple(steps), name=str(data.get("name", Path(source).stem)),
                        description=str(data.get("description", "")),
                        sample_rate_Hz=float(data.get("sample_rate_Hz", 1000.0)),
                        ramp_s=float(data.get("ramp_s", 1.0)),
                        limits={k: float(v) for k, v in dict(data.get("limits", {})).items()})
    except ProtocolError as exc:
        raise ProtocolError(str(exc).replace("protocol:", f"{source}:", 1)) from None


def load_protocol(path: str | Path) -> Protocol:
    data = read_toml(path, "protocol file", ProtocolError)
    return _from_mapping(data, str(path))


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(float(v))
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def dumps_protocol(protocol: Protocol) -> str:
    """TOML text of a protocol, steps written out explicitly (the sweep is expanded)."""
    lines = [f"name = {_toml_value(protocol.name)}",
             f"description = {_toml_value(protocol.description)}",
             f"sample_rate_Hz = {_toml_value(protocol.sample_rate_Hz)}",
             f"ramp_s = {_toml_value(protocol.ramp_s)}", ""]
    if protocol.limits:
        lines.append("[limits]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in protocol.limits.items()]
        lines.append("")
    for s in protocol.steps:
        lines.append("[[steps]]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in s.to_dict().items()]
        lines.append("")
    return "\n".join(lines)


def save_protocol(protocol: Protocol, path: str | Path) -> Path:
    path = Path(path)
    path.write_text(dumps_protocol(protocol), encoding="utf-8")
    return path


def standard_protocol() -> Protocol:
    """The shipped protocol: 0–1 A in 0.25 A steps × 1, 2, 4 Hz × 10 mm, 6 s each at 1 kHz."""
    return load_protocol(PROTOCOL_DIR / "standard.toml")


def resolve_protocol(name_or_path: str | Path) -> Protocol:
    """A file path, or the name of a shipped protocol (`standard`)."""
    p = Path(name_or_path)
    if p.exists():
        return load_protocol(p)
    shipped = PROTOCOL_DIR / f"{name_or_path}.toml"
    if shipped.exists():
        return load_protocol(shipped)
    raise ProtocolError(f"protocol {name_or_path} is neither a file nor a shipped protocol "
                        f"({', '.join(sorted(q.stem for q in PROTOCOL_DIR.glob('*.toml')))})")
