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

Every reader validates the file first (`check_fit_dict`): each parameter a finite number
within `LEVEL_BOUNDS` (the fitter's own ranges lie well inside), the current law non-negative
over the fitted currents, effect parameters within their catalogue bounds, no NaN or infinity
anywhere; a bad file is one sentence naming the level and the parameter.
"""
from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

from fits.spencer import parameters as spencer
from sessions.textfiles import read_json
from sessions.version import __version__

FORMAT = "damper-workbench-fit/1"

#: (lowest, highest) accepted value of each per-level parameter, SI (see LEVEL_PARAM_UNITS).
#: Physical signs from the model (fits/spencer/parameters.py): damping, stiffness k0, α, β, γ ≥ 0, A > 0,
#: 1 ≤ n ≤ 4 (the kernel's tested range). k1 may be negative: the fitter allows it (and warns).
#: x0 alone is unbounded (x0 = −f0/k1 grows as k1 → 0); the offset force k1·x0 is bounded.
LEVEL_BOUNDS: dict[str, tuple[float, float]] = {
    "alpha": (0.0, 1e10), "c0": (0.0, 1e10), "c1": (0.0, 1e10), "k0": (0.0, 1e10),
    "k1": (-1e10, 1e10), "x0": (-math.inf, math.inf), "beta": (0.0, 1e18),
    "gamma": (0.0, 1e18), "A": (0.0, 1e6), "n": (1.0, 4.0),
}
STRICTLY_POSITIVE = ("A",)
MAX_OFFSET_FORCE_N = 1e8
#: the global current law's coefficients (intercepts and slopes), |value| at most this
MAX_LAW_COEFFICIENT = 1e10
MAX_ETA_1_S = 1e9


class FitFileError(ValueError):
    """A fit file that cannot be read; the message names the file."""


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _shown(v) -> str:
    text = repr(v)
    return text if len(text) <= 30 else text[:27] + "..."


def _number(value, where: str, lo: float = -math.inf, hi: float = math.inf, *,
            unit: str = "", strict_lo: bool = False, tol: float = 0.0) -> float:
    """`value` as a float, or FitFileError naming `where` (e.g. "level 1 (0.5 A): c0")."""
    if value is None:
        raise FitFileError(f"{where} is missing (null)")
    if not _is_number(value):
        raise FitFileError(f"{where} = {_shown(value)} is not a number")
    v = float(value)
    if not math.isfinite(v):
        raise FitFileError(f"{where} = {v} is not a finite number")
    u = f" {unit}" if unit and unit != "1" else ""
    if strict_lo and v <= lo:
        raise FitFileError(f"{where} = {v:g} must be above {lo:g}{u}")
    if v < lo - tol:
        raise FitFileError(f"{where} = {v:g} must be ≥ {lo:g}{u}")
    if v > hi + tol:
        raise FitFileError(f"{where} = {v:g} must be ≤ {hi:g}{u}")
    return v


def _check_level_params(params, where: str, names=spencer.LEVEL_PARAM_NAMES) -> dict[str, float]:
    """Each of `names` in `params` within its physical bounds (LEVEL_BOUNDS), named in the
    error."""
    if not isinstance(params, dict):
        raise FitFileError(f"{where}: 'params' must be an object, not {_shown(params)}")
    out = {}
    for name in names:
        if name not in params:
            raise FitFileError(f"{where}: parameter {name} is missing")
        lo, hi = LEVEL_BOUNDS[name]
        out[name] = _number(params[name], f"{where}: {name}", lo, hi,
                            unit=spencer.LEVEL_PARAM_UNITS.get(name, ""),
                            strict_lo=name in STRICTLY_POSITIVE)
    return out


def _check_combinations(p: dict[str, float], where: str) -> None:
    if p["c0"] + p["c1"] <= 0:
        raise FitFileError(f"{where}: c0 + c1 = 0; the model needs some viscous damping")
    if p["beta"] + p["gamma"] <= 0:
        raise FitFileError(f"{where}: beta + gamma = 0; the hysteretic z has no bound")
    if abs(p["k1"] * p["x0"]) > MAX_OFFSET_FORCE_N:
        raise FitFileError(f"{where}: the offset force k1·x0 = {p['k1'] * p['x0']:g} N is "
                           f"beyond ±{MAX_OFFSET_FORCE_N:g} N")


def _level_where(k: int, lv) -> str:
    cur = lv.get("current_A") if isinstance(lv, dict) else None
    return f"level {k + 1}" + (f" ({cur:g} A)" if _is_number(cur) and math.isfinite(cur) else "")


def _first_non_finite(obj, where: str) -> str | None:
    if isinstance(obj, float) and not math.isfinite(obj):
        return where
    if isinstance(obj, dict):
        items = obj.items()
    elif isinstance(obj, list):
        items = ((f"[{k}]", v) for k, v in enumerate(obj))
    else:
        return None
    for k, v in items:
        sub = f"{where}{k}" if str(k).startswith("[") else (f"{where}.{k}" if where else str(k))
        found = _first_non_finite(v, sub)
        if found:
            return found
    return None


def check_fit_dict(data: dict, source) -> dict:
    """`data` if it is a sound fit, else FitFileError (one sentence naming level and parameter).

    Checks the structure, each level's current and parameters, the global current law over the
    fitted currents, η, the effects against the catalogue, and that no number anywhere is NaN
    or infinite (Python's json reads NaN and Infinity; JSON itself has neither)."""
    from sessions.schema import MAX_CURRENT_A
    try:
        levels = data.get("levels") or []
        if not isinstance(levels, list):
            raise FitFileError(f"'levels' must be a list, not {_shown(levels)}")
        currents = []
        for k, lv in enumerate(levels):
            where = _level_where(k, lv)
            if not isinstance(lv, dict):
                raise FitFileError(f"{where} must be an object, not {_shown(lv)}")
            currents.append(_number(lv.get("current_A"), f"{where}: current_A", -MAX_CURRENT_A,
                                    MAX_CURRENT_A, unit="A"))
            if data["mode"] == "per_level" or lv.get("params"):
                _check_combinations(_check_level_params(lv.get("params"), where), where)
            for key in ("stderr", "validation"):
                if lv.get(key) is not None and not isinstance(lv[key], dict):
                    raise FitFileError(f"{where}: '{key}' must be an object")
                for name, v in (lv.get(key) or {}).items():
                    if v is not None and not _is_number(v):
                        raise FitFileError(f"{where}: {key} {name} = {_shown(v)} is not a number")
            for key in ("rmse_N", "nrmse", "r2"):
                if lv.get(key) is not None and not _is_number(lv[key]):
                    raise FitFileError(f"{where}: {key} = {_shown(lv[key])} is not a number")
            if not isinstance(lv.get("warnings") or [], list):
                raise FitFileError(f"{where}: 'warnings' must be a list")
        if data["mode"] == "per_level" and len(set(currents)) != len(currents):
            raise FitFileError("two levels have the same current_A")
        if data["mode"] == "global":
            _check_global(data.get("global"), currents)
        eta = data.get("eta_1_s")
        if eta is not None:
            _number(eta, "eta_1_s", 0.0, MAX_ETA_1_S, unit="1/s", strict_lo=True)
        _check_effects(data.get("effects"))
        for key in ("metrics", "validation", "global_stderr"):
            if data.get(key) is not None and not isinstance(data[key], dict):
                raise FitFileError(f"'{key}' must be an object, not {_shown(data[key])}")
        n_par = (data.get("metrics") or {}).get("n_params")
        if n_par is not None and not (isinstance(n_par, int) and _is_number(n_par) and n_par >= 0):
            raise FitFileError(f"metrics n_params = {_shown(n_par)} is not a whole number ≥ 0")
        if not isinstance(data.get("warnings") or [], list):
            raise FitFileError("'warnings' must be a list")
        if data.get("session_id") is not None and not isinstance(data["session_id"], str):
            raise FitFileError(f"session_id = {_shown(data['session_id'])} is not text")
        nan = _first_non_finite(data, "")
        if nan:
            raise FitFileError(f"{nan} is not a finite number")
    except FitFileError as exc:
        raise FitFileError(f"{source}: {exc}") from None
    return data


def _check_global(g, currents) -> None:
    if not isinstance(g, dict):
        raise FitFileError(f"'global' must be an object, not {_shown(g)}")
    law = {}
    for name in ("alpha_a", "alpha_b", "c0a", "c0b", "c1a", "c1b"):
        if name not in g:
            raise FitFileError(f"global: parameter {name} is missing")
        law[name] = _number(g[name], f"global: {name}", -MAX_LAW_COEFFICIENT, MAX_LAW_COEFFICIENT)
    rest = _check_level_params({"n": 2.0, **g}, "global",          # n defaults to 2
                               ("k0", "k1", "x0", "beta", "gamma", "A", "n"))
    if g.get("eta") is not None:
        _number(g["eta"], "global: eta", 0.0, MAX_ETA_1_S, unit="1/s", strict_lo=True)
    for name in ("command_unit", "source"):
        if g.get(name) is not None and not isinstance(g[name], str):
            raise FitFileError(f"global: {name} = {_shown(g[name])} is not text")
    unknown = set(g) - set(law) - set(rest) - {"eta", "command_unit", "source"}
    if unknown:
        raise FitFileError(f"global: unknown parameter(s) {', '.join(sorted(unknown))}")
    span = (min(currents), max(currents)) if currents else (0.0, 1.0)
    for u in sorted(set(span)):
        at = {"alpha": law["alpha_a"] + law["alpha_b"] * u, "c0": law["c0a"] + law["c0b"] * u,
              "c1": law["c1a"] + law["c1b"] * u}
        for name, v in at.items():
            scale = abs(law[f"{name}_a" if name == "alpha" else f"{name}a"]) + 1.0
            if v < -1e-9 * scale:
                raise FitFileError(f"global: the current law gives {name} = {v:g} < 0 at "
                                   f"{u:g} A")
        _check_combinations({**rest, **{k: max(v, 0.0) for k, v in at.items()}},
                            f"global at {u:g} A")


def _check_effects(effects) -> None:
    if effects is None:
        return
    if not isinstance(effects, dict):
        raise FitFileError(f"'effects' must be an object, not {_shown(effects)}")
    from fits.model.effects import EFFECTS
    for name, values in effects.items():
        if name not in EFFECTS:
            raise FitFileError(f"unknown effect {name!r}; the catalogue has "
                               f"{', '.join(EFFECTS)}")
        if not isinstance(values, dict):
            raise FitFileError(f"effect {name}: parameters must be an object")
        known = {p.name: p for p in EFFECTS[name].params}
        for pname, v in values.items():
            if pname not in known:
                raise FitFileError(f"effect {name}: unknown parameter {pname}")
            ep = known[pname]
            tol = 1e-9 * max(abs(ep.lower), abs(ep.upper))   # exp(log(bound)) rounding
            _number(v, f"effect {name}: {pname}", ep.lower, ep.upper, unit=ep.unit, tol=tol)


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


#: what the fitted data spanned, per channel: [min, max] in SI
RANGE_CHANNELS = ("displacement_m", "velocity_m_s", "current_A", "force_N")


def data_range(**channels) -> dict[str, list[float]]:
    """{channel: [min, max]} of the samples a model was fitted on (finite values only), for
    the fit file: a model driven beyond it (the ride simulator) is extrapolating."""
    import numpy as np
    out = {}
    for name in RANGE_CHANNELS:
        values = np.asarray(channels.get(name, ()), dtype=float)
        values = values[np.isfinite(values)]
        if values.size:
            out[name] = [float(values.min()), float(values.max())]
    return out


def level_dict(lv) -> dict[str, Any]:
    """A `LevelFit` as the fit file and the CLI's --json hold it."""
    return {"current_A": lv.current_A, "params": lv.params, "stderr": lv.stderr,
            "rmse_N": lv.rmse_N, "nrmse": lv.nrmse, "r2": lv.r2,
            "validation": lv.validation, "warnings": lv.warnings}


def fit_to_dict(result) -> dict[str, Any]:
    """The fit file's contents (non-finite numbers, such as no field lag, become null)."""
    g = result.global_params
    return _clean({
        "format": FORMAT, "software_version": __version__,
        "session_id": result.session_id, "mode": result.mode, "units": _units(result.mode),
        "levels": [level_dict(lv) for lv in result.levels],
        "global": None if g is None else g.to_dict(),
        "global_stderr": result.global_stderr or {},
        # a per-level table's field lag (the diagnosis fits one); a global law carries its own
        "eta_1_s": result.eta_1_s if g is None else g.eta,
        "effects": result.effects, "metrics": result.metrics, "validation": result.validation,
        "warnings": result.warnings, "data_range": result.data_range,
    })


def write_fit(result, path) -> None:
    """Write atomically (temporary file, then rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(fit_to_dict(result), indent=2, allow_nan=False), encoding="utf-8")
    os.replace(tmp, path)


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
    return check_fit_dict(data, path)


def number_or_nan(v) -> float:
    return float("nan") if v is None else float(v)


def spencer_of(data: dict, path) -> spencer.SpencerParams | spencer.CurrentTable:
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
    return spencer_of(data, path), {k: dict(v) for k, v in (data.get("effects") or {}).items()}


def range_of(data: dict, path) -> dict[str, list[float]]:
    """The fit file's `data_range` (absent in files of earlier versions: empty)."""
    rng = data.get("data_range") or {}
    if not isinstance(rng, dict):
        raise FitFileError(f"{path}: 'data_range' must be an object of [min, max] pairs")
    out = {}
    for name, pair in rng.items():
        ok = (isinstance(pair, list) and len(pair) == 2 and all(_is_number(v) for v in pair)
              and pair[0] <= pair[1])
        if not ok:
            raise FitFileError(f"{path}: data_range.{name} must be [min, max], not {pair!r}")
        out[name] = [float(pair[0]), float(pair[1])]
    return out
