"""Batches of vehicle runs over speeds, road classes, currents or control gains, on all cores.

    cases = sweep_cases(Case(road=ISO8608Road("C", 20), damper=damper_from_preset("sim-rig"),
                             control=Control("skyhook")), "speed", [10, 15, 20, 25, 30])
    rows = run_cases(cases)            # list of flat dicts, in the order of `cases`

Workers are forked after the compiled kernels are warmed up in the parent, so each process
starts without compiling; cases go out in chunks to keep the pickling overhead small.
"""
from __future__ import annotations

import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field, replace

import numpy as np

from workbench.vehicle.comfort import ride_metrics
from workbench.vehicle.control import Control, MRDamper
from workbench.vehicle.model import BODIES, VehicleParams
from workbench.vehicle.roads import HalfSineBump, ISO8608Road
from workbench.vehicle.simulator import simulate

MAX_SWEEP_CASES = 1000
SWEEP_PARAMS = ("speed", "class", "current", "gain", "sky", "ground", "alpha", "k1", "seed",
                "height")


@dataclass(frozen=True)
class Case:
    road: object
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    damper: MRDamper | None = None
    control: Control = field(default_factory=Control)
    label: str = ""
    duration_s: float | None = None


def run_case(case: Case) -> dict:
    """Simulate one case and return its metrics as a flat dict (JSON-ready)."""
    r = simulate(case.vehicle, case.road, case.damper, case.control, duration_s=case.duration_s)
    m = ride_metrics(r)
    row = {"label": case.label, "road": case.road.describe(),
           "damper": "passive" if case.damper is None else case.damper.name,
           "control": "passive" if case.damper is None else case.control.describe()}
    for b in BODIES:
        bm = m.bodies[b]
        row[f"{b}.a_w"] = bm.a_w_m_s2
        row[f"{b}.mtvv"] = bm.mtvv_m_s2
        row[f"{b}.vdv"] = bm.vdv_m_s175
        row[f"{b}.peak"] = bm.peak_m_s2
    row["travel_max_m"] = m.travel_max_m
    row["travel_min_m"] = m.travel_min_m
    row["tyre_load_ratio_rms"] = m.tyre_load_ratio_rms
    row["damper_force_peak_N"] = m.damper_force_peak_N
    return row


def _run_chunk(cases):
    return [run_case(c) for c in cases]


def _warm_up():
    # Compile (or load from cache) both kernels before forking.
    from workbench.vehicle.control import damper_from_preset
    bump = HalfSineBump()
    simulate(VehicleParams(), bump, duration_s=0.05)
    simulate(VehicleParams(), bump, damper_from_preset("sim-rig"), Control("skyhook"),
             duration_s=0.05)


def run_cases(cases, workers: int | None = None) -> list[dict]:
    """Run `cases` on `workers` processes (default: all cores); results in input order."""
    cases = list(cases)
    workers = min(workers or os.cpu_count() or 1, max(1, len(cases)))
    if workers == 1 or len(cases) < 2:
        return [run_case(c) for c in cases]
    _warm_up()
    n_chunks = min(len(cases), workers * 4)
    chunks = [cases[i::n_chunks] for i in range(n_chunks)]
    ctx = multiprocessing.get_context("fork")
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        results = list(pool.map(_run_chunk, chunks))
    out: list = [None] * len(cases)
    for i, chunk in enumerate(results):
        for j, row in enumerate(chunk):
            out[i + j * n_chunks] = row
    return out


def sweep_cases(base: Case, param: str, values) -> list[Case]:
    """Copies of `base` with one parameter set to each of `values`."""
    cases = []
    for v in values:
        c = _with(base, param, v)
        cases.append(replace(c, label=f"{param}={v}"))
    return cases


def _with(case: Case, param: str, value) -> Case:
    road, ctrl, veh = case.road, case.control, case.vehicle
    if param == "speed":
        return replace(case, road=replace(road, speed_m_s=float(value)))
    if param == "class":
        if not isinstance(road, ISO8608Road):
            raise ValueError("a road-class sweep needs an iso8608 road")
        return replace(case, road=replace(road, road_class=str(value).upper()))
    if param == "seed":
        return replace(case, road=replace(road, seed=int(value)))
    if param == "height":
        return replace(case, road=replace(road, height_m=float(value)))
    if param == "current":
        return replace(case, control=replace(ctrl, law="constant", current=float(value)))
    if param == "gain":
        key = "c_ground_Ns_m" if ctrl.law.startswith("groundhook") else "c_sky_Ns_m"
        return replace(case, control=replace(ctrl, **{key: float(value)}))
    if param == "sky":
        return replace(case, control=replace(ctrl, c_sky_Ns_m=float(value)))
    if param == "ground":
        return replace(case, control=replace(ctrl, c_ground_Ns_m=float(value)))
    if param == "alpha":
        return replace(case, control=replace(ctrl, hybrid_alpha=float(value)))
    if param == "k1":
        return replace(case, vehicle=replace(veh, k1_N_m=float(value)))
    raise ValueError(f"unknown sweep parameter {param!r}; use one of {', '.join(SWEEP_PARAMS)}")


def parse_sweep(spec: str) -> tuple[str, list]:
    """`speed=10:30:5` (start:stop:step, stop included), `class=A,B,C` or `current=0,0.5,1`."""
    key, eq, rest = spec.partition("=")
    key = key.strip().lower()
    if not eq or key not in SWEEP_PARAMS:
        raise ValueError(f"sweep {spec!r} must be PARAM=VALUES with PARAM one of "
                         f"{', '.join(SWEEP_PARAMS)}")
    rest = rest.strip()
    if key == "class":
        values = [v.strip().upper() for v in rest.split(",") if v.strip()]
        return key, values
    try:
        if ":" in rest:
            parts = [float(p) for p in rest.split(":")]
            if len(parts) != 3 or not np.all(np.isfinite(parts)) or parts[2] <= 0 \
                    or parts[1] < parts[0]:
                raise ValueError
            start, stop, step = parts
            n = int(np.floor((stop - start) / step + 1e-9)) + 1
            if n > MAX_SWEEP_CASES:
                raise ValueError
            values = [round(start + i * step, 12) for i in range(n)]
        else:
            values = [float(v) for v in rest.split(",") if v.strip()]
    except ValueError:
        raise ValueError(f"sweep values {rest!r} must be start:stop:step (finite, step > 0, "
                         f"at most {MAX_SWEEP_CASES} values) or a comma list of numbers") from None
    if not values:
        raise ValueError(f"sweep {spec!r} has no values")
    if not all(np.isfinite(values)):
        raise ValueError(f"sweep values {rest!r} must be finite numbers")
    if len(values) > MAX_SWEEP_CASES:
        raise ValueError(f"sweep {spec!r} has {len(values)} values; at most {MAX_SWEEP_CASES}")
    if key == "seed":
        values = [int(v) for v in values]
    return key, values
