"""Reading the small text files a user points at (protocols, rig configurations, fit files,
session metadata): every way the file can be wrong becomes one error line, never a traceback.

    data = read_toml(path, "protocol file", ProtocolError)
    data = read_json(path, "fit file", FitFileError)
"""
from __future__ import annotations

import json
import tomllib
from pathlib import Path
from typing import Any


def read_text(path, what: str, error: type[Exception] = ValueError) -> str:
    path = Path(path)
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise error(f"{what} {path} does not exist") from None
    except IsADirectoryError:
        raise error(f"{what} {path} is a folder, not a file") from None
    except UnicodeDecodeError:
        raise error(f"{what} {path} is not a UTF-8 text file") from None
    except OSError as exc:
        raise error(f"cannot read {what} {path}: {exc.strerror or exc}") from None


def read_toml(path, what: str, error: type[Exception] = ValueError) -> dict[str, Any]:
    text = read_text(path, what, error)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{path}: not valid TOML ({exc})") from None


def read_json(path, what: str, error: type[Exception] = ValueError) -> Any:
    text = read_text(path, what, error)
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise error(f"{path} is not valid JSON (line {exc.lineno}: {exc.msg})") from None
