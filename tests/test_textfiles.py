"""Files a user points at: a folder, binary junk or a missing file is one error line, exit 2."""
from __future__ import annotations

import pytest

from drivers.nidaq import RigConfigError, load_rig_config
from fits.estimation.fitfile import FitFileError, read_dict
from sessions.store import SessionError, read_metadata
from workbench.cli import main
from workbench.protocol import ProtocolError, load_protocol

LOADERS = [(load_protocol, ProtocolError), (load_rig_config, RigConfigError),
           (read_dict, FitFileError)]


@pytest.fixture
def bad_files(tmp_path):
    binary = tmp_path / "junk.toml"
    binary.write_bytes(b"\xff\xfe\x00\x81 not text")
    (tmp_path / "folder.toml").mkdir()
    return {"folder": (tmp_path / "folder.toml", "is a folder"),
            "binary": (binary, "not a UTF-8 text file"),
            "missing": (tmp_path / "none.toml", "does not exist")}


@pytest.mark.parametrize("load, error", LOADERS)
@pytest.mark.parametrize("case", ["folder", "binary", "missing"])
def test_loaders_say_what_is_wrong(bad_files, load, error, case):
    path, words = bad_files[case]
    with pytest.raises(error, match=words):
        load(path)


def test_session_metadata_that_is_not_text(tmp_path):
    (tmp_path / "metadata.json").write_bytes(b"\x89PNG\r\n\x1a\n")
    with pytest.raises(SessionError, match="not a UTF-8 text file"):
        read_metadata(tmp_path)


def test_cli_gives_one_line_and_exit_2(bad_files, tmp_path, capsys):
    path, words = bad_files["folder"]
    rc = main(["acquire", "--backend", "sim", "--protocol", str(path), "--out",
               str(tmp_path / "out")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and words in err, err


def test_cli_cannot_write_output_is_one_line(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    rc = main(["acquire", "--backend", "sim", "--out", str(blocker / "session")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "error" in err, err


def test_cli_turns_any_other_os_error_into_one_line(monkeypatch, capsys):
    import workbench.commands.sessions as sessions_command

    def fails(args):
        raise PermissionError(13, "Permission denied", "/somewhere/locked")
    monkeypatch.setattr(sessions_command, "run", fails)
    rc = main(["sessions", "list", "."])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err == "workbench sessions: error: /somewhere/locked: Permission denied"
