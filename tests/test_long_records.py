"""Long records: the session file in row groups, bounded validation, files joined without a
second copy, and fits of records above the sample budget on whole cycles. Only deterministic
facts here; the time and memory figures are measured by `benchmarks/long_records.py`."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from fits.estimation import data as fd
from fits.estimation.fit import fit
from sessions import schema, store
from sessions.importers import ImportFileError, import_files
from sessions.store import SessionError, open_session, write_session
from tests.rig_exports import protocol_record, write_csv

pytestmark = pytest.mark.xdist_group("sessions")


def table(n: int, rate: float = 1000.0) -> pd.DataFrame:
    t = np.arange(n) / rate
    return pd.DataFrame({"time_s": t, "displacement_m": 0.01 * np.sin(2 * np.pi * t),
                         "velocity_m_s": 0.02 * np.pi * np.cos(2 * np.pi * t),
                         "force_N": 500 * np.cos(2 * np.pi * t),
                         "current_A": np.repeat([0.0, 1.0], [n // 2, n - n // 2]),
                         "segment": np.repeat([0, 1], [n // 2, n - n // 2])})


def test_a_session_longer_than_a_row_group_is_written_in_row_groups(tmp_path, monkeypatch):
    monkeypatch.setattr(store, "ROW_GROUP_ROWS", 1000)
    samples = table(3500)
    s = write_session(tmp_path / "s", samples, {"source": "test"})
    file = pq.ParquetFile(tmp_path / "s" / store.SAMPLES_FILE)
    assert file.num_row_groups == 4
    assert [file.metadata.row_group(k).num_rows for k in range(4)] == [1000, 1000, 1000, 500]
    assert file.metadata.row_group(0).column(0).compression == "ZSTD"
    # plain pandas reads back the very table (canonical dtypes, a fresh index)
    expected = schema.validate_samples(samples)
    pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / "s" / store.SAMPLES_FILE), expected)
    pd.testing.assert_frame_equal(open_session(tmp_path / "s").samples, expected)
    pd.testing.assert_frame_equal(s.samples, expected)
    assert s.metadata["n_samples"] == 3500


def test_an_imported_file_longer_than_a_row_group_reads_back_identical(tmp_path, monkeypatch):
    monkeypatch.setattr(store, "ROW_GROUP_ROWS", 4000)
    rec = protocol_record(levels=(0.0, 1.0), level_s=5.0)
    s = import_files([write_csv(tmp_path / "p.csv", rec)], tmp_path / "s")
    n = len(rec["time_s"])
    assert pq.ParquetFile(tmp_path / "s" / store.SAMPLES_FILE).num_row_groups == -(-n // 4000)
    again = open_session(tmp_path / "s").samples
    pd.testing.assert_frame_equal(again, s.samples)
    pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / "s" / store.SAMPLES_FILE), again)
    assert list(again.columns) == [c for c in schema.DTYPES if c in again.columns]
    assert len(again) == n and again["segment"].dtype == np.int32


def test_files_join_as_concat_would_a_column_one_file_lacks_is_refused_at_its_row(tmp_path):
    rec = protocol_record(levels=(0.0, 1.0), level_s=3.0)
    a = write_csv(tmp_path / "a.csv", rec, slice(0, 3000))
    b = write_csv(tmp_path / "b.csv", rec, slice(3000, None))
    two = import_files([a, b], tmp_path / "two")
    assert len(two.samples) == len(rec["time_s"])
    assert np.all(np.diff(two.samples["time_s"].to_numpy()) > 0)
    # the first file has a command column the second lacks: NaN in the second's rows
    frame = pd.read_csv(b)
    frame["command_A"] = frame["current_A"].round(1)
    frame.to_csv(tmp_path / "c.csv", index=False)
    with pytest.raises(ImportFileError, match=f"non-finite value in row {len(frame)}$"):
        import_files([tmp_path / "c.csv", a], tmp_path / "mixed")
    assert not (tmp_path / "mixed").exists()


def test_validation_names_the_same_row_whatever_the_chunk(tmp_path, monkeypatch):
    monkeypatch.setattr(schema, "CHECK_ROWS", 7)
    bad = table(100)
    bad.loc[43, "force_N"] = np.inf
    with pytest.raises(schema.SampleTableError, match="non-finite value in row 43$"):
        schema.validate_samples(bad)
    late = table(100)
    late.loc[49, "time_s"] = late.loc[48, "time_s"]       # 49 = 7 × 7: the first row of a chunk
    with pytest.raises(SessionError, match="not strictly increasing at row 49$"):
        write_session(tmp_path / "s", late, {})
    assert list(tmp_path.iterdir()) == []


def test_a_shuffled_table_gives_the_record_of_the_ordered_one():
    ordered = table(3000)
    shuffled = ordered.sample(frac=1.0, random_state=1)
    a, b = fd.record_from_samples(ordered), fd.record_from_samples(shuffled)
    for name in ("t", "x", "v", "f", "i", "seg"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert np.array_equal(shuffled.index.to_numpy()[b.rows], a.rows)


def test_a_fit_above_the_sample_budget_says_so_and_uses_whole_cycles(tmp_path):
    rec = protocol_record(levels=(0.0, 1.0), level_s=6.0)
    s = import_files([write_csv(tmp_path / "p.csv", rec)], tmp_path / "s")
    calls = []
    res = fit(s.samples, metadata=s.metadata, sample_budget=4000, parallel=False,
              holdout=None, progress=lambda f, m: calls.append((f, m)))
    assert calls[0] == (0.0, "preparing")
    note = [w for w in res.warnings if "the budget is 4,000" in w]
    assert len(note) == 1 and "whole steady cycles of each of 2 segment(s)" in note[0]
    used = res.scored_mask
    v = s.samples["velocity_m_s"].to_numpy()
    seg = s.samples["segment"].to_numpy()
    for k in (0, 1):
        rows = np.flatnonzero(used & (seg == k))
        assert 0 < len(rows) <= 2000                       # an equal share of the budget
        assert np.all(np.diff(rows) == 1)                  # one run: the segment's last cycles
        # from the start of a cycle (found on the conditioned velocity: within two samples
        # of the recorded one's upward zero crossing)
        assert any(v[j - 1] < 0 <= v[j] for j in range(rows[0] - 2, rows[0] + 3))
    assert sum(lv.n_samples for lv in res.levels) == used.sum()
