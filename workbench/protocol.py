"""Test protocols: a sequence of steps (coil current, stroke frequency, amplitude, duration or
cycles, settle time), read from and written to TOML.

A step may give a target `peak_velocity_m_s` instead of `frequency_Hz` (the sine's peak velocity
2π·f·X at amplitude X: the frequency follows from it), so a multi-speed sweep at constant stroke
reads as the lab's speed list. Lab analyses read three more step keys, recorded in the
session's segment metadata: `test` (what the step is for: characteristic, friction, gas,
current_step, thermal, hysteresis; see `TESTS`), and `warmup_cycles` (whole cycles after the
settle that the characterisation does not evaluate; they are recorded and fitted like any
other). A protocol's `[evaluation]` table sets the evaluation rule for every step
(`EVALUATION_KEYS`: `warmup_cycles` default, `window_fraction` of the stroke around mid-stroke,
`max_cycles` evaluated per step). None of these touches the motion's checks or the limits.

A step first *settles* for `settle_s` (the new current and amplitude take hold; recorded but
flagged in the session's segment metadata and left out of fits), then *records* for `duration_s`
(or `cycles / frequency_Hz`). A protocol file either lists `[[steps]]` explicitly or gives a
`[sweep]` of current_A × frequency_Hz (× amplitude_m) lists, current as the outer loop; values
missing from a step come from `[defaults]`. `[limits]` may only tighten the rig's safety limits
(`Protocol.effective_limits`): a protocol that asks for a looser limit, or whose steps go past
the limits, is refused before the rig moves.

Every figure is checked when the protocol is built (`ProtocolError`, one line naming the field and
the step): finite, inside the ranges below, and the whole run inside the memory budget.
"""
from __future__ import annotations

import itertools
import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

from sessions.textfiles import read_toml
from workbench.errors import UserError
from workbench.safety import BOUNDS, LimitError, Limits, limit_number

PROTOCOL_DIR = Path(__file__).resolve().parent / "protocols"
STEP_KEYS = ("current_A", "frequency_Hz", "amplitude_m", "duration_s", "cycles", "settle_s",
             "peak_velocity_m_s", "warmup_cycles", "test")
#: what a step is for (its `test` key); "" says nothing
TESTS = ("", "characteristic", "friction", "gas", "current_step", "thermal", "hysteresis")
#: the `[evaluation]` table: the rule the characterisation applies to every step
EVALUATION_KEYS = {"warmup_cycles": (0.0, 1000.0), "window_fraction": (0.0, 0.25),
                   "max_cycles": (1.0, 1e6)}
MAX_PEAK_VELOCITY_M_S = 10.0
MAX_WARMUP_CYCLES = 1000.0

# Ranges of a protocol's figures (SI). The rig's limits then narrow current, amplitude and
# total time further (`Protocol.effective_limits`).
SAMPLE_RATE_RANGE_HZ = (1.0, 100_000.0)
MAX_FREQUENCY_HZ = 100.0
MIN_SAMPLES_PER_CYCLE = 10           # fewer do not draw a force-displacement loop
MAX_CURRENT_A = BOUNDS["current_A"][1]
MAX_AMPLITUDE_M = BOUNDS["stroke_m"][1]
MAX_SETTLE_S = 3600.0
MAX_RAMP_S = 600.0
MAX_TOTAL_S = BOUNDS["max_duration_s"][1]
MAX_STEPS = 10_000
# The session holds every sample of its columns (time, displacement, velocity, force, current,
# command, segment) as 8-byte numbers while it is recorded and compacted.
SAMPLE_COLUMNS = 7
MEMORY_BUDGET_B = 2e9


class ProtocolError(UserError, ValueError):
    """A protocol that cannot be run; one sentence naming the file and the step."""


@dataclass(frozen=True)
class Step:
    current_A: float
    frequency_Hz: float
    amplitude_m: float
    duration_s: float | None = None
    cycles: float | None = None
    settle_s: float = 1.0
    peak_velocity_m_s: float | None = None   # the target the frequency came from (a record)
    warmup_cycles: float = 0.0               # cycles after the settle left out of evaluation
    test: str = ""                           # what the step is for (TESTS)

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
        d = {k: v for k, v in asdict(self).items() if v is not None}
        if not self.warmup_cycles:
            d.pop("warmup_cycles")
        if not self.test:
            d.pop("test")
        return d

    def segment_extras(self) -> dict[str, Any]:
        """What the lab analyses read from a step, for its segment's metadata (only the keys
        that say something)."""
        d = self.to_dict()
        return {k: d[k] for k in ("peak_velocity_m_s", "warmup_cycles", "test") if k in d}


@dataclass(frozen=True)
class Protocol:
    steps: tuple[Step, ...]
    name: str = "protocol"
    description: str = ""
    sample_rate_Hz: float = 1000.0
    ramp_s: float = 1.0
    limits: dict[str, float] = field(default_factory=dict)
    evaluation: dict[str, float] = field(default_factory=dict)

    def __post_init__(self):
        object.__setattr__(self, "steps", tuple(self.steps))
        _check(self, "protocol")
        object.__setattr__(self, "limits", {k: float(v) for k, v in self.limits.items()})
        object.__setattr__(self, "evaluation",
                           {k: float(v) for k, v in self.evaluation.items()})

    @property
    def total_s(self) -> float:
        return sum(s.total_s for s in self.steps)

    @property
    def recorded_s(self) -> float:
        return sum(s.record_s for s in self.steps)

    def step_ramp_s(self, k: int) -> float:
        """Shaker ramp at the start of step k: from rest over `ramp_s` for the first step, then
        within the step's settle time. The acquisition loop and the simulated rig's fast path
        both ramp so."""
        return float(self.ramp_s if k == 0 else min(self.ramp_s, self.steps[k].settle_s))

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
        d = {"name": self.name, "description": self.description,
             "sample_rate_Hz": self.sample_rate_Hz, "ramp_s": self.ramp_s,
             "limits": dict(self.limits), "steps": [s.to_dict() for s in self.steps]}
        if self.evaluation:
            d["evaluation"] = dict(self.evaluation)
        return d

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, source: str = "protocol") -> Protocol:
        return _from_mapping(data, source)

    def effective_limits(self, ceiling: Limits | None = None,
                         requested: Limits | None = None) -> Limits:
        """The limits this protocol runs under: `ceiling` (the rig's; default the built-ins)
        tightened by its [limits], and by `requested` (limits a caller, such as the GUI, has
        already tightened the ceiling to: the safer of the two holds). ProtocolError, one line
        naming the limit or the step, if the protocol would loosen the ceiling, or a step's
        current or amplitude or the whole run's time is past the limits (the interlock would
        only stop it after the rig had moved)."""
        ceiling = ceiling if ceiling is not None else Limits()
        try:
            lim = ceiling.tightened(self.limits, who=f"protocol {self.name!r} [limits]")
            if requested is not None:
                lim = lim.safest(requested)
        except LimitError as exc:
            raise ProtocolError(str(exc)) from None
        for k, s in enumerate(self.steps):
            where = f"protocol {self.name!r}: step {k + 1}"
            if s.current_A > lim.current_A:
                raise ProtocolError(f"{where}: current_A = {s.current_A:g} A exceeds the "
                                    f"{lim.current_A:g} A current limit")
            if s.amplitude_m > lim.stroke_m:
                raise ProtocolError(f"{where}: amplitude_m = {s.amplitude_m:g} m exceeds the "
                                    f"{lim.stroke_m:g} m stroke limit")
        if self.total_s > lim.max_duration_s:
            raise ProtocolError(f"protocol {self.name!r} runs {self.total_s:g} s, beyond the "
                                f"{lim.max_duration_s:g} s time limit (max_duration_s)")
        return lim


def _figure(where: str, name: str, v: Any, lo: float, hi: float, unit: str, *,
            above: bool = False) -> float:
    """`v` as a float if it is a finite number with lo ≤ v ≤ hi (lo < v with `above`)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ProtocolError(f"{where}: {name} = {v!r} is not a number")
    if not math.isfinite(v):
        raise ProtocolError(f"{where}: {name} = {v} is not a finite number")
    if (v <= lo if above else v < lo) or v > hi:
        u = f" {unit}" if unit else ""
        raise ProtocolError(f"{where}: {name} = {v:g}{u} must be {'>' if above else '≥'} "
                            f"{lo:g} and ≤ {hi:g}{u}")
    return float(v)


def _check(p: Protocol, source: str) -> None:
    if not p.steps:
        raise ProtocolError(f"{source}: has no steps")
    if len(p.steps) > MAX_STEPS:
        raise ProtocolError(f"{source}: has {len(p.steps)} steps, more than {MAX_STEPS}")
    rate = _figure(source, "sample_rate_Hz", p.sample_rate_Hz, *SAMPLE_RATE_RANGE_HZ, "Hz")
    _figure(source, "ramp_s", p.ramp_s, 0.0, MAX_RAMP_S, "s")
    for k, s in enumerate(p.steps):
        where = f"{source}: step {k + 1}"
        if not isinstance(s, Step):
            raise ProtocolError(f"{where}: is not a Step")
        _figure(where, "current_A", s.current_A, 0.0, MAX_CURRENT_A, "A")
        f = _figure(where, "frequency_Hz", s.frequency_Hz, 0.0, MAX_FREQUENCY_HZ, "Hz", above=True)
        _figure(where, "amplitude_m", s.amplitude_m, 0.0, MAX_AMPLITUDE_M, "m")
        _figure(where, "settle_s", s.settle_s, 0.0, MAX_SETTLE_S, "s")
        if (s.duration_s is None) == (s.cycles is None):
            raise ProtocolError(f"{where}: give exactly one of duration_s or cycles")
        if s.duration_s is not None:
            _figure(where, "duration_s", s.duration_s, 0.0, MAX_TOTAL_S, "s", above=True)
        else:
            _figure(where, "cycles", s.cycles, 0.0, MAX_TOTAL_S * MAX_FREQUENCY_HZ, "", above=True)
            if s.record_s > MAX_TOTAL_S:
                raise ProtocolError(f"{where}: cycles = {s.cycles:g} at {f:g} Hz record "
                                    f"{s.record_s:g} s, more than {MAX_TOTAL_S:g} s")
        _check_lab_keys(where, s, f)
        if f * MIN_SAMPLES_PER_CYCLE > rate:
            raise ProtocolError(f"{where}: frequency_Hz = {f:g} Hz needs sample_rate_Hz ≥ "
                                f"{f * MIN_SAMPLES_PER_CYCLE:g} Hz ({MIN_SAMPLES_PER_CYCLE} "
                                f"samples per cycle), not {rate:g} Hz")
        if round(s.record_s * rate) < 1:
            raise ProtocolError(f"{where}: records {s.record_s:g} s, less than one sample at "
                                f"{rate:g} Hz")
    if p.total_s > MAX_TOTAL_S:
        raise ProtocolError(f"{source}: runs {p.total_s:g} s in all, more than the "
                            f"{MAX_TOTAL_S:g} s (7 days) any protocol may run")
    n = p.n_samples()
    need = n * SAMPLE_COLUMNS * 8.0
    if need > MEMORY_BUDGET_B:
        raise ProtocolError(f"{source}: {n:.3g} samples × {SAMPLE_COLUMNS} channels × 8 bytes = "
                            f"{need / 1e9:.3g} GB, over the {MEMORY_BUDGET_B / 1e9:g} GB memory "
                            f"budget; lower sample_rate_Hz or shorten the steps")
    _check_evaluation(p.evaluation, source)
    if not isinstance(p.limits, Mapping):
        raise ProtocolError(f"{source}: [limits] must be a table of name = number")
    known = [f.name for f in fields(Limits)]
    for name, v in p.limits.items():
        if name not in known:
            raise ProtocolError(f"{source}: [limits] has unknown key {name!r}; known: "
                                f"{', '.join(known)}")
        try:
            limit_number(name, v, f"{source}: [limits]")
        except LimitError as exc:
            raise ProtocolError(str(exc)) from None


def _check_lab_keys(where: str, s: Step, frequency_Hz: float) -> None:
    """The keys the lab analyses read: a known `test`, whole warm-up cycles that leave
    something to evaluate, and a peak velocity that matches the frequency it gave."""
    if not isinstance(s.test, str) or s.test not in TESTS:
        raise ProtocolError(f"{where}: test = {s.test!r} is not one of "
                            f"{', '.join(repr(t) for t in TESTS[1:])}")
    w = _figure(where, "warmup_cycles", s.warmup_cycles, 0.0, MAX_WARMUP_CYCLES, "")
    if w != int(w):
        raise ProtocolError(f"{where}: warmup_cycles = {w:g} must be a whole number")
    if w and w / frequency_Hz >= s.record_s:
        raise ProtocolError(f"{where}: warmup_cycles = {w:g} at {frequency_Hz:g} Hz take "
                            f"{w / frequency_Hz:g} s, the whole {s.record_s:g} s recorded")
    if s.peak_velocity_m_s is not None:
        v = _figure(where, "peak_velocity_m_s", s.peak_velocity_m_s, 0.0, MAX_PEAK_VELOCITY_M_S,
                    "m/s", above=True)
        implied = 2.0 * math.pi * frequency_Hz * s.amplitude_m
        if not math.isclose(v, implied, rel_tol=1e-6):
            raise ProtocolError(f"{where}: peak_velocity_m_s = {v:g} m/s does not match "
                                f"2π × {frequency_Hz:g} Hz × {s.amplitude_m:g} m = {implied:g} "
                                "m/s; give one of frequency_Hz or peak_velocity_m_s")


def _check_evaluation(evaluation: Any, source: str) -> None:
    if not isinstance(evaluation, Mapping):
        raise ProtocolError(f"{source}: [evaluation] must be a table of name = number")
    for name, v in evaluation.items():
        if name not in EVALUATION_KEYS:
            raise ProtocolError(f"{source}: [evaluation] has unknown key {name!r}; known: "
                                f"{', '.join(EVALUATION_KEYS)}")
        lo, hi = EVALUATION_KEYS[name]
        v = _figure(f"{source}: [evaluation]", name, v, lo, hi, "", above=name == "window_fraction")
        if name != "window_fraction" and v != int(v):
            raise ProtocolError(f"{source}: [evaluation] {name} = {v:g} must be a whole number")


def _frequency_of(merged: dict[str, Any], where: str) -> None:
    """A step given by its peak velocity gets the frequency f = v / (2π·X) (in place)."""
    if "peak_velocity_m_s" not in merged or "frequency_Hz" in merged:
        return
    v = _figure(where, "peak_velocity_m_s", merged["peak_velocity_m_s"], 0.0,
                MAX_PEAK_VELOCITY_M_S, "m/s", above=True)
    x = _figure(where, "amplitude_m", merged["amplitude_m"], 0.0, MAX_AMPLITUDE_M, "m",
                above=True)
    merged["frequency_Hz"] = v / (2.0 * math.pi * x)


def _number(v: Any, where: str, name: str) -> Any:
    """A TOML value as a float (non-finite values are kept, for `_check` to name)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ProtocolError(f"{where}: {name} = {v!r} is not a number")
    return float(v)


def _table(data: Mapping[str, Any], key: str, source: str) -> dict[str, Any]:
    value = data.get(key, {})
    if not isinstance(value, Mapping):
        raise ProtocolError(f"{source}: [{key}] must be a table")
    return dict(value)


def _from_mapping(data: Mapping[str, Any], source: str) -> Protocol:
    if not isinstance(data, Mapping):
        raise ProtocolError(f"{source}: is not a table of protocol settings")
    defaults = _table(data, "defaults", source)
    unknown = set(defaults) - set(STEP_KEYS)
    if unknown:
        raise ProtocolError(f"{source}: unknown key(s) in [defaults]: "
                            f"{', '.join(sorted(map(repr, unknown)))}")
    raw_steps: list[dict[str, Any]] = []
    if "steps" in data:
        listed = data["steps"]
        if not isinstance(listed, list) or not all(isinstance(x, Mapping) for x in listed):
            raise ProtocolError(f"{source}: steps must be a list of [[steps]] tables")
        if len(listed) > MAX_STEPS:
            raise ProtocolError(f"{source}: has {len(listed)} steps, more than {MAX_STEPS}")
        raw_steps.extend(dict(x) for x in listed)
    if "sweep" in data:
        sweep = _table(data, "sweep", source)
        axes = []
        speed = "peak_velocity_m_s" if "peak_velocity_m_s" in sweep or (
            "frequency_Hz" not in sweep and "frequency_Hz" not in defaults
            and "peak_velocity_m_s" in defaults) else "frequency_Hz"
        if speed == "peak_velocity_m_s" and "frequency_Hz" in sweep:
            raise ProtocolError(f"{source}: [sweep] gives both frequency_Hz and "
                                "peak_velocity_m_s; give one")
        for key in ("current_A", speed, "amplitude_m"):
            vals = sweep.pop(key, None)
            if vals is None:
                vals = [defaults[key]] if key in defaults else None
            if vals is None:
                raise ProtocolError(f"{source}: [sweep] needs {key} (or a default)")
            axes.append([_number(v, f"{source}: [sweep]", key)
                         for v in (vals if isinstance(vals, list) else [vals])])
        if sweep:
            raise ProtocolError(f"{source}: unknown key(s) in [sweep]: "
                                f"{', '.join(sorted(map(repr, sweep)))}")
        n_sweep = math.prod(len(a) for a in axes)
        if len(raw_steps) + n_sweep > MAX_STEPS:
            raise ProtocolError(f"{source}: has {len(raw_steps) + n_sweep} steps, more than "
                                f"{MAX_STEPS}")
        for cur, freq, amp in itertools.product(*axes):
            raw_steps.append({"current_A": cur, speed: freq, "amplitude_m": amp})
    steps = []
    for k, raw in enumerate(raw_steps):
        merged = {**defaults, **raw}
        if "duration_s" in raw and "cycles" not in raw:
            merged.pop("cycles", None)
        if "cycles" in raw and "duration_s" not in raw:
            merged.pop("duration_s", None)
        if "peak_velocity_m_s" in raw and "frequency_Hz" not in raw:
            merged.pop("frequency_Hz", None)        # the step's own speed over the default
        if "frequency_Hz" in raw and "peak_velocity_m_s" not in raw:
            merged.pop("peak_velocity_m_s", None)
        unknown = set(merged) - set(STEP_KEYS)
        if unknown:
            raise ProtocolError(f"{source}: step {k + 1} has unknown key(s) "
                                f"{', '.join(sorted(map(repr, unknown)))}")
        where = f"{source}: step {k + 1}"
        if "amplitude_m" in merged:
            _frequency_of(merged, where)
        missing = [key for key in ("current_A", "frequency_Hz", "amplitude_m") if key not in merged]
        if missing:
            raise ProtocolError(f"{where} lacks {', '.join(missing)}")
        test = merged.pop("test", "")
        if not isinstance(test, str):
            raise ProtocolError(f"{where}: test = {test!r} is not text")
        steps.append(Step(**{key: _number(v, where, key) for key, v in merged.items()},
                          test=test))
    known = {f.name for f in fields(Protocol)} | {"defaults", "sweep"}
    extra = set(data) - known
    if extra:
        raise ProtocolError(f"{source}: unknown key(s) {', '.join(sorted(map(repr, extra)))}")
    try:
        return Protocol(steps=tuple(steps), name=str(data.get("name", Path(source).stem)),
                        description=str(data.get("description", "")),
                        sample_rate_Hz=_number(data.get("sample_rate_Hz", 1000.0), source,
                                               "sample_rate_Hz"),
                        ramp_s=_number(data.get("ramp_s", 1.0), source, "ramp_s"),
                        limits=_table(data, "limits", source),
                        evaluation=_table(data, "evaluation", source))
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
    if protocol.evaluation:
        lines.append("[evaluation]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in protocol.evaluation.items()]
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
