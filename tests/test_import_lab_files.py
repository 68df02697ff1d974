"""Real lab exports: one file for a whole protocol, transients flagged, any honest sample clock."""
from __future__ import annotations

import numpy as np
import pytest

from fits.estimation.fit import fit
from sessions.importers import ImportFileError, import_files
from sessions.store import fit_mask, with_transients_scored
from tests.rig_exports import LEVELS_A, protocol_record, write_csv
from workbench.cli import main

pytestmark = pytest.mark.xdist_group("lab_files")
LEVEL_S = 4.0                      # each current held 4 s after 0.5 s of rest
END_S = 0.5 + len(LEVELS_A) * LEVEL_S   # the press stops 0.5 s before the record ends


@pytest.fixture(scope="module")
def record():
    return protocol_record(level_s=LEVEL_S)


@pytest.fixture(scope="module")
def one_file(record, tmp_path_factory):
    d = tmp_path_factory.mktemp("one")
    return import_files([write_csv(d / "protocol.csv", record)], d / "session")


def test_one_file_is_split_where_the_measured_current_steps(one_file):
    segs = one_file.segments
    assert [round(s["current_A"], 2) for s in segs] == list(LEVELS_A)
    assert all("split where the measured current steps" in s["current_source"] for s in segs)
    # boundaries within the coil's rise (20 ms) of the true steps
    for k, s in enumerate(segs[1:], start=1):
        assert s["start_s"] == pytest.approx(0.5 + LEVEL_S * k, abs=0.1)
    for s in segs:
        assert s["excitation"] == "sine" and s["frequency_source"] == "displacement"
        assert s["frequency_Hz"] == pytest.approx(2.0, rel=0.005)
    # the amplitude of the steady middle segments; the first and last carry the ramps
    for s in segs[1:-1]:
        assert s["amplitude_m"] == pytest.approx(0.010, rel=0.02)


def test_run_in_from_rest_and_stop_are_flagged_not_deleted(one_file, record):
    first, last = one_file.segments[0], one_file.segments[-1]
    kinds = {tr["kind"]: tr for tr in first["transients"]}
    assert "run_in" in kinds and kinds["run_in"]["start_s"] == pytest.approx(0.0)
    # the press ramps up over 0.5–1.5 s: the run-in covers the rest and the ramp
    assert 1.4 <= kinds["run_in"]["stop_s"] <= 2.6
    stop = {tr["kind"]: tr for tr in last["transients"]}["stop"]
    assert END_S - 1.6 <= stop["start_s"] <= END_S - 0.9   # the ramp-down starts 1 s before
    assert len(one_file.samples) == len(record["time_s"])   # every row kept
    scored = fit_mask(one_file.samples, one_file.metadata)
    t = one_file.samples["time_s"].to_numpy()
    assert not scored[t < 1.4].any() and not scored[t > END_S - 0.9].any()
    assert with_transients_scored(one_file.metadata)["score_transients"] is True
    assert fit_mask(one_file.samples, with_transients_scored(one_file.metadata)).all()


def test_per_level_fit_of_one_file_matches_the_levels_as_separate_files(one_file, record,
                                                                        tmp_path):
    t = record["time_s"]
    files = []
    for k in range(len(LEVELS_A)):
        lo, hi = np.searchsorted(t, [0.5 + LEVEL_S * k - (0.5 if k == 0 else 0),
                                     0.5 + LEVEL_S * (k + 1) + (0.5 if k == 4 else 0)])
        files.append(write_csv(tmp_path / f"level{k}.csv", record, slice(lo, hi)))
    separate = import_files(files, tmp_path / "separate")
    rms_one = fit(one_file.samples, metadata=one_file.metadata, parallel=False).metrics["rmse_N"]
    rms_sep = fit(separate.samples, metadata=separate.metadata, parallel=False).metrics["rmse_N"]
    assert rms_one == pytest.approx(rms_sep, rel=0.02)
    assert rms_one < 10.0                                  # noise 3 N
    # without the split, one parameter set for five levels cannot fit
    unsplit = import_files([write_csv(tmp_path / "p.csv", record)], tmp_path / "unsplit",
                           split=False)
    assert fit(unsplit.samples, metadata=unsplit.metadata, parallel=False).metrics["rmse_N"] > 5 * rms_one


def test_names_win_where_they_carry_the_conditions(record, tmp_path):
    t = record["time_s"]
    lo, hi = np.searchsorted(t, [0.5 + LEVEL_S, 0.5 + 2 * LEVEL_S])
    s = import_files([write_csv(tmp_path / "10mm2Hz0x25A.csv", record, slice(lo, hi))],
                     tmp_path / "s")
    seg, = s.segments
    assert seg["frequency_source"] == "file name" and seg["frequency_Hz"] == 2.0
    assert seg["amplitude_source"] == "file name" and seg["amplitude_m"] == 0.010
    assert seg["current_source"].startswith("column")       # the measured channel wins


def test_rounded_time_stamps_import_and_fit_with_no_manual_step(tmp_path):
    rec = protocol_record(levels=(0.5,), level_s=8.0, rate_Hz=3004.8, frequency_Hz=1.5)
    path = write_csv(tmp_path / "random_rig.csv", rec, time_decimals=4)     # 0.1 ms stamps
    steps = np.diff(np.round(rec["time_s"], 4))
    assert len(np.unique(np.round(steps, 6))) >= 2          # 0.3 and 0.4 ms alternate
    s = import_files([path], tmp_path / "s")
    assert s.metadata["sample_rate_Hz"] == pytest.approx(3004.8, rel=1e-6)
    assert any("0.1 ms" in c or "rounded" in c for c in s.metadata["sample_clock"])
    result = fit(s.samples, metadata=s.metadata, mode="global", parallel=False)
    assert np.isfinite(result.metrics["rmse_N"]) and result.metrics["rmse_N"] < 10.0


def test_a_real_gap_is_one_line_naming_it(tmp_path, capsys):
    rec = protocol_record(levels=(0.5,), level_s=4.0)
    keep = np.ones(rec["time_s"].size, bool)
    keep[2000:2500] = False                                  # 0.5 s missing at 2.0 s
    path = write_csv(tmp_path / "gap.csv", {k: v[keep] for k, v in rec.items()})
    with pytest.raises(ImportFileError, match=r"gap of 0\.5\d* s at 1\.99\d* s"):
        import_files([path], tmp_path / "s")
    assert main(["import", str(path), "--out", str(tmp_path / "s")]) != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "gap" in err[0] and "--sample-rate" in err[0]
    assert not (tmp_path / "s").exists()


def test_sample_rate_option_rebuilds_the_time_axis(tmp_path):
    rec = protocol_record(levels=(0.5,), level_s=4.0)
    rec["time_s"] = rec["time_s"] + np.random.default_rng(1).normal(0, 0.2e-3, rec["time_s"].size)
    rec["time_s"][::500] += 0.004                             # stamps no clock would give
    path = write_csv(tmp_path / "bad_clock.csv", rec)
    with pytest.raises(ImportFileError):
        import_files([path], tmp_path / "s")
    s = import_files([path], tmp_path / "s", sample_rate_Hz=1000.0)
    assert np.allclose(np.diff(s.samples["time_s"].to_numpy()), 1e-3)
    assert "--sample-rate" in s.metadata["sample_clock"][0]


def test_fit_leaves_transients_out_and_the_option_puts_them_back(one_file, capsys):
    import json
    assert main(["fit", str(one_file.path), "--json", "--no-holdout"]) == 0
    default = json.loads(capsys.readouterr().out)
    assert main(["fit", str(one_file.path), "--json", "--no-holdout", "--include-transients"]) == 0
    included = json.loads(capsys.readouterr().out)
    assert included["metrics"]["n_samples"] > default["metrics"]["n_samples"]


def test_replay_of_an_imported_protocol_keeps_its_levels_and_run_in(one_file, tmp_path):
    from sessions.store import open_session
    assert main(["acquire", "--backend", "replay", "--source", str(one_file.path), "--out",
                 str(tmp_path / "r"), "--no-progress", "--operator", "", "--damper-id", "",
                 "--notes", ""]) == 0
    replayed = open_session(tmp_path / "r")
    assert [round(s["current_A"], 2) for s in replayed.segments] == list(LEVELS_A)
    run_in = one_file.segments[0]["transients"][0]
    first = replayed.segments[0]
    assert first["settle_stop_s"] - first["settle_start_s"] == pytest.approx(
        run_in["stop_s"] - run_in["start_s"], abs=0.01)


def test_sessions_show_lists_each_segment_and_where_its_figures_came_from(one_file, capsys):
    assert main(["sessions", "show", str(one_file.path)]) == 0
    out = capsys.readouterr().out
    assert out.count("split where the measured current steps") == len(LEVELS_A)
    assert "2 Hz (displacement)" in out and "run_in 0.00–" in out and "stop " in out


def test_a_tdms_protocol_with_a_command_channel_is_split_where_the_command_steps(record,
                                                                                  tmp_path):
    from nptdms import ChannelObject, TdmsWriter
    t = record["time_s"]
    command = np.array(LEVELS_A)[np.clip(((t - 0.5) // LEVEL_S).astype(int), 0, 4)]
    wf = {"wf_increment": float(t[1] - t[0])}
    path = tmp_path / "protocol.tdms"
    with TdmsWriter(path) as w:
        w.write_segment([ChannelObject("rig", name, values, properties=wf) for name, values in (
            ("displacement_mm", 1e3 * record["displacement_m"]), ("force_N", record["force_N"]),
            ("current_A", record["current_A"]), ("command_A", command))])
    s = import_files([path], tmp_path / "s")
    assert [s_["current_A"] for s_ in s.segments] == pytest.approx(list(LEVELS_A), abs=0.02)
    assert all("split where the command steps" in s_["current_source"] for s_ in s.segments)
    for k, seg in enumerate(s.segments[1:], start=1):
        assert seg["start_s"] == pytest.approx(0.5 + LEVEL_S * k, abs=0.002)   # on the step
