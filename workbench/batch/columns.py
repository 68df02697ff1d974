"""Column names of a batch result row.

A parameter at one current level is one column, named `<parameter>_<unit>@<current>A`, e.g.
`c0_N_s_m@0.5A`, `alpha_N_m@0A`, `beta_m^-n@1A`, `A_1@0.25A` (`_1`: dimensionless). Values are
SI, as everywhere inside the workbench. Per-level metrics follow the same pattern without a unit
of their own (`nrmse@0.5A`, `validation_rmse_N@0.5A`). Effect parameters carry their unit in
their own name: `effect.coulomb_friction.force_N`.
"""
from __future__ import annotations

import math
import re
from collections.abc import Iterable

from fits.spencer.parameters import LEVEL_PARAM_NAMES, LEVEL_PARAM_UNITS

#: the columns every row has (failed rows too); the rest depend on the task and the session
ID_COLUMNS = ("session_id", "damper_id", "session_path", "task", "settings_hash",
              "software_version", "status", "reason", "verdict")
TEXT_COLUMNS = ID_COLUMNS + ("settings_json", "started_utc", "finished_utc", "worker",
                             "currents_A", "fit_json", "result_json", "mode", "warnings")

_UNIT_TAGS = {"N/m": "N_m", "N·s/m": "N_s_m", "m": "m", "m^-n": "m^-n", "1": "1"}
_PARAM_RE = re.compile(r"^(?P<name>[A-Za-z][A-Za-z0-9]*)_(?P<unit>[^@]+)@(?P<current>[-+0-9.eE]+)A$")
#: levels closer than this to a nominal (protocol) current are labelled with that current
SNAP_A = 0.05
#: otherwise the measured mean current is rounded to this resolution for the label
RESOLUTION_A = 0.01


def unit_tag(parameter: str) -> str:
    return _UNIT_TAGS[LEVEL_PARAM_UNITS[parameter]]


def current_label(current_A: float) -> str:
    """`0.5`, `1`, `0` (never `-0`): the current part of a column name, without the `A`."""
    value = round(float(current_A), 6) + 0.0
    return f"{value:g}"


def param_column(parameter: str, current_A: float) -> str:
    return f"{parameter}_{unit_tag(parameter)}@{current_label(current_A)}A"


def level_column(metric: str, current_A: float) -> str:
    return f"{metric}@{current_label(current_A)}A"


def parse_param_column(column: str) -> tuple[str, str, float] | None:
    """(parameter, unit tag, current in A) of a parameter column, None for any other column."""
    m = _PARAM_RE.match(column)
    if not m or m["name"] not in LEVEL_PARAM_NAMES or m["unit"] != unit_tag(m["name"]):
        return None
    try:
        return m["name"], m["unit"], float(m["current"])
    except ValueError:
        return None


def nominal_current(measured_A: float, nominal: Iterable[float] = ()) -> float:
    """The level's label: the nearest nominal current (the protocol's or the segments') within
    `SNAP_A`, else the measured mean rounded to `RESOLUTION_A`."""
    best = None
    for c in nominal:
        if c is None or not math.isfinite(float(c)):
            continue
        if abs(float(c) - measured_A) <= SNAP_A and (best is None
                                                      or abs(c - measured_A) < abs(best - measured_A)):
            best = float(c)
    if best is None:
        best = round(measured_A / RESOLUTION_A) * RESOLUTION_A
    return round(best, 6) + 0.0
