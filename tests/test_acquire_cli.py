"""CLI: workbench acquire / sessions / import — outputs, exit codes, one-line errors."""
from __future__ import annotations

import json

import numpy as np
import pytest

import sessions
from workbench.cli import main

pytestmark = pytest.mark.xdist_group("acquire")

SHORT = """name = "short"
sample_rate_Hz = 1000.0
ramp_s = 0.2
[defaults]
amplitude_m = 0.01
duration_s = 0.5
settle_s = 0.2
[sweep]
current_A = [0.0, 1.0]
frequency_Hz = [2.0]
"""


@pytest.fixture
def short_protocol(tmp_path):
    f = tmp_path / "short.toml"
    f.write_text(SHORT)
    return f


def test_acquire_sim_with_effect_and_sessions_commands(tmp_path, short_protocol, capsys):
    out = tmp_path / "s"
    rc = main(["acquire", "--backend", "sim", "--protocol", str(short_protocol), "--out", str(out),
               "--operator", "ana", "--damper-id", "D1", "--notes", "", "--seed", "4",
               "--effect", "channel_skew:delay_s=0.002", "--no-progress"])
    assert rc == 0
    s = sessions.open_session(out)
    assert len(s.samples) == 1400
    assert s.metadata["backend"]["simulation"]["effects"] == {"channel_skew": {"delay_s": 0.002}}
    assert s.metadata["channels"]["force_N"]["kind"] == "simulated"
    capsys.readouterr()
    assert main(["sessions", "list", str(tmp_path)]) == 0
    assert s.session_id in capsys.readouterr().out
    assert main(["sessions", "show", str(out)]) == 0
    shown = capsys.readouterr().out
    assert "ana" in shown and "1400 rows" in shown
    assert main(["sessions", "show", str(out), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["damper_id"] == "D1"


def test_acquire_breach_exit_code_and_message(tmp_path, capsys):
    f = tmp_path / "big.toml"
    f.write_text(SHORT.replace("amplitude_m = 0.01", "amplitude_m = 0.0149"))   # crank: +0.2 mm
    rc = main(["acquire", "--protocol", str(f), "--out", str(tmp_path / "s"), "--no-progress",
               "--operator", "", "--damper-id", "", "--notes", ""])
    assert rc == 3
    err = capsys.readouterr().err
    assert "stroke" in err and "current set to 0 A" in err
    assert sessions.open_session(tmp_path / "s").metadata["result"]["status"] == "breach"


@pytest.mark.parametrize("argv, match", [
    (["--protocol", "nope.toml"], "neither a file nor a shipped protocol"),
    (["--effect", "channel_skew:delay_s"], "p=v"),
    (["--effect", "warp_drive"], "unknown effect"),
    (["--backend", "nidaqmx"], "--rig-config"),
    (["--backend", "replay"], "--source"),
])
def test_acquire_bad_input_exit_2(tmp_path, capsys, argv, match):
    rc = main(["acquire", "--out", str(tmp_path / "s"), "--no-progress", "--operator", "",
               "--damper-id", "", "--notes", ""] + argv)
    assert rc == 2
    err = capsys.readouterr().err.strip()
    assert match in err and len(err.splitlines()) == 1
    assert not (tmp_path / "s").exists()


def test_nidaqmx_without_driver_is_one_sentence(tmp_path, capsys):
    from drivers.nidaq import example_rig_config

    cfg = example_rig_config()
    rig = tmp_path / "rig.toml"
    rig.write_text(
        f'[force]\nphysical_channel = "{cfg.force.physical_channel}"\n'
        f'[displacement]\nphysical_channel = "{cfg.displacement.physical_channel}"\n'
        f'[current_output]\nphysical_channel = "{cfg.current_output.physical_channel}"\n')
    rc = main(["acquire", "--backend", "nidaqmx", "--rig-config", str(rig), "--out",
               str(tmp_path / "s"), "--no-progress", "--operator", "", "--damper-id", "",
               "--notes", ""])
    err = capsys.readouterr().err
    assert rc == 4
    assert "NI-DAQmx driver is not installed" in err and "safe state" in err
    assert not (tmp_path / "s").exists()          # nothing recorded, nothing left behind


def test_replay_cli(tmp_path, short_protocol):
    main(["acquire", "--protocol", str(short_protocol), "--out", str(tmp_path / "a"),
          "--no-progress", "--operator", "", "--damper-id", "", "--notes", ""])
    rc = main(["acquire", "--backend", "replay", "--source", str(tmp_path / "a"), "--out",
               str(tmp_path / "b"), "--no-progress", "--operator", "", "--damper-id", "",
               "--notes", ""])
    assert rc == 0
    a = sessions.open_session(tmp_path / "a").samples
    b = sessions.open_session(tmp_path / "b")
    np.testing.assert_array_equal(a["force_N"], b.samples["force_N"])
    assert b.metadata["backend"]["source_session_id"] == sessions.open_session(tmp_path / "a").session_id
    assert [seg["current_A"] for seg in b.segments] == [0.0, 1.0]


def test_import_cli(tmp_path, capsys):
    good = tmp_path / "10mm1Hz0x5A.txt"
    t = np.arange(0, 1, 0.001)
    np.savetxt(good, np.column_stack([t, 10 * np.sin(2 * np.pi * t),
                                      20 * np.pi * np.cos(2 * np.pi * t), 300 * np.cos(2 * np.pi * t)]))
    cols = "time_s,displacement_mm,velocity_mm_s,force_N"
    assert main(["import", str(good), "--out", str(tmp_path / "s"), "--columns", cols,
                 "--current-from-name"]) == 0
    s = sessions.open_session(tmp_path / "s")
    assert s.segments[0]["current_A"] == 0.5 and len(s.samples) == 1000
    bad = tmp_path / "bad.txt"
    bad.write_text("0 1 2 3\n0.001 1 2 3\n0.0005 1 2 3\n")
    capsys.readouterr()
    assert main(["import", str(good), str(bad), "--out", str(tmp_path / "s2"), "--columns", cols,
                 "--current", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert "bad.txt, line 3" in err and "not strictly increasing" in err
    assert len(err.splitlines()) == 1
    assert not (tmp_path / "s2").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
