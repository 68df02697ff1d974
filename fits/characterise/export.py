"""Export: force–velocity tables per current (CSV), the damper table the vehicle simulator
reads, and Adams/Car-style damper property files.

**Points CSV** (`write_points_csv`): one row per characteristic point, every column in SI
units with the unit in its name, forces signed as recorded, `force_net_N` with the gas force
subtracted (empty when none was measured).

**Damper table** (`write_damper_table`, `read_damper_table`; format 1), the file the vehicle
simulator takes as a damper (`workbench simulate --damper TABLE.csv`):

    # workbench damper table, format 1
    # velocity_m_s: positive in extension (rebound); force_N: positive in tension
    # field_time_constant_s = 0.0258        (optional: first-order field lag)
    # ... any other comment lines
    velocity_m_s,force_N@0A,force_N@0.5A,force_N@1A
    -0.52,-1169.0,-1738.0,-2298.0
    ...
    0.0,0.0,0.0,0.0
    ...

One row per velocity (strictly increasing, compression negative), one column per coil current
(strictly increasing), the force at that peak velocity. It is written in this sign convention
whatever the rig's (a rig whose compression is positive velocity has both signs turned), with
the gas force subtracted when it was measured (the vehicle's spring carries the static load),
and through zero force at zero velocity (a peak-velocity test does not resolve the force near
rest). Between measured speeds a current's column is interpolated linearly; beyond its own
measured speeds it is continued along its end segment (listed in the comments). Why this
format: a plain table of F(v) per current is what vehicle tools import (CarSim and Adams read
damper curves as velocity–force pairs; one CSV holds every current), it carries its sign
convention and units in its header, and it needs no library to read.

**Property files** (`write_property_files`): one file per current in the layout of an
Adams/Car damper property file (TeimOrbit: [MDI_HEADER], [UNITS] in mm and newton, a [CURVE]
of velocity–force pairs, the same sign convention). The layout follows the published file
format; it has not been checked against Adams itself.
"""
from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

FORMAT_LINE = "# workbench damper table, format 1"
CONVENTION = ("# velocity_m_s: positive in extension (rebound); force_N: positive in tension "
              "(the damper resists)")
_COLUMN = re.compile(r"^force_N@(?P<i>[-+0-9.eE]+)A$")
SPEED_MERGE = 0.02
MONOTONE_TOL = 0.02


class DamperTableError(ValueError):
    """A damper table that cannot be used; one line naming the file (and line)."""


@dataclass
class DamperTable:
    velocity_m_s: np.ndarray          # (n_v,), strictly increasing
    currents_A: np.ndarray            # (n_i,), strictly increasing
    force_N: np.ndarray               # (n_v, n_i)
    field_time_constant_s: float | None = None
    comments: list[str] = field(default_factory=list)

    def force_at(self, velocity_m_s, current_A: float) -> np.ndarray:
        """F(v, I): linear in v (continued along the end segments), linear in I between
        columns (held beyond the first and last)."""
        v = np.asarray(velocity_m_s, dtype=float)
        cols = [_extrap(v, self.velocity_m_s, column) for column in self.force_N.T]
        if len(cols) == 1:
            return cols[0]
        i = float(np.clip(current_A, self.currents_A[0], self.currents_A[-1]))
        j = int(np.clip(np.searchsorted(self.currents_A, i) - 1, 0, len(cols) - 2))
        w = (i - self.currents_A[j]) / (self.currents_A[j + 1] - self.currents_A[j])
        return (1 - w) * cols[j] + w * cols[j + 1]


def _extrap(x, xp, fp):
    out = np.interp(x, xp, fp)
    if len(xp) > 1:
        lo = (fp[1] - fp[0]) / (xp[1] - xp[0])
        hi = (fp[-1] - fp[-2]) / (xp[-1] - xp[-2])
        out = np.where(x < xp[0], fp[0] + lo * (x - xp[0]), out)
        out = np.where(x > xp[-1], fp[-1] + hi * (x - xp[-1]), out)
    return out


# ------------------------------------------------------------------------------ points CSV
POINT_COLUMNS = ("segment", "label", "test", "current_A", "direction", "frequency_Hz",
                 "amplitude_m", "velocity_m_s", "force_N", "force_net_N", "peak_force_N",
                 "n_cycles", "temperature_C", "approach")


def write_points_csv(result, path) -> Path:
    path = Path(path)
    with open(path, "w", newline="", encoding="utf-8") as fh:
        fh.write(f"# characteristic points of session {result.session_id} ({result.source})\n")
        fh.write(f"# compression is {result.settings.compression.replace('_', ' ')}; forces as "
                 "recorded; force_net_N has the gas force subtracted"
                 f"{'' if result.gas_subtracted else ' (none measured: empty)'}\n")
        w = csv.writer(fh)
        w.writerow(POINT_COLUMNS)
        for p in result.points:
            d = p.to_dict()
            if not result.gas_subtracted:
                d["force_net_N"] = None
            w.writerow(["" if d[c] is None else _fmt(d[c]) for c in POINT_COLUMNS])
    return path


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.6g}" if math.isfinite(v) else ""
    return str(v)


# ---------------------------------------------------------------------------- damper table
def table_of(result, *, net: bool = True) -> tuple[DamperTable, list[str]]:
    """The damper table of a characterisation (extension-positive), and notes on cells that
    had to be continued beyond a current's measured speeds."""
    curves = [c for c in result.curves if len(c.speed_m_s)]
    if not curves:
        raise DamperTableError("no characteristic points to tabulate (the session has no "
                               "characteristic step with evaluated cycles)")
    use_net = net and result.gas_subtracted
    currents = sorted({c.current_A for c in curves})
    speeds = _merged(np.concatenate([c.speed_m_s for c in curves]))
    grid = np.concatenate((-speeds[::-1], [0.0], speeds))
    force = np.zeros((len(grid), len(currents)))
    notes = []
    for j, current in enumerate(currents):
        mine = [c for c in curves if c.current_A == current]
        for c in mine:
            f = c.force_net_N if use_net else c.force_N
            # extension-positive whatever the rig's convention: rebound > 0 velocity, tension
            # > 0 force (the direction says which half; the force enters as a magnitude)
            sign_v = 1.0 if c.direction == "rebound" else -1.0
            rows = np.flatnonzero(np.sign(grid) == sign_v)
            sp = np.abs(grid[rows])
            xs = np.concatenate(([0.0], c.speed_m_s))
            fs = np.concatenate(([0.0], np.abs(f)))
            force[rows, j] = sign_v * _extrap(sp, xs, fs)
            beyond = sp[sp > c.speed_m_s[-1] * (1 + SPEED_MERGE)]
            if beyond.size:
                notes.append(f"{current:g} A {c.direction}: continued beyond its measured "
                             f"{c.speed_m_s[-1]:.3g} m/s to {beyond.max():.3g} m/s")
        for direction in {"rebound", "compression"} - {c.direction for c in mine}:
            notes.append(f"{current:g} A: no {direction} points; that half of the column "
                         "is the other half mirrored")
            rows = np.flatnonzero(grid < 0 if direction == "compression" else grid > 0)
            force[rows, j] = -force[len(grid) - 1 - rows, j]
    times = [s.response_time_s for s in result.steps if math.isfinite(s.response_time_s)
             and s.current_to_A > s.current_from_A]
    tau = float(np.median(times) / math.log(10.0)) if times else None
    comments = [f"source: session {result.session_id} ({result.source}), "
                f"{len(result.points)} characteristic points",
                "force: mean at peak velocity (mid-stroke windows), "
                + ("gas force subtracted" if use_net else "as recorded (gas force included)")]
    return DamperTable(grid, np.array(currents, dtype=float), force, tau, comments), notes


def _merged(speeds: np.ndarray) -> np.ndarray:
    out: list[list[float]] = []
    for s in np.sort(speeds):
        if out and s <= out[-1][0] * (1 + SPEED_MERGE):
            out[-1].append(s)
        else:
            out.append([s])
    return np.array([float(np.mean(g)) for g in out])


def write_damper_table(result, path, *, net: bool = True) -> Path:
    table, notes = table_of(result, net=net)
    return save_damper_table(table, path, notes)


def save_damper_table(table: DamperTable, path, notes=()) -> Path:
    path = Path(path)
    lines = [FORMAT_LINE, CONVENTION]
    if table.field_time_constant_s is not None:
        lines.append(f"# field_time_constant_s = {table.field_time_constant_s:.6g}")
    lines += [f"# {c}" for c in table.comments] + [f"# note: {n}" for n in notes]
    lines.append(",".join(["velocity_m_s"] + [f"force_N@{i:g}A" for i in table.currents_A]))
    lines += [",".join([f"{v:.6g}"] + [f"{f:.6g}" for f in row])
              for v, row in zip(table.velocity_m_s, table.force_N)]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def read_damper_table(path) -> DamperTable:
    """A damper table file; DamperTableError naming the file and line when it is not one."""
    from sessions.textfiles import read_text

    path = Path(path)
    lines = read_text(path, "damper table", DamperTableError).splitlines()
    if not lines or lines[0].strip() != FORMAT_LINE:
        raise DamperTableError(f"{path}: line 1 is not {FORMAT_LINE!r}; not a damper table "
                               "(export one with `workbench characterise SESSION --export DIR`)")
    tau, comments, k = None, [], 0
    while k < len(lines) and (lines[k].startswith("#") or not lines[k].strip()):
        body = lines[k].lstrip("#").strip()
        if body.startswith("field_time_constant_s"):
            try:
                tau = float(body.split("=", 1)[1])
            except (IndexError, ValueError):
                raise DamperTableError(f"{path}: line {k + 1}: field_time_constant_s is not "
                                       "'= number'") from None
            if not (math.isfinite(tau) and 0 <= tau <= 10.0):
                raise DamperTableError(f"{path}: line {k + 1}: field_time_constant_s = {tau:g} "
                                       "s must be between 0 and 10 s")
        elif body and k > 1:
            comments.append(body)
        k += 1
    if k >= len(lines):
        raise DamperTableError(f"{path}: no header line (velocity_m_s,force_N@<I>A,...)")
    header = [h.strip() for h in lines[k].split(",")]
    if header[0] != "velocity_m_s" or len(header) < 2:
        raise DamperTableError(f"{path}: line {k + 1}: the header must start velocity_m_s and "
                               "name at least one force_N@<current>A column")
    currents = []
    for h in header[1:]:
        m = _COLUMN.match(h)
        if not m:
            raise DamperTableError(f"{path}: line {k + 1}: column {h!r} is not "
                                   "force_N@<current>A")
        currents.append(float(m.group("i")))
    cur = np.array(currents)
    if not np.all(np.isfinite(cur)) or np.any(np.diff(cur) <= 0):
        raise DamperTableError(f"{path}: line {k + 1}: the currents must be finite and "
                               "strictly increasing")
    rows = []
    for n, line in enumerate(lines[k + 1:], start=k + 2):
        if not line.strip() or line.startswith("#"):
            continue
        cells = line.split(",")
        if len(cells) != len(header):
            raise DamperTableError(f"{path}: line {n}: {len(cells)} values, the header has "
                                   f"{len(header)}")
        try:
            vals = [float(c) for c in cells]
        except ValueError:
            raise DamperTableError(f"{path}: line {n}: not all numbers") from None
        if not all(math.isfinite(v) for v in vals):
            raise DamperTableError(f"{path}: line {n}: a value is not finite")
        rows.append(vals)
    if len(rows) < 2:
        raise DamperTableError(f"{path}: fewer than 2 velocity rows")
    data = np.array(rows)
    v, f = data[:, 0], data[:, 1:]
    if np.any(np.diff(v) <= 0):
        bad = int(np.flatnonzero(np.diff(v) <= 0)[0])
        raise DamperTableError(f"{path}: velocity_m_s must be strictly increasing (row "
                               f"{bad + 2} is not)")
    for j, i in enumerate(cur):
        span = float(np.ptp(f[:, j])) or 1.0
        if np.any(np.diff(f[:, j]) < -MONOTONE_TOL * span):
            raise DamperTableError(f"{path}: the force at {i:g} A falls as the velocity rises; "
                                   "a damper's force must rise with its velocity")
    return DamperTable(v, cur, f, tau, comments)


# -------------------------------------------------------------------------- property files
def write_property_files(result, folder, *, net: bool = True) -> list[Path]:
    """One Adams/Car-style damper property file per current: damper_<I>A.dpr (mm/s, N)."""
    table, _ = table_of(result, net=net)
    folder = Path(folder)
    out = []
    for j, i in enumerate(table.currents_A):
        name = "damper_" + f"{i:g}".replace(".", "x") + "A.dpr"     # 0.5 A: damper_0x5A.dpr
        lines = [
            "$" + "-" * 69 + "MDI_HEADER", "[MDI_HEADER]", " FILE_TYPE     =  'dpr'",
            " FILE_VERSION  =  4.0", " FILE_FORMAT   =  'ASCII'", "(COMMENTS)",
            "{comment_string}",
            f"'MR damper at {i:g} A, session {result.session_id}: velocity positive in "
            "extension, force positive in tension'",
            "$" + "-" * 74 + "UNITS", "[UNITS]", " LENGTH  =  'mm'", " ANGLE   =  'degrees'",
            " FORCE   =  'newton'", " MASS    =  'kg'", " TIME    =  'second'",
            "$" + "-" * 74 + "CURVE", "[CURVE]", "{ vel  force }"]
        lines += [f"  {v * 1e3:12.4f}  {f:12.4f}" for v, f in
                  zip(table.velocity_m_s, table.force_N[:, j])]
        p = folder / name
        p.write_text("\n".join(lines) + "\n", encoding="utf-8")
        out.append(p)
    return out
