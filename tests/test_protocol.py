"""Protocols: the standard one, TOML round trip, errors."""
from __future__ import annotations

import pytest

from workbench.protocol import Protocol, ProtocolError, Step, load_protocol, save_protocol, standard_protocol

pytestmark = pytest.mark.xdist_group("protocol")


def test_standard_protocol_is_the_issue_matrix():
    p = standard_protocol()
    assert len(p.steps) == 15
    assert sorted({s.current_A for s in p.steps}) == [0.0, 0.25, 0.5, 0.75, 1.0]
    assert sorted({s.frequency_Hz for s in p.steps}) == [1.0, 2.0, 4.0]
    assert {s.amplitude_m for s in p.steps} == {0.010}
    assert p.sample_rate_Hz == 1000.0
    assert p.n_samples(include_settle=False) == 90_000
    assert p.n_samples() == 90_000 + 15 * 1000
    # current is the outer loop: it changes only every 3 steps
    assert [s.current_A for s in p.steps[:4]] == [0.0, 0.0, 0.0, 0.25]


def test_round_trip(tmp_path):
    p = Protocol(steps=(Step(0.5, 2.0, 0.005, cycles=10, settle_s=0.5),
                        Step(1.0, 1.0, 0.01, duration_s=3.0)), name="x", limits={"force_N": 2000})
    q = load_protocol(save_protocol(p, tmp_path / "p.toml"))
    assert q == p
    assert q.steps[0].record_s == 5.0


@pytest.mark.parametrize("text, match", [
    ("[[steps]]\ncurrent_A = 0.5\nfrequency_Hz = 1\namplitude_m = 0.01\n", "exactly one of"),
    ("[[steps]]\ncurrent_A = 0.5\nfrequency_Hz = 1\nduration_s = 2\n", "lacks amplitude_m"),
    ("[[steps]]\ncurrent_A = -1\nfrequency_Hz = 1\namplitude_m = 0.01\ncycles = 2\n", "≥ 0"),
    ("[[steps]]\ncurent_A = 1\n", "unknown key"),
    ("steps = [", "not valid TOML"),
])
def test_bad_protocols_name_the_file(tmp_path, text, match):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ProtocolError, match=match) as info:
        load_protocol(f)
    assert "bad.toml" in str(info.value)


STEP_TEXT = "current_A = 0.5\nfrequency_Hz = 2.0\namplitude_m = 0.01\n{last}\nsettle_s = 0.5\n"


@pytest.mark.parametrize("field", ["current_A", "frequency_Hz", "amplitude_m", "duration_s",
                                   "cycles", "settle_s"])
@pytest.mark.parametrize("value", ["nan", "inf", "-inf"])
def test_non_finite_figures_name_the_field_and_the_step(tmp_path, field, value):
    last = "cycles = 4" if field == "cycles" else "duration_s = 2.0"
    second = STEP_TEXT.format(last=last).replace(f"{field} = ", f"{field} = {value} #", 1)
    f = tmp_path / "bad.toml"
    f.write_text("[[steps]]\n" + STEP_TEXT.format(last="duration_s = 1.0") + "[[steps]]\n" + second)
    with pytest.raises(ProtocolError) as info:
        load_protocol(f)
    msg = str(info.value)
    assert msg == f"{f}: step 2: {field} = {float(value)} is not a finite number"


@pytest.mark.parametrize("text, match", [
    ('sample_rate_Hz = 0.5\n', "sample_rate_Hz = 0.5 Hz must be ≥ 1 and ≤ 100000 Hz"),
    ('sample_rate_Hz = "fast"\n', "sample_rate_Hz = 'fast' is not a number"),
    ('ramp_s = -1.0\n', "ramp_s = -1 s must be ≥ 0 and ≤ 600 s"),
    ('ramp_s = true\n', "ramp_s = True is not a number"),
    ('limits = 3\n', "[limits] must be a table"),
    ('[limits]\nforce_N = "big"\n', "[limits] force_N = 'big' is not a number"),
    ('[limits]\nbrake = 1.0\n', "[limits] has unknown key 'brake'"),
    ('[defaults]\ncurrent_A = 0.5\nfrequency_Hz = 2.0\namplitude_m = 0.01\nduration_s = 1.0\n'
     '[sweep]\ncurrent_A = [' + ", ".join(["0.1"] * 200) + ']\nfrequency_Hz = ['
     + ", ".join(["1.0"] * 100) + ']\n', "has 20001 steps, more than 10000"),
])
def test_out_of_range_and_mistyped_figures(tmp_path, text, match):
    f = tmp_path / "bad.toml"
    body = "[[steps]]\n" + STEP_TEXT.format(last="duration_s = 1.0")
    f.write_text(text + body if not text.startswith("[") else body + text)
    with pytest.raises(ProtocolError) as info:
        load_protocol(f)
    assert match in str(info.value) and "\n" not in str(info.value)
    assert str(info.value).startswith(str(f))


def test_a_protocol_built_in_code_is_checked_too():
    """The GUI's protocol editor builds a Protocol directly: the same checks apply."""
    with pytest.raises(ProtocolError, match="protocol: step 1: amplitude_m = nan is not a finite"):
        Protocol(steps=(Step(0.5, 2.0, float("nan"), duration_s=1.0),))
    with pytest.raises(ProtocolError, match="memory budget"):
        Protocol(steps=(Step(0.5, 2.0, 0.01, duration_s=20_000.0),), sample_rate_Hz=100_000.0)


# --- the lab keys: target peak velocity, warm-up cycles, test tags, [evaluation] -------------
def test_peak_velocity_gives_the_frequency_and_round_trips(tmp_path):
    import math
    f = tmp_path / "p.toml"
    f.write_text("[evaluation]\nwindow_fraction = 0.05\nmax_cycles = 5\n"
                 "[defaults]\namplitude_m = 0.01\ncycles = 8\nwarmup_cycles = 3\n"
                 "test = 'characteristic'\n"
                 "[sweep]\ncurrent_A = [0.0, 1.0]\npeak_velocity_m_s = [0.13, 0.52]\n")
    p = load_protocol(f)
    assert [round(s.frequency_Hz * 2 * math.pi * s.amplitude_m, 12) for s in p.steps] == \
        [0.13, 0.52, 0.13, 0.52]
    assert p.steps[0].segment_extras() == {"peak_velocity_m_s": 0.13, "warmup_cycles": 3.0,
                                           "test": "characteristic"}
    assert p.evaluation == {"window_fraction": 0.05, "max_cycles": 5.0}
    assert load_protocol(save_protocol(p, tmp_path / "q.toml")) == p
    # a protocol without the lab keys writes and reads exactly as before
    plain = standard_protocol()
    assert "evaluation" not in plain.to_dict() and "test" not in plain.steps[0].to_dict()


@pytest.mark.parametrize("text, match", [
    ("[[steps]]\ncurrent_A = 0\namplitude_m = 0.01\npeak_velocity_m_s = -1\ncycles = 2\n",
     "peak_velocity_m_s = -1 m/s must be > 0"),
    ("[[steps]]\ncurrent_A = 0\namplitude_m = 0.01\npeak_velocity_m_s = nan\ncycles = 2\n",
     "peak_velocity_m_s = nan is not a finite number"),
    ("[[steps]]\ncurrent_A = 0\namplitude_m = 0.01\nfrequency_Hz = 1\npeak_velocity_m_s = 0.5\n"
     "cycles = 2\n", "does not match"),
    ("[[steps]]\ncurrent_A = 0\namplitude_m = 0.01\nfrequency_Hz = 1\ncycles = 2\n"
     "warmup_cycles = 2\n", "the whole"),
    ("[[steps]]\ncurrent_A = 0\namplitude_m = 0.01\nfrequency_Hz = 1\ncycles = 4\n"
     "warmup_cycles = 1.5\n", "whole number"),
    ("[[steps]]\ncurrent_A = 0\namplitude_m = 0.01\nfrequency_Hz = 1\ncycles = 4\n"
     "test = 'wobble'\n", "test = 'wobble' is not one of"),
    ("[[steps]]\ncurrent_A = 0\namplitude_m = 0.01\nfrequency_Hz = 1\ncycles = 4\n"
     "test = 3\n", "is not text"),
    ("[evaluation]\nwindow = 0.05\n[[steps]]\ncurrent_A = 0\namplitude_m = 0.01\n"
     "frequency_Hz = 1\ncycles = 4\n", "[evaluation] has unknown key 'window'"),
    ("[evaluation]\nwindow_fraction = 0.5\n[[steps]]\ncurrent_A = 0\namplitude_m = 0.01\n"
     "frequency_Hz = 1\ncycles = 4\n", "window_fraction = 0.5 must be > 0 and ≤ 0.25"),
    ("[[steps]]\ncurrent_A = 0\namplitude_m = 0.01\npeak_velocity_m_s = 200\ncycles = 4\n",
     "peak_velocity_m_s = 200 m/s must be > 0 and ≤ 10"),
])
def test_bad_lab_keys_name_the_field(tmp_path, text, match):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ProtocolError, match="") as info:
        load_protocol(f)
    assert match in str(info.value) and "\n" not in str(info.value), str(info.value)
    assert str(info.value).startswith(str(f))


def test_a_peak_velocity_never_loosens_the_limits():
    """A target velocity is only another way to give the frequency: the frequency's range, the
    samples per cycle and the rig's limits still apply."""
    from workbench.protocol import Protocol, ProtocolError, Step
    from workbench.safety import Limits
    with pytest.raises(ProtocolError, match="frequency_Hz = .* must be"):
        Protocol.from_dict({"steps": [{"current_A": 0.0, "amplitude_m": 0.001,
                                       "peak_velocity_m_s": 5.0, "cycles": 4}]})
    with pytest.raises(ProtocolError, match="samples per cycle"):
        Protocol.from_dict({"sample_rate_Hz": 100.0,
                            "steps": [{"current_A": 0.0, "amplitude_m": 0.01,
                                       "peak_velocity_m_s": 1.04, "cycles": 4}]})
    p = Protocol(steps=(Step(0.0, 1.0, 0.02, cycles=4.0, test="friction"),))
    with pytest.raises(ProtocolError, match="stroke limit"):
        p.effective_limits(Limits())


def test_shipped_lab_protocols_load_and_keep_inside_the_limits():
    from workbench.protocol import PROTOCOL_DIR, resolve_protocol
    from workbench.safety import Limits
    names = sorted(q.stem for q in PROTOCOL_DIR.glob("lab-*.toml"))
    assert {"lab-speeds", "lab-friction", "lab-gas", "lab-current-step", "lab-thermal",
            "lab-hysteresis", "lab-velocity-steps", "lab-full"} <= set(names)
    for name in names:
        p = resolve_protocol(name)
        p.effective_limits(Limits())
        assert all(s.test for s in p.steps), name
    speeds = resolve_protocol("lab-speeds")
    assert sorted({s.peak_velocity_m_s for s in speeds.steps}) == [0.052, 0.13, 0.26, 0.52, 1.04]
