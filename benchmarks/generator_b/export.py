"""The rig's export file: one CSV for a whole protocol, in the units a rig writes.

    # comment lines (rig, rate, protocol)
    time_s,displacement_mm,velocity_mm_s,force_N,current_A,command_A
    0.0000,-0.00012,0.004,3.214,0.00031,0.000
    ...

Time stamps are those of the chain (rounded to 0.1 ms). `align_rows` maps the rows of a table
read back (e.g. a session imported from the file) onto the generated rows by time.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from benchmarks.generator_b.session import GeneratedSession
from sessions import schema

COLUMNS = (("time_s", schema.TIME, 1.0, "%.4f"),
           ("displacement_mm", schema.DISPLACEMENT, 1e3, "%.5f"),
           ("velocity_mm_s", schema.VELOCITY, 1e3, "%.4f"),
           ("force_N", schema.FORCE, 1.0, "%.3f"),
           ("current_A", schema.CURRENT, 1.0, "%.5f"),
           ("command_A", schema.COMMAND, 1.0, "%.4f"))


def write_csv(gen: GeneratedSession, path: str | os.PathLike) -> Path:
    """Write the recording as the rig exports it; returns the path."""
    path = Path(path)
    s = gen.samples
    data = np.column_stack([s[col].to_numpy() * factor for _, col, factor, _ in COLUMNS])
    data[:, 0] = gen.internals["time_stamp_s"]           # the rig's own, rounded stamps
    header = "\n".join([
        "# generator B test rig export",
        f"# protocol {gen.protocol.name}, {gen.protocol.sample_rate_Hz:g} Hz, "
        f"{len(gen.protocol.steps)} steps, stroke +-{gen.protocol.amplitude_m * 1e3:g} mm",
        ",".join(name for name, *_ in COLUMNS)])
    np.savetxt(path, data, fmt=[f for *_, f in COLUMNS], delimiter=",", header=header,
               comments="")
    return path


def align_rows(time_s: np.ndarray, gen: GeneratedSession, tol_fraction: float = 0.25
               ) -> np.ndarray:
    """Index into the generated rows of each time in `time_s` (the nearest recorded instant);
    ValueError when one is further than `tol_fraction` of a sample interval from it."""
    rate = gen.protocol.sample_rate_Hz
    t = np.asarray(time_s, dtype=np.float64)
    k = np.rint(t * rate).astype(np.int64)
    nominal = np.arange(len(gen.samples)) / rate
    if k.min() < 0 or k.max() >= len(nominal):
        raise ValueError("times outside the generated recording")
    off = np.abs(t - nominal[k]) * rate
    if off.max() > tol_fraction:
        raise ValueError(f"a time is {off.max():.2f} sample intervals from any generated one")
    return k
