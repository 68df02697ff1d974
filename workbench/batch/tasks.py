"""What a worker runs on one session: `run_task(name, path, settings, expected)` -> one flat row.

A task reads its session by path (workers need the archive on a path they can see), runs the
library function with the batch's settings and returns a dict of plain values (text, numbers,
None). It never raises: a failure becomes a row with `status="failed"` and a one-line `reason`,
and the batch goes on. BLAS pools are held to one thread, since the batch runs one task per
core.

The table `TASKS` maps a task name to its `Task`: how its settings are normalised and what it
computes. `fit` and `diagnose` are built in; `characterise` runs
`fits.characterise.characterise_path(session_path, settings) -> dict` (or, failing that,
`fits.characterise.characterise(session_path, settings) -> dict`) when the library has it.
"""
from __future__ import annotations

import datetime as _dt
import importlib
import json
import math
import os
import socket
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sessions.version import __version__
from workbench.batch import columns as col
from workbench.batch.settings import canonical_json, settings_hash

REASON_MAX_CHARS = 400
#: columns a task's own output may not set (they say which session, how and when)
PROTECTED = frozenset({"session_id", "damper_id", "session_path", "task", "settings_hash",
                       "software_version", "status", "reason", "settings_json", "started_utc",
                       "finished_utc", "seconds", "worker"})


@dataclass(frozen=True)
class Task:
    name: str
    help: str
    #: the task's columns for one session path and normalised settings; may raise
    compute: Callable[[Path, dict], dict]
    #: settings as given (CLI) -> the canonical settings dict; ValueError for a bad one
    normalise: Callable[[Mapping[str, Any]], dict]
    #: None when the task can run in this installation, else one sentence why not
    unavailable: Callable[[], str | None] = field(default=lambda: None)


TASKS: dict[str, Task] = {}


def register_task(task: Task) -> Task:
    TASKS[task.name] = task
    return task


def get_task(name: str) -> Task:
    try:
        return TASKS[name]
    except KeyError:
        raise ValueError(f"unknown batch task {name!r}; choose from {', '.join(TASKS)}") from None


# ---- the row around a task --------------------------------------------------------------------

def one_line(exc: BaseException) -> str:
    """A failure as one line: the message of the errors meant for users, else `Type: message`."""
    from sessions.store import SessionError
    from workbench.errors import UserError

    text = " ".join(str(exc).split())
    if isinstance(exc, KeyError) and exc.args:
        text = " ".join(str(exc.args[0]).split())
    if not isinstance(exc, (SessionError, UserError, ValueError, KeyError)) or not text:
        text = f"{type(exc).__name__}: {text}" if text else type(exc).__name__
    return text if len(text) <= REASON_MAX_CHARS else text[:REASON_MAX_CHARS - 1] + "…"


def _utc() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


def base_row(task: str, path: str | os.PathLike, settings: Mapping[str, Any],
             expected_hash: str | None = None) -> dict:
    """The columns every row has, before the task has read anything."""
    return {"session_id": "", "damper_id": "", "session_path": str(path), "task": task,
            "settings_hash": expected_hash or settings_hash(task, settings),
            "software_version": __version__, "status": "failed", "reason": "", "verdict": "",
            "settings_json": canonical_json(dict(settings)), "started_utc": _utc(),
            "finished_utc": "", "seconds": math.nan,
            "worker": f"{socket.gethostname()}:{os.getpid()}"}


def failed_row(task: str, path, settings, reason: str, expected_hash: str | None = None) -> dict:
    row = base_row(task, path, settings, expected_hash)
    row.update(reason=reason, finished_utc=row["started_utc"])
    return row


def run_task(task: str, path: str | os.PathLike, settings: Mapping[str, Any],
             expected_hash: str | None = None, expected_version: str | None = None) -> dict:
    """One row for one session; never raises. `expected_hash` is the batch's key for these
    settings; a worker whose software version differs from `expected_version` refuses."""
    row = base_row(task, path, settings, expected_hash)
    t0 = time.perf_counter()
    try:
        if expected_version is not None and expected_version != __version__:
            raise RuntimeError(f"this worker runs damper-workbench {__version__}, the batch was "
                               f"started with {expected_version}; install the same version")
        spec = get_task(task)
        why = spec.unavailable()
        if why:
            raise RuntimeError(why)
        _identify(row, Path(path))
        with _one_blas_thread():
            out = spec.compute(Path(path), dict(settings))
        row.update({k: v for k, v in out.items() if k not in PROTECTED})
        row["status"] = "ok"
    except Exception as exc:        # noqa: BLE001 - every failure becomes the session's row
        row["status"] = "failed"
        row["reason"] = one_line(exc)
    row["seconds"] = time.perf_counter() - t0
    row["finished_utc"] = _utc()
    return row


#: the modules each task needs, loaded by `warm_up` before the first session
WARM_MODULES = {"fit": ("fits.estimation.fit", "fits.estimation.fitfile"),
                "diagnose": ("fits.diagnosis.ranking",), "characterise": ()}


def warm_up(task: str = "fit") -> str:
    """Import what `task` needs (a worker's first session then costs what the others do);
    returns the worker's name."""
    for name in WARM_MODULES.get(task, ()):
        importlib.import_module(name)
    return f"{socket.gethostname()}:{os.getpid()}"


def _identify(row: dict, path: Path) -> None:
    """Session and damper id from the metadata, before the work (so a failed row has them)."""
    from sessions.store import read_metadata

    meta = read_metadata(path)
    row["session_id"] = str(meta.get("session_id") or "")
    row["damper_id"] = str(meta.get("damper_id") or "")


def _one_blas_thread():
    from threadpoolctl import threadpool_limits
    return threadpool_limits(1)


# ---- helpers shared by the tasks ----------------------------------------------------------------

def jsonable(obj):
    """Plain JSON values (numpy converted, non-finite numbers as None, other objects as text)."""
    if isinstance(obj, Mapping):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if hasattr(obj, "tolist") and not isinstance(obj, (str, bytes)):
        return jsonable(obj.tolist())
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if obj is None or isinstance(obj, (str, int, bool)):
        return obj
    return str(obj)


def json_column(obj) -> str:
    return json.dumps(jsonable(obj), allow_nan=False, separators=(",", ":"))


def _number(value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        return math.nan
    return v


def nominal_currents(metadata: Mapping[str, Any]) -> list[float]:
    """The segments' (commanded) currents, sorted, without repeats."""
    out = {round(float(s["current_A"]), 6) for s in metadata.get("segments") or []
           if isinstance(s.get("current_A"), (int, float)) and math.isfinite(s["current_A"])}
    return sorted(out)


def level_params_columns(level_params: Mapping[float, Mapping[str, float]]) -> dict:
    """`{current: {param: value}}` -> `{"c0_N_s_m@0.5A": value, ...}` (SI)."""
    out = {}
    for current, params in sorted(level_params.items()):
        for name in col.LEVEL_PARAM_NAMES:
            if name in params:
                out[col.param_column(name, current)] = _number(params[name])
    return out


def spencer_at_currents(spencer_model, currents) -> dict[float, dict[str, float]]:
    """Level parameters of any Spencer model (per-level table, current-dependent set or one
    level) at each current."""
    from fits.spencer.parameters import SpencerLevel

    if isinstance(spencer_model, SpencerLevel):
        return {c: spencer_model.to_dict() for c in currents}
    return {c: spencer_model.at(c).to_dict() for c in currents}


def effect_columns(effects: Mapping[str, Mapping[str, float]]) -> dict:
    return {f"effect.{name}.{k}": _number(v) for name, values in effects.items()
            for k, v in (values or {}).items()}


def open_for_task(path: Path, include_transients: bool = False):
    """(samples, metadata) of a session; the samples are read and validated here."""
    from sessions.store import open_session, with_transients_scored

    s = open_session(path)
    meta = with_transients_scored(s.metadata) if include_transients else s.metadata
    return s.samples, meta


def _effect_names(value, what: str) -> list[str]:
    from fits.model.effects import EFFECTS

    names = [str(n) for n in (value or [])]
    bad = [n for n in names if n not in EFFECTS]
    if bad:
        raise ValueError(f"unknown effect(s) {', '.join(bad)} in {what}; the catalogue has "
                         f"{', '.join(EFFECTS)}")
    return names


def _flag(value) -> bool:
    if not isinstance(value, bool):
        raise ValueError(f"a true/false setting, not {value!r}")
    return value


# ---- fit ----------------------------------------------------------------------------------------

def normalise_fit(settings: Mapping[str, Any]) -> dict:
    s = dict(settings)
    mode = s.pop("mode", "per_level") or "per_level"
    if mode not in ("per_level", "global"):
        raise ValueError(f"unknown fit mode {mode!r}; use per_level or global")
    effects = sorted(set(_effect_names(s.pop("effects", ()), "--with")))
    holdout = s.pop("holdout", "last_cycles")
    if holdout not in ("last_cycles", None):
        raise ValueError(f"unknown holdout {holdout!r}; use last_cycles or none")
    from fits.estimation.data import HOLDOUT_FRACTION
    fraction = float(s.pop("holdout_fraction", HOLDOUT_FRACTION))
    if not (math.isfinite(fraction) and 0.0 <= fraction < 0.9):
        raise ValueError("--holdout-fraction must be between 0 and 0.9")
    transients = _flag(s.pop("include_transients", False))
    if s:
        raise ValueError(f"unknown fit setting(s) {', '.join(sorted(s))}")
    return {"mode": mode, "effects": effects, "holdout": holdout,
            "holdout_fraction": fraction if holdout else 0.0, "include_transients": transients}


def labelled_levels(levels, nominal) -> dict:
    """`{current label: level}`: each level under its nominal current, or under its measured
    mean (rounded) when two levels would share one label."""
    labels = [col.nominal_current(lv.current_A, nominal) for lv in levels]
    if len(set(labels)) < len(labels):
        labels = [round(float(lv.current_A), 4) + 0.0 for lv in levels]
    return dict(zip(labels, levels))


def _metrics_columns(prefix: str, m: Mapping[str, Any]) -> dict:
    return {f"{prefix}{k}": _number(m.get(k)) for k in ("rmse_N", "nrmse", "r2") if k in m}


def fit_columns(path: Path, settings: dict) -> dict:
    from fits.estimation.fit import fit
    from fits.estimation.fitfile import fit_to_dict

    samples, meta = open_for_task(path, settings["include_transients"])
    result = fit(samples, mode=settings["mode"], effects=tuple(settings["effects"]),
                 metadata=meta, holdout=settings["holdout"],
                 holdout_fraction=settings["holdout_fraction"], parallel=False,
                 session_id=str(meta.get("session_id") or ""))
    levels = labelled_levels(result.levels, nominal_currents(meta))
    nominal = nominal_currents(meta)
    out: dict[str, Any] = {"mode": result.mode, "n_samples": _number(result.metrics.get("n_samples"))}
    out.update(_metrics_columns("", result.metrics))
    out.update(_metrics_columns("validation_", result.validation))
    if result.global_params is not None:
        params = spencer_at_currents(result.global_params, sorted(levels) or nominal)
        out.update({f"global.{k}": _number(v) for k, v in result.global_params.to_dict().items()
                    if isinstance(v, (int, float))})
    else:
        params = {c: lv.params for c, lv in levels.items()}
    out.update(level_params_columns(params))
    for c, lv in sorted(levels.items()):
        out.update({col.level_column(k, c): _number(getattr(lv, k)) for k in ("rmse_N", "nrmse", "r2")})
        out.update({col.level_column(f"validation_{k}", c): _number(lv.validation.get(k))
                    for k in ("rmse_N", "nrmse") if k in lv.validation})
    out.update(effect_columns(result.effects))
    out["currents_A"] = json_column(sorted(params))
    r2s = [out.get("r2"), out.get("validation_r2")] + [lv.r2 for lv in result.levels]
    poor = any(isinstance(r, float) and math.isfinite(r) and r <= 0 for r in r2s)
    out["verdict"] = "poor fit (R² ≤ 0)" if poor else "ok"
    out["warnings"] = "; ".join(result.warnings + [w for lv in result.levels for w in lv.warnings])
    out["fit_json"] = json_column(fit_to_dict(result))
    return out


# ---- diagnose -----------------------------------------------------------------------------------

def normalise_diagnose(settings: Mapping[str, Any]) -> dict:
    s = dict(settings)
    mode = s.pop("mode", "global") or "global"
    if mode not in ("per_level", "global"):
        raise ValueError(f"unknown diagnosis mode {mode!r}; use global or per_level")
    effects = s.pop("effects", None)
    effects = sorted(set(_effect_names(effects, "--effects"))) if effects else None
    transients = _flag(s.pop("include_transients", False))
    if s:
        raise ValueError(f"unknown diagnose setting(s) {', '.join(sorted(s))}")
    return {"mode": mode, "effects": effects, "include_transients": transients}


def diagnose_columns(path: Path, settings: dict) -> dict:
    from fits.diagnosis.data import check_diagnosable
    from fits.diagnosis.ranking import Diagnosis

    samples, meta = open_for_task(path, settings["include_transients"])
    check_diagnosable(samples, meta)
    diag = Diagnosis.start(samples, metadata=meta, mode=settings["mode"])
    # one thread: a batch worker has one core (threads_per_worker=1)
    ranking = diag.rank(effects=settings["effects"], threads=1)
    result = diag.to_dict(ranking)
    currents = nominal_currents(meta)
    out: dict[str, Any] = {"mode": settings["mode"], "verdict": ranking.verdict or "none",
                           "finding": ranking.finding or "none"}
    base = result["base"]
    out["rmse_N"] = _number(base.get("rmse_N"))
    out["validation_rmse_N"] = _number(base.get("validation_rmse_N"))
    out["bic"] = _number(base.get("bic"))
    for c in result.get("candidates") or []:
        out[f"gain.{c['effect']}"] = _number(c.get("validation_gain"))
        out[f"delta_bic.{c['effect']}"] = _number(c.get("delta_bic"))
    out.update(level_params_columns(spencer_at_currents(diag.model.spencer, currents)))
    out.update(effect_columns(diag.model.effects))
    out["currents_A"] = json_column(currents)
    result["spencer_values"] = diag.model.spencer_values()
    out["result_json"] = json_column(result)
    return out


# ---- characterise (when the library has it) ----------------------------------------------------

CHARACTERISE_MODULE = "fits.characterise"
#: the batch entry points looked for, in order: (session_path, settings) -> dict of figures
CHARACTERISE_FUNCTIONS = ("characterise_path", "characterise")


def _characterise_function():
    try:
        module = importlib.import_module(CHARACTERISE_MODULE)
    except ImportError:
        return None
    for name in CHARACTERISE_FUNCTIONS:
        fn = getattr(module, name, None)
        if callable(fn):
            return fn
    return None


def characterise_unavailable() -> str | None:
    if _characterise_function() is None:
        return ("characterise is not available in this version (no "
                f"{CHARACTERISE_MODULE}.characterise(session_path, settings))")
    return None


def normalise_characterise(settings: Mapping[str, Any]) -> dict:
    """Settings as given, with file paths made absolute; a spec file's contents are hashed
    (`_spec_sha256`) so that editing the spec reruns the sessions. Keys starting with `_` are
    for the hash only and are not passed on."""
    import hashlib

    s = jsonable(dict(settings))
    for key in ("spec", "gas_session"):
        if s.get(key):
            s[key] = os.path.abspath(os.path.expanduser(str(s[key])))
    if s.get("spec"):
        try:
            s["_spec_sha256"] = hashlib.sha256(Path(s["spec"]).read_bytes()).hexdigest()
        except OSError as exc:
            raise ValueError(f"--spec {s['spec']}: cannot read it ({exc.strerror or exc})") from None
    return s


def characterise_columns(path: Path, settings: dict) -> dict:
    given = {k: v for k, v in settings.items() if not k.startswith("_")}
    result = _characterise_function()(str(path), given)
    if hasattr(result, "summary_row"):
        result = result.summary_row()
    if not isinstance(result, Mapping):
        raise TypeError(f"characterise returned {type(result).__name__}, not a dict")
    out: dict[str, Any] = {}
    for k, v in result.items():
        if v is None or isinstance(v, (str, bool, int, float)):
            out[str(k)] = v
    out["result_json"] = json_column(result)
    return out


register_task(Task("fit", "fit the Spencer model to every session", fit_columns, normalise_fit))
register_task(Task("diagnose", "rank the missing physical effects of every session",
                   diagnose_columns, normalise_diagnose))
register_task(Task("characterise", "characterise every session (fits.characterise)",
                   characterise_columns, normalise_characterise, characterise_unavailable))
