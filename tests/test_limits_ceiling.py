"""Safety limits are a ceiling: the built-in limits and the rig configuration's may only be
tightened, by a protocol's [limits] or by the limits a caller (the GUI rig tab) passes. Every
figure of a protocol is checked before the rig moves or any folder is made; the refusal is one
line, and the CLI exits 2."""
from __future__ import annotations

import math
import os
import subprocess
import sys
from collections import Counter
from dataclasses import fields
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import sessions
from drivers.nidaq import NiDaqBackend, rig_config_from_dict
from drivers.simbackend import SimBackend
from workbench.acquire import Acquisition, effective_limits, rig_limits, run_acquisition
from workbench.cli import main
from workbench.errors import UserError
from workbench.protocol import (
    MEMORY_BUDGET_B,
    SAMPLE_COLUMNS,
    SAMPLE_RATE_RANGE_HZ,
    Protocol,
    ProtocolError,
    Step,
    load_protocol,
)
from workbench.safety import SAFER_WHEN_HIGHER, Interlocks, LimitError, Limits

pytestmark = pytest.mark.xdist_group("acquire")

LIMIT_NAMES = [f.name for f in fields(Limits)]
QUIET = ["--no-progress", "--operator", "", "--damper-id", "", "--notes", ""]

# The protocol of the issue: it switched the interlocks off and ran "complete".
HOSTILE = """name = "hostile"
sample_rate_Hz = 1000.0
ramp_s = 0.2
[limits]
stroke_m = 1.0
current_A = 1e9
force_N = 1e12
[[steps]]
current_A = 50.0
frequency_Hz = 2.0
amplitude_m = 0.025
duration_s = 1.0
settle_s = 0.2
"""

def toml(step: str = "", top: str = "", limits: str = "") -> str:
    """A one-step protocol file; `step` and `top` lines replace its figures, `limits` is the body
    of a [limits] table."""
    head = {"name": '"p"', "sample_rate_Hz": "1000.0", "ramp_s": "0.2"}
    body = {"current_A": "0.5", "frequency_Hz": "2.0", "amplitude_m": "0.01", "duration_s": "0.5",
            "settle_s": "0.1"}
    for table, text in ((head, top), (body, step)):
        for line in filter(None, text.splitlines()):
            key, value = line.split("=", 1)
            table[key.strip()] = value.strip()
    lines = [f"{k} = {v}" for k, v in head.items()] + ["[[steps]]"]
    lines += [f"{k} = {v}" for k, v in body.items()]
    if limits:
        lines += ["[limits]", limits]
    return "\n".join(lines) + "\n"


class Journal(SimBackend):
    """The simulated rig, logging every call that would touch or move the hardware."""

    def __init__(self, rate=1000.0, rig=None, hardware=None, max_rate=None, **kw):
        super().__init__(rate, **kw)
        self.calls = []
        self._rig, self._hardware = dict(rig or {}), dict(hardware or {})
        if max_rate is not None:
            self.max_sample_rate_Hz = max_rate

    def rig_limits(self):
        return dict(self._rig)

    def hardware_limits(self):
        return dict(self._hardware)

    def configure(self):
        self.calls.append("configure")
        super().configure()

    def start(self):
        self.calls.append("start")
        super().start()

    def set_current(self, current_A):
        self.calls.append(("set_current", current_A))
        super().set_current(current_A)

    def set_motion(self, f, a, ramp):
        self.calls.append(("set_motion", f, a))
        super().set_motion(f, a, ramp)


def one_line(text: str) -> str:
    text = text.strip()
    assert text and len(text.splitlines()) == 1 and "Traceback" not in text, text
    return text


# --- the CLI ------------------------------------------------------------------------------------
def test_issue_protocol_is_refused_by_the_cli_process(tmp_path):
    """The issue's protocol, through the installed `workbench` command: exit 2, one line on
    stderr, no session folder and not even its parent folder."""
    f = tmp_path / "hostile.toml"
    f.write_text(HOSTILE)
    out = tmp_path / "new" / "s"
    exe = Path(sys.executable).with_name("workbench")
    proc = subprocess.run([str(exe), "acquire", "--backend", "sim", "--protocol", str(f),
                           "--out", str(out), *QUIET], capture_output=True, text=True,
                          timeout=300, env={**os.environ, "PYTHONWARNINGS": "ignore"})
    assert proc.returncode == 2, proc.stderr
    err = one_line(proc.stderr)
    assert err.startswith("workbench acquire: error: ") and "hostile.toml: step 1: current_A = 50 A" in err
    assert proc.stdout == ""
    assert not (tmp_path / "new").exists()


@pytest.mark.parametrize("text, match", [
    # [limits] that would loosen the ceiling, each named (the issue's figures, steps made sane)
    (toml(limits="current_A = 1e9"), "protocol 'p' [limits] current_A = 1e+09 A would loosen "
                                     "the rig's 1.5 A limit; a protocol may only tighten limits"),
    (toml(limits="force_N = 1e12"), "force_N = 1e+12 N would loosen the rig's 5000 N limit"),
    (toml(limits="stroke_m = 1.0"), "stroke_m = 1 m would loosen the rig's 0.015 m limit"),
    (toml(limits="max_duration_s = 1e6"), "max_duration_s = 1e+06 s would loosen"),
    (toml(limits="coil_temperature_C = 180.0"), "coil_temperature_C = 180 °C would loosen"),
    (toml(limits="coil_resistance_ohm = 0.5"), "coil_resistance_ohm = 0.5 Ω would loosen the "
                                               "rig's 3.5 Ω limit (a lower"),
    (toml(limits="coil_ambient_C = -20.0"), "coil_ambient_C = -20 °C would loosen"),
    # steps past the limits the protocol runs under
    (toml(step="current_A = 1.6"), "step 1: current_A = 1.6 A exceeds the 1.5 A current limit"),
    (toml(step="amplitude_m = 0.025"), "step 1: amplitude_m = 0.025 m exceeds the 0.015 m stroke"),
    (toml(step="amplitude_m = 0.012", limits="stroke_m = 0.01"),
     "amplitude_m = 0.012 m exceeds the 0.01 m stroke limit"),
    (toml(step="duration_s = 18000.0"), "runs 18000.1 s, beyond the 14400 s time limit"),
    # unchecked figures of the issue
    (toml(top="sample_rate_Hz = 1e9"), "sample_rate_Hz = 1e+09 Hz must be ≥ 1 and ≤ 100000 Hz"),
    (toml(step="duration_s = 1e9"), "step 1: duration_s = 1e+09 s must be > 0 and ≤ 604800 s"),
    (toml(limits="stroke_m = nan"), "[limits] stroke_m = nan is not a finite number"),
    (toml(top="ramp_s = inf"), "ramp_s = inf is not a finite number"),
    (toml(step="settle_s = -inf"), "step 1: settle_s = -inf is not a finite number"),
    (toml(step="frequency_Hz = nan"), "step 1: frequency_Hz = nan is not a finite number"),
    (toml(step="frequency_Hz = 50.0", top="sample_rate_Hz = 100.0"),
     "frequency_Hz = 50 Hz needs sample_rate_Hz ≥ 500 Hz"),
    (toml(top="sample_rate_Hz = 100000.0", step="duration_s = 10000.0"), "memory budget"),
    (HOSTILE, "step 1: current_A = 50 A must be ≥ 0 and ≤ 20 A"),
])
def test_cli_refuses_before_any_folder(tmp_path, capsys, text, match):
    f = tmp_path / "p.toml"
    f.write_text(text)
    rc = main(["acquire", "--backend", "sim", "--protocol", str(f), "--out",
               str(tmp_path / "new" / "s"), *QUIET])
    err = one_line(capsys.readouterr().err)
    assert rc == 2 and match in err, err
    assert not (tmp_path / "new").exists()


def test_cli_honours_the_rig_configuration_limits(tmp_path, capsys):
    """The NI rig configuration's [limits] are the ceiling (they used to be ignored): a protocol
    past them is refused before the driver is even looked for."""
    rig = tmp_path / "rig.toml"
    rig.write_text('[limits]\nstroke_m = 0.012\n[force]\nphysical_channel = "cDAQ1Mod1/ai0"\n'
                   '[displacement]\nphysical_channel = "cDAQ1Mod2/ai0"\n'
                   '[current_output]\nphysical_channel = "cDAQ1Mod4/ao0"\n')
    f = tmp_path / "p.toml"
    f.write_text(toml(step="amplitude_m = 0.014"))
    rc = main(["acquire", "--backend", "nidaqmx", "--rig-config", str(rig), "--protocol", str(f),
               "--out", str(tmp_path / "s"), *QUIET])
    err = one_line(capsys.readouterr().err)
    assert rc == 2 and "amplitude_m = 0.014 m exceeds the 0.012 m stroke limit" in err
    rig.write_text(rig.read_text().replace("0.012", "0.03"))   # beyond the LVDT's ±25 mm
    rc = main(["acquire", "--backend", "nidaqmx", "--rig-config", str(rig), "--protocol", str(f),
               "--out", str(tmp_path / "s"), *QUIET])
    err = one_line(capsys.readouterr().err)
    assert rc == 2 and "stroke_m = 0.03 m is beyond the displacement channel's range" in err
    assert not (tmp_path / "s").exists()


def test_cli_tightening_protocol_runs_and_its_limit_trips(tmp_path, capsys):
    """The same protocol with [limits] loosening force_N does not start; tightening it, it runs
    and stops for safety at its own, tighter limit (exit 3)."""
    f = tmp_path / "p.toml"
    f.write_text(toml(limits="force_N = 6000.0"))
    rc = main(["acquire", "--backend", "sim", "--protocol", str(f), "--out", str(tmp_path / "s"),
               *QUIET])
    assert rc == 2 and "force_N = 6000 N would loosen" in one_line(capsys.readouterr().err)
    assert not (tmp_path / "s").exists()
    f.write_text(toml(limits="force_N = 300.0"))       # the damper reaches ~1 kN at 0.5 A
    rc = main(["acquire", "--backend", "sim", "--protocol", str(f), "--out", str(tmp_path / "s"),
               *QUIET])
    assert rc == 3
    assert "exceeded the 300 N limit" in capsys.readouterr().err
    assert sessions.open_session(tmp_path / "s").metadata["limits"]["force_N"] == 300.0


# --- the library (what the GUI rig tab calls) ------------------------------------------------------
def _proto(current_A=0.5, amplitude_m=0.01, duration_s=0.5, rate=1000.0, **limits):
    return Protocol(steps=(Step(current_A, 2.0, amplitude_m, duration_s=duration_s, settle_s=0.1),),
                    name="lib", sample_rate_Hz=rate, ramp_s=0.2, limits=limits)


@pytest.mark.parametrize("make, kw, error, match", [
    (lambda: _proto(force_N=1e12), {}, ProtocolError,
     "[limits] force_N = 1e+12 N would loosen the rig's 5000 N limit"),
    (lambda: _proto(current_A=2.0), {}, ProtocolError, "current_A = 2 A exceeds the 1.5 A"),
    (lambda: _proto(amplitude_m=0.02), {}, ProtocolError, "amplitude_m = 0.02 m exceeds"),
    (lambda: _proto(duration_s=5.0), {"limits": Limits(max_duration_s=3.0)}, ProtocolError,
     "runs 5.1 s, beyond the 3 s time limit"),
    # the GUI's spin boxes go to 500 mm and 1 MN: passed as limits, they cannot loosen either
    (lambda: _proto(), {"limits": Limits().updated({"stroke_m": 0.5})}, LimitError,
     "requested limits stroke_m = 0.5 m would loosen the rig's 0.015 m limit; an acquisition "
     "may only tighten the rig's limits"),
    (lambda: _proto(), {"limits": {"force_N": 1e6}}, LimitError,
     "requested limits force_N = 1e+06 N would loosen"),
    (lambda: _proto(), {"limits": {"current_A": float("nan")}}, LimitError,
     "requested limits current_A = nan is not a finite number"),
    (lambda: _proto(rate=1000.0), {"backend_kw": {"max_rate": 500.0}}, ProtocolError,
     "sample_rate_Hz = 1000 Hz is above the 500 Hz the sim rig supports"),
])
def test_library_refuses_before_the_rig_moves(tmp_path, make, kw, error, match):
    kw = dict(kw)
    be = Journal(**kw.pop("backend_kw", {}))
    acq = Acquisition(be, make(), tmp_path / "s", fsync=False, **kw)
    with pytest.raises(error) as info:
        acq.run()
    assert match in one_line(str(info.value))
    assert isinstance(info.value, UserError)
    assert be.calls == [] and not (tmp_path / "s").exists()


def test_tightening_protocol_runs_and_the_tighter_limit_trips(tmp_path):
    r = run_acquisition(Journal(), _proto(force_N=300.0), tmp_path / "a", fsync=False)
    assert r.status == "breach" and r.breach.kind == "force" and r.breach.limit == 300.0
    # with the caller's limits as well (the GUI rig tab's), the safer of the two holds
    for protocol_N, caller_N in ((300.0, 200.0), (200.0, 300.0)):
        acq = Acquisition(Journal(), _proto(force_N=protocol_N), tmp_path / f"b{protocol_N:g}",
                          fsync=False, limits={"force_N": caller_N})
        assert acq.check().force_N == 200.0
        r = acq.run()
        assert r.status == "breach" and r.breach.limit == 200.0
        assert r.session.metadata["limits"]["force_N"] == 200.0


def test_rig_configuration_sets_the_ceiling_within_its_hardware(tmp_path):
    hw = {"stroke_m": (0.04, "the LVDT's range"), "force_N": (2000.0, "the load cell's capacity")}
    be = Journal(rig={"stroke_m": 0.03, "current_A": 3.0}, hardware=hw)
    lim = rig_limits(be)
    assert (lim.stroke_m, lim.current_A) == (0.03, 3.0)     # a bigger rig may raise the built-ins
    assert lim.force_N == 2000.0                             # the 5 kN default is above its cell
    assert effective_limits(be, _proto(current_A=2.5, amplitude_m=0.025)).stroke_m == 0.03
    with pytest.raises(ProtocolError, match=r"stroke_m = 0.035 m would loosen the rig's 0.03 m"):
        effective_limits(be, _proto(stroke_m=0.035))
    with pytest.raises(ProtocolError, match=r"force_N = 3000 N would loosen the rig's 2000 N"):
        effective_limits(be, _proto(force_N=3000.0))
    for rig, match in [({"stroke_m": 0.05}, "is beyond the LVDT's range"),
                       ({"stroke_m": 5.0}, "stroke_m = 5 m must be > 0 m and ≤ 0.5 m"),
                       ({"current_A": float("nan")}, "current_A = nan is not a finite number"),
                       ({"force_N": -1.0}, "force_N = -1 N must be > 0 N"),
                       ({"brake": 1.0}, "unknown safety limit(s) 'brake'")]:
        with pytest.raises(LimitError) as info:
            rig_limits(Journal(rig=rig, hardware=hw))
        assert match in one_line(str(info.value)) and str(info.value).startswith("sim rig: ")
    # the NI backend hands its configuration's [limits] and its channel ranges over
    cfg = rig_config_from_dict({"limits": {"stroke_m": 0.012}, "force": {
        "physical_channel": "a", "capacity_N": 3000.0}, "displacement": {"physical_channel": "b"},
        "current_output": {"physical_channel": "c", "max_A": 1.0}})
    lim = rig_limits(NiDaqBackend(cfg))
    assert (lim.stroke_m, lim.force_N, lim.current_A) == (0.012, 3000.0, 1.0)


@pytest.mark.parametrize("how", ["updated", "tightened"])
@pytest.mark.parametrize("value", [float("nan"), float("inf"), -float("inf"), 0.0, -1.0, "1",
                                   True, None, 10**400])
def test_limits_reject_nan_and_non_positive(how, value):
    for name in ("stroke_m", "force_N", "current_A", "coil_temperature_C", "max_duration_s",
                 "coil_thermal_time_constant_s", "coil_resistance_ohm"):
        with pytest.raises(LimitError) as info:
            getattr(Limits(), how)({name: value})
        assert name in one_line(str(info.value))
    with pytest.raises(LimitError):
        Limits(current_A=float("nan"))                 # no instance can carry one
    assert Interlocks(Limits().tightened({"current_A": 1.0})).limits.current_A == 1.0


# --- properties ---------------------------------------------------------------------------------
NASTY = [math.nan, math.inf, -math.inf, 0.0, -0.0, -1.0, 1e300, -1e300, 1e9, 1e-300, 5e-324]
CEILINGS = [Limits(), Limits(stroke_m=0.03, current_A=3.0, force_N=8000.0, max_duration_s=3600.0),
            Limits(stroke_m=0.005, current_A=0.5, coil_ambient_C=40.0, coil_temperature_C=90.0,
                   coil_resistance_ohm=5.0)]
STEP_FIELDS = ["current_A", "frequency_Hz", "amplitude_m", "duration_s", "cycles", "settle_s"]
ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True)


NASTY_OR_ANY = st.one_of(st.sampled_from(NASTY), ANY_FLOAT)
# a step: current and amplitude as fractions of the ceiling's, frequency, duration, settle
STEP = st.tuples(st.floats(0.0, 1.1), st.floats(0.1, 8.0), st.floats(0.0, 1.1),
                 st.floats(0.01, 30.0), st.floats(0.0, 2.0))
# a figure replaced: where, which step, the value (mostly numbers, sometimes not)
MUTATION = st.tuples(st.sampled_from(["sample_rate_Hz", "ramp_s"] + STEP_FIELDS),
                     st.integers(0, 3),
                     st.one_of(NASTY_OR_ANY, NASTY_OR_ANY, st.booleans(), st.text(max_size=2),
                               st.none(), st.lists(ANY_FLOAT, max_size=2)))
# a [limits] value: the ceiling's moved towards safety by a factor, or moved by any factor,
# or anything at all
SAFER = st.floats(0.2, 1.0).map(lambda k: ("safer", k))
LIMIT_VALUE = st.one_of(SAFER, SAFER, st.floats(0.01, 3.0).map(lambda k: ("factor", k)),
                        st.one_of(NASTY_OR_ANY, st.booleans(), st.text(max_size=2)).map(
                            lambda v: ("raw", v)))


def limit_value(ceiling: Limits, name: str, how: str, v):
    if how == "raw" or name not in LIMIT_NAMES:
        return v
    top = getattr(ceiling, name)
    if how == "safer" and name in SAFER_WHEN_HIGHER:
        return top / v
    return top * v


def build_case(args):
    """(ceiling, protocol mapping) from a sane protocol near the ceiling, 0–3 of its figures
    replaced by NaN, inf, huge, negative or any float (or a string, bool, list, None), and
    [limits] from 0.01× to 3× the ceiling's or anything at all."""
    ceiling, rate, ramp, raw_steps, mutations, raw_limits = args
    steps = [{"current_A": c * ceiling.current_A, "frequency_Hz": f,
              "amplitude_m": a * ceiling.stroke_m, "duration_s": d, "settle_s": z}
             for c, f, a, d, z in raw_steps]
    data = {"name": "gen", "sample_rate_Hz": rate, "ramp_s": ramp, "steps": steps}
    for where, k, value in mutations:
        if where in ("sample_rate_Hz", "ramp_s"):
            data[where] = value
            continue
        step = steps[k % len(steps)]
        if where == "cycles":
            step.pop("duration_s", None)
        step[where] = value
    if raw_limits:
        data["limits"] = {name: limit_value(ceiling, name, how, v)
                          for name, (how, v) in raw_limits.items()}
    return ceiling, data


CASES = st.tuples(st.sampled_from(CEILINGS), st.sampled_from([100.0, 1000.0, 5000.0]),
                  st.floats(0.0, 2.0), st.lists(STEP, min_size=1, max_size=4),
                  st.lists(MUTATION, max_size=3),
                  st.dictionaries(st.sampled_from(LIMIT_NAMES), LIMIT_VALUE, max_size=3)
                  ).map(build_case)


def assert_inside(lim, ceiling) -> None:
    """Every limit finite and at or inside the ceiling (towards safety)."""
    for name in LIMIT_NAMES:
        got, top = getattr(lim, name), getattr(ceiling, name)
        assert math.isfinite(got)
        assert got >= top if name in SAFER_WHEN_HIGHER else 0 < got <= top


def test_property_no_protocol_loosens_the_ceiling():
    """250 cases (max_examples=250; run alone, 35 protocols load and 215 are refused — the
    split moves a little with the test order). Either a protocol loads and every effective
    limit is at or inside the ceiling, every figure finite and in range, every step inside the
    limits; or loading/validation raises the project's one-line `UserError`."""
    seen = Counter()

    @settings(max_examples=250, deadline=None, derandomize=True, database=None,
              suppress_health_check=[HealthCheck.too_slow])
    @given(CASES)
    def check(case):
        ceiling, data = case
        try:
            p = Protocol.from_dict(data, source="gen.toml")
            lim = p.effective_limits(ceiling)
        except UserError as exc:
            assert "\n" not in str(exc) and str(exc)
            seen["refused"] += 1
            return
        seen["accepted"] += 1
        assert_inside(lim, ceiling)
        lo, hi = SAMPLE_RATE_RANGE_HZ
        assert lo <= p.sample_rate_Hz <= hi and math.isfinite(p.ramp_s) and p.ramp_s >= 0
        for s in p.steps:
            assert 0 <= s.current_A <= lim.current_A and 0 <= s.amplitude_m <= lim.stroke_m
            assert s.frequency_Hz > 0 and s.settle_s >= 0 and 0 < s.record_s < math.inf
        assert p.total_s <= lim.max_duration_s
        assert p.n_samples() * SAMPLE_COLUMNS * 8 <= MEMORY_BUDGET_B

    check()
    assert seen["accepted"] + seen["refused"] == 250
    assert seen["accepted"] >= 15 and seen["refused"] >= 15       # both outcomes exercised


def test_property_tightened_never_loosens():
    """200 cases (max_examples=200; run alone, 140 come back inside the ceiling and 60 are
    refused). `tightened` returns finite limits at or inside the ceiling, or raises a
    one-line LimitError; never anything else."""
    seen = Counter()
    anything = st.one_of(LIMIT_VALUE, st.none(), st.integers(-10, 10**6)).map(
        lambda v: v if isinstance(v, tuple) else ("raw", v))
    # 6 in 10 values move the limit towards safety, the rest are anything; 1 in 10 cases
    # adds an unknown name
    values = st.tuples(st.integers(0, 9), SAFER, anything).map(lambda t: t[1] if t[0] < 6 else t[2])
    overrides_raw = st.tuples(st.dictionaries(st.sampled_from(LIMIT_NAMES), values, max_size=3),
                              st.integers(0, 9)).map(
        lambda t: {**t[0], "brake": ("raw", 1.0)} if t[1] == 9 else t[0])

    @settings(max_examples=200, deadline=None, derandomize=True, database=None)
    @given(st.sampled_from(CEILINGS), overrides_raw)
    def check(ceiling, raw):
        overrides = {k: limit_value(ceiling, k, how, v) for k, (how, v) in raw.items()}
        try:
            lim = ceiling.tightened(overrides)
        except LimitError as exc:
            assert "\n" not in str(exc) and str(exc)
            seen["refused"] += 1
            return
        seen["accepted"] += 1
        assert_inside(lim, ceiling)
        for name, asked in overrides.items():     # a tightening asked for is what is used
            if name in LIMIT_NAMES:
                assert getattr(lim, name) == pytest.approx(asked, rel=1e-9)

    check()
    assert sum(seen.values()) == 200 and seen["accepted"] >= 40 and seen["refused"] >= 20


def test_loaded_file_refusal_names_file_field_and_step(tmp_path):
    f = tmp_path / "nan.toml"
    f.write_text(toml(limits="stroke_m = nan"))
    with pytest.raises(ProtocolError) as info:
        load_protocol(f)
    assert one_line(str(info.value)) == f"{f}: [limits] stroke_m = nan is not a finite number"
