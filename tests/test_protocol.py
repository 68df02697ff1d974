"""Protocols: the standard one, TOML round trip, errors."""
from __future__ import annotations

import pytest

from workbench.protocol import (Protocol, ProtocolError, Step, load_protocol, save_protocol,
                                standard_protocol)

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
