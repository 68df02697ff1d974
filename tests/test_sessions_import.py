"""Import: CSV with unit headers, headerless text with --columns, TDMS, bad input, real data."""
from __future__ import annotations

import numpy as np
import pytest

import sessions
from sessions.importers import ImportFileError, import_files
from sessions.names import conditions_from_name

pytestmark = pytest.mark.xdist_group("sessions")
QUIROZ_COLUMNS = "time_s,displacement_mm,velocity_mm_s,force_N"


def _csv(path, header="time_s,displacement_mm,force_kN,current_A", n=300):
    t = np.arange(n) * 0.001
    values = {"time_s": t, "displacement_mm": 10 * np.sin(2 * np.pi * t),
              "force_kN": np.cos(2 * np.pi * t), "force_N": 1e3 * np.cos(2 * np.pi * t),
              "current_A": np.full(n, 0.5)}
    cols = header.split(",")
    lines = [header] + [",".join(f"{values[c][k]:.6f}" for c in cols) for k in range(n)]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_name_parsing():
    assert conditions_from_name("10mm1Hz0x5A.txt") == pytest.approx(
        {"amplitude_m": 0.010, "frequency_Hz": 1.0, "current_A": 0.5})
    assert conditions_from_name("25mm0x25Hz0x75A.txt") == pytest.approx(
        {"amplitude_m": 0.025, "frequency_Hz": 0.25, "current_A": 0.75})


def test_csv_units_and_derived_velocity(tmp_path):
    s = import_files([_csv(tmp_path / "a.csv")], tmp_path / "out")
    df = s.samples
    assert df["force_N"].abs().max() == pytest.approx(1000.0, rel=1e-3)      # kN → N
    assert df["displacement_m"].abs().max() == pytest.approx(0.010, rel=1e-2)  # mm → m
    # velocity derived without lag: 10 mm·2π rad/s at t=0
    assert df["velocity_m_s"].iloc[50] == pytest.approx(0.02 * np.pi * np.cos(2 * np.pi * 0.05),
                                                       rel=1e-3)
    assert s.segments[0]["velocity"].startswith("derived")
    assert (df["current_A"] == 0.5).all()


def test_several_files_make_one_continuous_session(tmp_path):
    a = _csv(tmp_path / "5mm3Hz0x25A.csv", header="time_s,displacement_mm,force_N")
    b = _csv(tmp_path / "5mm3Hz1A.csv", header="time_s,displacement_mm,force_N")
    s = import_files([a, b], tmp_path / "out", current_from_name=True)
    t = s.samples["time_s"].to_numpy()
    assert np.allclose(np.diff(t), 0.001)
    assert [seg["file"] for seg in s.segments] == [a.name, b.name]
    assert [seg["current_A"] for seg in s.segments] == [0.25, 1.0]
    assert s.segments[1]["frequency_Hz"] == 3.0 and s.segments[1]["amplitude_m"] == 0.005
    assert s.segments[1]["start_s"] == pytest.approx(0.3)
    assert s.samples.groupby("segment").size().tolist() == [300, 300]


def test_tdms(tmp_path):
    from nptdms import ChannelObject, TdmsWriter

    n = 500
    t = np.arange(n) * 0.002
    f = tmp_path / "run.tdms"
    with TdmsWriter(f) as w:
        w.write_segment([
            ChannelObject("rig", "displacement_mm", 5 * np.sin(t), properties={"wf_increment": 0.002}),
            ChannelObject("rig", "force_N", 300 * np.cos(t), properties={"wf_increment": 0.002}),
        ])
    s = import_files([f], tmp_path / "out", current_A=0.75)
    assert len(s.samples) == n
    assert s.samples["time_s"].iloc[-1] == pytest.approx(t[-1])
    assert (s.samples["current_A"] == 0.75).all()


@pytest.mark.parametrize("content, kwargs, match", [
    ("", {}, "is empty"),
    ("time_s,displacement_mm,current_A\n0,1,0\n0.001,2,0\n0.002,3,0\n", {}, "line 1: lacks a force column"),
    ("time_s,displacement_mm,force_N\n0,1,2\n0.001,,3\n0.002,3,4\n", {}, "line 3"),
    ("time_s,displacement_mm,force_N\n0,1,2\n0.002,2,3\n0.001,3,4\n", {}, "line 4"),
    ("time_s,displacement_furlong,force_N\n0,1,2\n", {}, "unknown unit"),
    ("time_s;displacement_mm;force_N\n0;1;2\n", {}, "delimiter"),
    ("0,1,2,3\n0.001,1,2,3\n", {"columns": QUIROZ_COLUMNS}, "delimiter"),
    ("0 1 2 3\n0.001 1 nan 3\n0.002 1 2 3\n", {"columns": QUIROZ_COLUMNS}, "line 2"),
    ("0 1 2 3\n0.001 1 2\n", {"columns": QUIROZ_COLUMNS}, "line 2"),
    ("time_s,displacement_mm,force_N\n0,1,2\n0.001,2,3\n0.002,3,4\n", {}, "has no current column"),
])
def test_bad_input_one_line_and_nothing_written(tmp_path, content, kwargs, match):
    f = tmp_path / "in.txt"
    f.write_text(content)
    with pytest.raises(ImportFileError, match=match) as info:
        import_files([f], tmp_path / "out", **kwargs)
    assert "in.txt" in str(info.value) and "\n" not in str(info.value)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.txt"]


@pytest.mark.realdata
def test_real_quiroz_campaign(tmp_path, quiroz_dir):
    files = sorted(quiroz_dir.glob("10mm1Hz*.txt"))
    s = import_files(files, tmp_path / "q", columns=QUIROZ_COLUMNS, current_from_name=True)
    again = sessions.open_session(tmp_path / "q")
    assert len(again.segments) == len(files) == 5
    assert sorted(seg["current_A"] for seg in again.segments) == [0, 0.25, 0.5, 0.75, 1.0]
    assert all(seg["frequency_Hz"] == 1.0 and seg["amplitude_m"] == 0.010 for seg in again.segments)
    df = again.samples
    assert np.all(np.diff(df["time_s"]) > 0)
    assert df["displacement_m"].abs().max() < 0.011     # 10 mm stroke read in metres
    assert 100 < df["force_N"].abs().max() < 10_000
    assert s.metadata["sample_rate_Hz"] == pytest.approx(1000.0)
