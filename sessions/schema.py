"""The one definition of a session's sample table, shared by every producer and consumer.

A session's samples are a flat table with these columns (SI units; names carry the unit):

    time_s          float64  strictly increasing over the whole session
    displacement_m  float64  damper stroke (LVDT)
    velocity_m_s    float64  stroke velocity (measured, or derived without phase lag)
    force_N         float64  load cell
    current_A       float64  coil current (monitor channel, or the command when no monitor)
    segment         int32    test segment (protocol step / imported file), 0, 1, 2, ...

Optional: `command_A` (the commanded current, when it differs from the monitor),
`acceleration_m_s2`, `temperature_C` (damper body or oil temperature, °C, where a sensor exists).
"""
from __future__ import annotations

import numpy as np
import pandas as pd

TIME = "time_s"
DISPLACEMENT = "displacement_m"
VELOCITY = "velocity_m_s"
FORCE = "force_N"
CURRENT = "current_A"
SEGMENT = "segment"
COMMAND = "command_A"
ACCELERATION = "acceleration_m_s2"
TEMPERATURE = "temperature_C"

REQUIRED_COLUMNS = (TIME, DISPLACEMENT, VELOCITY, FORCE, CURRENT, SEGMENT)

#: The largest coil current (or command) a session, fit file or control may name, A: MR damper
#: coils carry a few amperes; beyond this the column is in other units (mA) or garbage.
MAX_CURRENT_A = 20.0
DTYPES = {TIME: "float64", DISPLACEMENT: "float64", VELOCITY: "float64", FORCE: "float64",
          CURRENT: "float64", SEGMENT: "int32", COMMAND: "float64", ACCELERATION: "float64",
          TEMPERATURE: "float64"}


class SampleTableError(ValueError):
    """A sample table that breaks the schema; the message is one sentence for the user."""


#: rows checked at a time by `validate_samples` (bounded temporaries however long the table)
CHECK_ROWS = 1 << 20


def validate_samples(samples: pd.DataFrame) -> pd.DataFrame:
    """Check the schema and return the table with canonical dtypes.

    Columns already of their canonical dtype are not copied, and the checks run over
    `CHECK_ROWS` rows at a time, so validating a long record costs little memory beyond it."""
    missing = [c for c in REQUIRED_COLUMNS if c not in samples.columns]
    if missing:
        raise SampleTableError(f"sample table lacks column(s) {', '.join(missing)}")
    if len(samples) < 2:
        raise SampleTableError("sample table has fewer than 2 rows")
    out = samples.astype({c: t for c, t in DTYPES.items() if c in samples.columns})
    n = len(out)
    numeric = [out[c].to_numpy() for c in out.columns if c in DTYPES and c != SEGMENT]
    for a in range(0, n, CHECK_ROWS):
        bad = np.zeros(min(n - a, CHECK_ROWS), dtype=bool)
        for column in numeric:
            bad |= ~np.isfinite(column[a:a + CHECK_ROWS])
        if bad.any():
            raise SampleTableError(f"sample table has a non-finite value in row "
                                   f"{a + int(np.argmax(bad))}")
    del numeric
    t = out[TIME].to_numpy()
    for a in range(0, n - 1, CHECK_ROWS):
        bad = np.flatnonzero(np.diff(t[a:a + CHECK_ROWS + 1]) <= 0)
        if bad.size:
            raise SampleTableError(f"time is not strictly increasing at row {a + int(bad[0]) + 1}")
    return out
