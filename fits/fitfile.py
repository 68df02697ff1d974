"""The fit file: a fitted parameter set as JSON, loadable by the simulator and the GUI.

Format `damper-workbench-fit/1` (SI units throughout, listed under "units"):

    {"format": "damper-workbench-fit/1", "software_version": "...", "session_id": "...",
     "mode": "per_level" | "global", "units": {param: unit},
     "levels": [{"current_A", "params", "stderr", "rmse_N", "nrmse", "r2", "validation",
                 "warnings"}],
     "global": {SpencerParams fields} | null,      # global mode: the current law
     "eta_1_s": η or null,                         # field lag, 1/s (null: none)
     "effects": {name: {param: value}},
     "metrics": {...}, "validation": {...}, "warnings": [...]}

`load_damper(path)` gives what a simulator needs: (CurrentTable over the levels with the ends
held, or SpencerParams) and the effects dict.
"""
from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

from fits import spencer
from sessions.textfiles import read_json

FORMAT = "damper-workbench-fit/1"


class FitFileError(ValueError):
    """A fit file that cannot be read; the message names the file."""


def software_version() -> str:
    try:
        from fits._version import __version__
        return str(__version__)
    except Exception:       # noqa: BLE001 - the version is informative only
        return "unknown"


def _clean(obj):
    """JSON-safe copy: NaN/inf → null, numpy scalars → float."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if hasattr(obj, "item") and not isinstance(obj, (str, bytes)):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def _units(mode: str) -> dict[str, str]:
    units = dict(spencer.LEVEL_PARAM_UNITS)
    units.update({"current_A": "A", "rmse_N": "N", "nrmse": "1 (fraction of force p-p)",
                  "eta": "1/s"})
    if mode == "global":
        units.update({"alpha_a": "N/m", "alpha_b": "N/(m·A)", "c0a": "N·s/m",
                      "c0b": "N·s/(m·A)", "c1a": "N·s/m", "c1b": "N·s/(m·A)"})
    return units


def fit_to_dict(result) -> dict[str, Any]:
    g = result.global_params
    glob = None
    eta = None
    if g is not None:
        glob = {k: v for k, v in g.to_dict().items()}
        eta = g.eta if math.isfinite(g.eta) else None
    return _clean({
        "format": FORMAT, "software_version": software_version(),
        "session_id": result.session_id, "mode": result.mode, "units": _units(result.mode),
        "levels": [{"current_A": lv.current_A, "params": lv.params, "stderr": lv.stderr,
                    "rmse_N": lv.rmse_N, "nrmse": lv.nrmse, "r2": lv.r2,
                    "validation": lv.validation, "warnings": lv.warnings}
                   for lv in result.levels],
        "global": glob, "global_stderr": result.global_stderr or {}, "eta_1_s": eta,
        "effects": result.effects, "metrics": result.metrics, "validation": result.validation,
        "warnings": result.warnings,
    })


def write_fit(result, path) -> Path:
    """Write atomically (temporary file, then rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(fit_to_dict(result), indent=2, allow_nan=False), encoding="utf-8")
    os.replace(tmp, path)
    return path


def read_dict(path) -> dict[str, Any]:
    path = Path(path)
    data = read_json(path, "fit file", FitFileError)
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise FitFileError(f"{path} is not a {FORMAT} fit file")
    if data.get("mode") not in ("per_level", "global"):
        raise FitFileError(f"{path}: unknown mode {data.get('mode')!r}")
    if data["mode"] == "global" and not data.get("global"):
        raise FitFileError(f"{path}: global fit without its 'global' parameters")
    if data["mode"] == "per_level" and not data.get("levels"):
        raise FitFileError(f"{path}: per-level fit without levels")
    return data


def _num(v) -> float:
    return float("nan") if v is None else float(v)


def _spencer_of(data: dict, path) -> spencer.SpencerParams | spencer.CurrentTable:
    try:
        if data["mode"] == "global":
            g = dict(data["global"])
            g["eta"] = float("inf") if g.get("eta") is None else float(g["eta"])
            return spencer.SpencerParams(**g)
        levels = {float(lv["current_A"]): spencer.SpencerLevel(
            **{k: float(lv["params"][k]) for k in spencer.LEVEL_PARAM_NAMES})
            for lv in data["levels"]}
        return spencer.CurrentTable.from_levels(levels)
    except (KeyError, TypeError, ValueError) as exc:
        raise FitFileError(f"{path}: parameters incomplete or invalid ({exc})") from None


def load_damper(path) -> tuple[spencer.SpencerParams | spencer.CurrentTable, dict]:
    """(Spencer object, effects dict) from a fit file, for the vehicle simulator and the GUI."""
    data = read_dict(path)
    return _spencer_of(data, path), {k: dict(v) for k, v in (data.get("effects") or {}).items()}


def read_fit(path):
    """A FitResult (without the fitted data) from a fit file."""
    from fits.fitting import FitResult, LevelFit
    data = read_dict(path)
    model = _spencer_of(data, path)
    levels = [LevelFit(current_A=float(lv["current_A"]),
                       params={k: _num(v) for k, v in lv.get("params", {}).items()},
                       stderr={k: _num(v) for k, v in (lv.get("stderr") or {}).items()},
                       warnings=list(lv.get("warnings") or []),
                       rmse_N=_num(lv.get("rmse_N")), nrmse=_num(lv.get("nrmse")),
                       r2=_num(lv.get("r2")), validation=lv.get("validation") or {})
              for lv in data.get("levels") or []]
    return FitResult(mode=data["mode"], levels=levels, effects=data.get("effects") or {},
                     metrics=data.get("metrics") or {}, validation=data.get("validation") or {},
                     global_params=model if data["mode"] == "global" else None,
                     global_stderr=data.get("global_stderr") or {},
                     warnings=list(data.get("warnings") or []),
                     session_id=data.get("session_id") or "")
