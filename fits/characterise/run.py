"""`characterise`: every lab analysis of one session, in one pass.

    from fits.characterise import characterise
    result = characterise(open_session("runs/s1"), spec="front.toml")
    result.to_dict()

Order: steps → cycles and windows (the evaluation rule) → characteristic points → gas force
(from the low-speed steps) subtracted into `force_net_N` → curves, loops, quality, friction,
MR figures, temperature trends → the spec's pass/fail rows.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import pandas as pd

from fits.characterise import curves as cv
from fits.characterise import friction as fr
from fits.characterise import gas as gs
from fits.characterise import loops as lp
from fits.characterise import mr
from fits.characterise import quality as ql
from fits.characterise import thermal as th
from fits.characterise.data import steps_of
from fits.characterise.result import CharacterisationResult
from fits.characterise.settings import Settings
from sessions import schema


def _session_parts(session) -> tuple[pd.DataFrame, dict[str, Any], str]:
    if isinstance(session, (str, Path)):
        from sessions.store import open_session
        session = open_session(session)
    if isinstance(session, tuple):
        samples, metadata = session
        return samples, dict(metadata or {}), ""
    return session.samples, dict(session.metadata), str(session.path)


def characterise(session, spec=None, settings: Settings | Mapping[str, Any] | None = None, *,
                 gas: gs.GasCurve | None = None) -> CharacterisationResult:
    """Characterise a session (a `Session`, its folder, or a (samples, metadata) pair).

    `spec`: a spec file path or a loaded `spec.Spec` (pass/fail rows in `result.spec`).
    `gas`: a gas curve measured elsewhere (another session's), used when this session has no
    low-speed step of its own. ValueError (one line) for settings or a spec that cannot be used.
    """
    from fits.characterise import spec as sp

    # the window fraction: the caller's when given, else the protocol's, else the default
    explicit = settings is not None and (not isinstance(settings, Mapping)
                                         or "window_fraction" in settings)
    if not isinstance(settings, Settings):
        settings = Settings.from_mapping(settings)
    loaded = sp.load_spec(spec) if isinstance(spec, (str, Path)) else spec
    if loaded is not None:
        settings = loaded.apply_settings(settings)
    samples, metadata, source = _session_parts(session)
    evaluation = dict((metadata.get("protocol") or {}).get("evaluation") or {})
    fraction = settings.window_fraction if explicit or "window_fraction" not in evaluation \
        else float(evaluation["window_fraction"])
    result = CharacterisationResult(str(metadata.get("session_id", "")), source, settings,
                                    has_temperature=schema.TEMPERATURE in samples.columns)
    steps = steps_of(samples, metadata, result.notes)
    picked = [cv.pick_cycles(s, settings, evaluation, fraction) for s in steps]
    result.notes.extend(n for s in steps for n in s.notes)
    by_seg: dict[int, list[cv.Point]] = {}
    for sc in picked:
        if not len(sc.evaluated):
            result.notes.append(f"{sc.step.label}: no full cycle left to evaluate after "
                                f"{cv.warmup_for(sc.step, settings, evaluation)} warm-up "
                                f"cycle(s) ({sc.cycles.count} in the record)")
            continue
        by_seg[sc.step.segment] = cv.points_of(sc, settings)
    points = [p for ps in by_seg.values() for p in ps]
    result.gas = gas or gs.gas_curve(gs.gas_steps(picked, settings.low_speed_m_s),
                                     settings.gas_bins, settings.compression_sign)
    if result.gas is not None and settings.subtract_gas:
        for sc in picked:
            for p in by_seg.get(sc.step.segment, []):
                x_w = sc.step.displacement_m[sc.window_rows(0 if p.velocity_m_s > 0 else 1)]
                p.force_net_N = float(p.force_N - result.gas.mean_force_at(x_w).mean())
    elif settings.subtract_gas:
        result.notes.append("no gas-force test in this session: forces are as recorded "
                            "(gas force not subtracted)")
    mr.mark_approach(points, settings.level_tol_A)
    result.points = points
    result.curves = cv.curves(points, settings.level_tol_A)
    for sc in picked:
        loop = lp.loop_of(sc)
        if loop is None:
            continue
        ps = by_seg.get(sc.step.segment, [])
        f_up = next((p.force_N for p in ps if p.velocity_m_s > 0), math.nan)
        f_down = next((p.force_N for p in ps if p.velocity_m_s < 0), math.nan)
        loop.fullness = ql.fullness(loop.energy_J, 2 * loop.amplitude_m, f_up, f_down)
        result.loops.append(loop)
        result.quality.append(ql.quality_of(sc, ps, settings, loop.fullness))
    result.friction = fr.friction_of(points, settings.low_speed_m_s)
    result.dynamic_range = mr.dynamic_range(points, settings.stroke_tol, settings.level_tol_A)
    result.steps = mr.step_responses(samples, points, settings.stroke_tol, settings.step_min_A,
                                     metadata.get("segments"))
    imported = any("file" in seg for seg in metadata.get("segments") or [])
    result.hysteresis = mr.hysteresis(points, settings.stroke_tol, settings.level_tol_A,
                                      continuous=not imported)
    if result.has_temperature:
        result.thermal = th.thermal_trends(points, settings.stroke_tol, settings.level_tol_A)
    if loaded is not None:
        result.spec = loaded.evaluate(result)
    return result


def characterise_path(session_path: str, settings: dict | None = None) -> dict[str, Any]:
    """For batch runners: characterise the session folder and return one flat row of key
    figures (`CharacterisationResult.summary_row`). `settings` takes the names of
    `Settings` plus `spec` (a spec file) and `gas_session` (a folder whose gas curve is used
    when the session has none)."""
    settings = dict(settings or {})
    spec = settings.pop("spec", None)
    gas_from = settings.pop("gas_session", None)
    gas = characterise(gas_from, settings=settings).gas if gas_from else None
    return characterise(session_path, spec=spec, settings=settings, gas=gas).summary_row()


def characterise_job(session_path: str, spec_path: str | None = None,
                     settings: dict | None = None, compare: tuple[str, ...] = (),
                     context=None):
    """What the window runs off its GUI thread: (result, [(label, result) of each compared
    session]). `context` (progress, should_stop) is the job's, when given."""
    def say(fraction: float, message: str) -> None:
        if context is not None:
            context.progress(fraction, message)

    say(0.05, "reading the session")
    result = characterise(session_path, spec=spec_path, settings=settings)
    others = []
    for k, path in enumerate(compare):
        if context is not None and context.should_stop():
            break
        say(0.5 + 0.5 * k / max(len(compare), 1), f"characterising {Path(path).name}")
        others.append((Path(path).name, characterise(path, settings=settings)))
    say(1.0, "done")
    return result, others
