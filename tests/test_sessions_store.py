"""Session store: atomic write, open, validation, settle mask."""
from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

import sessions
from sessions.store import SessionError

pytestmark = pytest.mark.xdist_group("sessions")


def _samples(n=100, segments=2):
    t = np.arange(n) / 100.0
    return pd.DataFrame({"time_s": t, "displacement_m": 0.01 * np.sin(t),
                         "velocity_m_s": 0.01 * np.cos(t), "force_N": 100 * np.cos(t),
                         "current_A": np.repeat(np.linspace(0, 1, segments), n // segments),
                         "segment": np.repeat(np.arange(segments), n // segments)})


def test_write_and_open_round_trip(tmp_path):
    s = sessions.write_session(tmp_path / "s1", _samples(), {"operator": "ana", "segments": [
        {"segment": 0, "start_s": 0.0, "stop_s": 0.49, "settle_start_s": 0.0, "settle_stop_s": 0.1},
        {"segment": 1, "start_s": 0.5, "stop_s": 0.99}]})
    again = sessions.open_session(tmp_path / "s1")
    assert again.session_id == s.session_id
    assert again.metadata["operator"] == "ana"
    assert again.metadata["software_version"]
    assert again.samples["segment"].dtype == np.int32
    assert len(again.samples) == 100
    # plain pandas/json read the files too
    assert len(pd.read_parquet(tmp_path / "s1" / "samples.parquet")) == 100
    assert json.loads((tmp_path / "s1" / "metadata.json").read_text())["operator"] == "ana"
    # settle interval 0.0..0.1 s (10 samples) is flagged out of the fit mask
    assert again.fit_mask().sum() == 90
    assert len(again.segment_samples(0)) == 40
    assert len(again.segment_samples(0, include_settle=True)) == 50


def test_write_refuses_bad_table_and_leaves_nothing(tmp_path):
    bad = _samples()
    bad.loc[10, "time_s"] = 0.0
    with pytest.raises(SessionError, match="not strictly increasing"):
        sessions.write_session(tmp_path / "s", bad, {})
    assert list(tmp_path.iterdir()) == []


def test_write_refuses_existing_unless_overwrite(tmp_path):
    sessions.write_session(tmp_path / "s", _samples(), {"notes": "a"})
    with pytest.raises(SessionError, match="already exists"):
        sessions.write_session(tmp_path / "s", _samples(), {})
    sessions.write_session(tmp_path / "s", _samples(), {"notes": "b"}, overwrite=True)
    assert sessions.open_session(tmp_path / "s").metadata["notes"] == "b"
    assert [p.name for p in tmp_path.iterdir()] == ["s"]


def test_list_sessions(tmp_path):
    for name in ("a", "b"):
        sessions.write_session(tmp_path / name, _samples(), {})
    (tmp_path / "not-a-session").mkdir()
    assert len(sessions.list_sessions(tmp_path)) == 2


def test_open_missing_is_one_sentence(tmp_path):
    with pytest.raises(SessionError, match="does not exist"):
        sessions.open_session(tmp_path / "nope")


def test_fit_mask_works_on_a_bare_pair():
    meta = {"segments": [{"segment": 0, "settle_start_s": 0.0, "settle_stop_s": 0.25}]}
    assert sessions.fit_mask(_samples(), meta).sum() == 75
    assert sessions.fit_mask(_samples(), {}).all()
