"""A whole-protocol lab file of any length through `workbench import` and `workbench fit`.

    python -m benchmarks.long_records                      # 10,000,000 rows (several minutes)
    python -m benchmarks.long_records --rows 1000000       # a shorter record
    python -m benchmarks.long_records --keep /tmp/long     # keep (and reuse) the file there
    python -m benchmarks long_records                      # the default size

The file is written the way a rig exports a whole protocol: headerless whitespace columns
time_s, displacement_mm, force_N, current_A (or a CSV with that header, `--format csv`) at
5 kHz; a 2 Hz ± 10 mm sine stroke that starts from rest, ramps up, ramps down and stops; the
measured coil current stepping through 0, 0.25, 0.5, 0.75 and 1 A (a first-order coil rise and
0.004 A of noise); the force of the simulated rig's damper (`fits.spencer.parameters.simulate` in its
fast simulation mode) with 3 N of noise.

Each step runs in its own subprocess and is measured there: wall time and peak RSS (the
child's own `ru_maxrss` from `os.wait4`; a fit's worker processes are forked, so this is the
largest of them, not their sum). The baseline is the plain way, measured in the same run:
`pandas.read_csv` of the same file into a DataFrame, then `DataFrame.to_parquet` (zstd). The
session's in-memory size is n_rows × columns × 8 bytes. The fit's progress (which
`workbench fit` prints to stderr) is timestamped: the table gives when "preparing" first
showed and when the progress first moved past it.

Prints a Markdown table.
"""
from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

DEFAULT_ROWS = 10_000_000
RATE_HZ = 5000.0
LEVELS_A = (0.0, 0.25, 0.5, 0.75, 1.0)
FREQUENCY_HZ = 2.0
AMPLITUDE_M = 0.010
REST_S = 1.0             # at rest before the press starts and after it stops
RAMP_S = 2.0             # amplitude ramp up at the start and down at the end
COIL_TAU_S = 0.02
NOISE_N = 3.0
WRITE_ROWS = 500_000     # rows formatted per write of the file
COLUMNS = ("time_s", "displacement_mm", "force_N", "current_A")
FORMATS = ("%.6f", "%.6f", "%.3f", "%.5f")

BASELINE = """
import sys
import pandas as pd
src, dst, kind = sys.argv[1:4]
if kind == "csv":
    df = pd.read_csv(src)
else:
    df = pd.read_csv(src, sep=r"\\s+", header=None, names={names!r})
df.to_parquet(dst, index=False, engine="pyarrow", compression="zstd")
print(len(df), "rows")
"""


# --- the file ---------------------------------------------------------------------------------

def record(rows: int, seed: int = 0) -> dict[str, np.ndarray]:
    """The whole protocol in SI: time, displacement, force, measured current."""
    from scipy.signal import lfilter

    from fits.spencer import parameters as spencer

    shortest = int(RATE_HZ * (2 * REST_S + 2 * RAMP_S + 2 * len(LEVELS_A)))
    if rows < shortest:
        raise SystemExit(f"--rows {rows:,} is too short for the protocol at {RATE_HZ:g} Hz "
                         f"(at least {shortest:,})")
    rng = np.random.default_rng(seed)
    t = np.arange(rows) / RATE_HZ
    duration = rows / RATE_HZ
    level_s = (duration - 2 * REST_S) / len(LEVELS_A)
    moving = (np.clip((t - REST_S) / RAMP_S, 0, 1)
              * np.clip((duration - REST_S - t) / RAMP_S, 0, 1))
    envelope = 0.5 - 0.5 * np.cos(np.pi * moving)          # smooth start and stop
    phase = 2 * np.pi * FREQUENCY_HZ * np.maximum(t - REST_S, 0.0)
    x = AMPLITUDE_M * envelope * np.sin(phase)
    del moving, envelope, phase
    v = np.gradient(x, t)
    step = np.clip(((t - REST_S) // level_s).astype(np.int64), 0, len(LEVELS_A) - 1)
    command = np.asarray(LEVELS_A)[step]
    del step
    alpha = np.exp(-1.0 / (COIL_TAU_S * RATE_HZ))
    current = lfilter([1 - alpha], [1, -alpha], command, zi=[alpha * command[0]])[0]
    del command
    force = spencer.simulate(t, x, v, current, spencer.sim_rig_damper(),
                             **spencer.SIMULATION_MODE).force_N
    del v
    force += rng.normal(0, NOISE_N, rows)
    x += rng.normal(0, 5e-6, rows)
    current += rng.normal(0, 0.004, rows)
    return {"time_s": t, "displacement_m": x, "force_N": force, "current_A": current}


def write_file(path: Path, rows: int, kind: str = "whitespace") -> Path:
    """The protocol as a rig exports it (see the module's docstring)."""
    rec = record(rows)
    cols = (rec["time_s"], 1e3 * rec["displacement_m"], rec["force_N"], rec["current_A"])
    del rec
    sep = "," if kind == "csv" else " "
    fmt = sep.join(FORMATS)
    tmp = path.with_name(path.name + ".part")
    with open(tmp, "w", encoding="utf-8") as fh:
        if kind == "csv":
            fh.write(",".join(COLUMNS) + "\n")
        for a in range(0, rows, WRITE_ROWS):
            block = np.column_stack([c[a:a + WRITE_ROWS] for c in cols])
            np.savetxt(fh, block, fmt=fmt)
    os.replace(tmp, path)
    return path


# --- measuring a subprocess -------------------------------------------------------------------

@dataclass
class Run:
    wall_s: float
    peak_rss_B: int
    returncode: int
    stdout: str
    stderr: str
    progress: list[tuple[float, str]] = field(default_factory=list)   # (s after start, message)


_PROGRESS = re.compile(r"\[\s*([0-9.]+) %\]\s*(.*\S)?")


def run_measured(cmd: list[str], *, cwd: Path | None = None) -> Run:
    """Run `cmd`, timestamp its stderr progress lines, and return its wall time and peak RSS."""
    start = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=cwd)
    out_chunks: list[bytes] = []
    err_chunks: list[bytes] = []
    progress: list[tuple[float, str]] = []

    def read_out():
        out_chunks.append(proc.stdout.read())

    def note(when: float, piece: bytes):
        m = _PROGRESS.match(piece.decode("utf-8", "replace").strip())
        if m and (not progress or progress[-1][1] != f"{m[1]} % {m[2] or ''}"):
            progress.append((when, f"{m[1]} % {m[2] or ''}"))

    def read_err():
        # A progress message starts with '\r' and is ended only by the next one: each is
        # timed by the arrival of its first bytes, not by the message after it.
        pending, pending_t = b"", 0.0
        while True:
            data = proc.stderr.read1(65536)
            now = time.perf_counter() - start
            if not data:
                break
            err_chunks.append(data)
            if not pending:
                pending_t = now
            first, *rest = re.split(rb"[\r\n]", data)
            pending += first
            if rest:
                note(pending_t, pending)
                for piece in rest[:-1]:
                    note(now, piece)
                pending, pending_t = rest[-1], now
        note(pending_t, pending)

    readers = [threading.Thread(target=read_out), threading.Thread(target=read_err)]
    for r in readers:
        r.start()
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - start
    proc.returncode = os.waitstatus_to_exitcode(status)
    for r in readers:
        r.join()
    return Run(wall, int(usage.ru_maxrss) * 1024, proc.returncode,
               b"".join(out_chunks).decode("utf-8", "replace"),
               b"".join(err_chunks).decode("utf-8", "replace"), progress)


def _checked(run: Run, what: str) -> Run:
    if run.returncode != 0:
        raise SystemExit(f"{what} failed ({run.returncode}):\n{run.stderr[-2000:]}")
    return run


def past_preparing(progress: list[tuple[float, str]]) -> tuple[float | None, float | None]:
    """(seconds until "preparing" first showed, seconds until the progress moved past it)."""
    shown = moved = None
    for when, msg in progress:
        if msg.endswith("preparing"):
            shown = when if shown is None else shown
        else:
            moved = when
            break
    return shown, moved


# --- the benchmark ----------------------------------------------------------------------------

def _mb(b: float) -> str:
    return f"{b / 1e6:,.0f}"


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.long_records",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--rows", type=int, default=DEFAULT_ROWS)
    ap.add_argument("--format", choices=("whitespace", "csv"), default="whitespace")
    ap.add_argument("--keep", metavar="DIR", help="write the file (and sessions) here and keep "
                    "them; a file of the same size and format already there is reused")
    ap.add_argument("--no-fit", action="store_true", help="import and baseline only")
    ap.add_argument("--no-baseline", action="store_true")
    args = ap.parse_args([] if argv is None else argv)

    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="long-records-"))
    work.mkdir(parents=True, exist_ok=True)
    try:
        return _bench(args, work)
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)


def _bench(args, work: Path) -> dict:
    import pyarrow.parquet as pq

    suffix = "csv" if args.format == "csv" else "txt"
    src = work / f"protocol-{args.rows}.{suffix}"
    t0 = time.perf_counter()
    if not src.exists():
        write_file(src, args.rows, args.format)
        print(f"wrote {src} ({src.stat().st_size / 1e6:,.0f} MB) in "
              f"{time.perf_counter() - t0:.0f} s", flush=True)
    else:
        print(f"reusing {src} ({src.stat().st_size / 1e6:,.0f} MB)", flush=True)
    py = sys.executable
    session = work / f"session-{args.rows}"
    shutil.rmtree(session, ignore_errors=True)
    imp_cmd = [py, "-m", "workbench.cli", "import", str(src), "--out", str(session)]
    if args.format == "whitespace":
        imp_cmd += ["--columns", ",".join(COLUMNS)]
    imp = _checked(run_measured(imp_cmd), "workbench import")
    print(f"import: {imp.wall_s:.1f} s, peak RSS {_mb(imp.peak_rss_B)} MB", flush=True)
    meta = pq.ParquetFile(session / "samples.parquet")
    n_rows, n_cols = meta.metadata.num_rows, meta.metadata.num_columns
    session_B = n_rows * n_cols * 8
    groups = meta.num_row_groups
    del meta

    base = None
    if not args.no_baseline:
        dst = work / "baseline.parquet"
        base = _checked(run_measured([py, "-c", BASELINE.format(names=list(COLUMNS)), str(src),
                                      str(dst), args.format]), "baseline")
        dst.unlink(missing_ok=True)
        print(f"baseline: {base.wall_s:.1f} s, peak RSS {_mb(base.peak_rss_B)} MB", flush=True)

    fit = None
    if not args.no_fit:
        fit = _checked(run_measured([py, "-m", "workbench.cli", "fit", str(session)]),
                       "workbench fit")
        print(f"fit: {fit.wall_s:.1f} s, peak RSS {_mb(fit.peak_rss_B)} MB", flush=True)

    print()
    print(f"{n_rows:,} rows at {RATE_HZ:g} Hz ({args.format}, {src.stat().st_size / 1e6:,.0f} MB"
          f" of text); session {n_cols} columns = {_mb(session_B)} MB in memory, Parquet "
          f"{(session / 'samples.parquet').stat().st_size / 1e6:,.0f} MB in {groups} row "
          "group(s)")
    print()
    print("| step | wall s | peak RSS MB | RSS / session | wall / baseline | RSS / baseline |")
    print("|---|---:|---:|---:|---:|---:|")

    def row(name: str, r: Run, against: Run | None):
        vs = (f"{r.wall_s / against.wall_s:.2f} | {r.peak_rss_B / against.peak_rss_B:.2f}"
              if against else "- | -")
        print(f"| {name} | {r.wall_s:.1f} | {_mb(r.peak_rss_B)} | "
              f"{r.peak_rss_B / session_B:.2f} | {vs} |")

    row("`workbench import`", imp, base)
    if base:
        row("baseline: `read_csv` + `to_parquet`", base, base)
    if fit:
        row("`workbench fit`", fit, None)
    out = {"rows": n_rows, "session_B": session_B, "row_groups": groups,
           "import": imp, "baseline": base, "fit": fit}
    if fit:
        shown, moved = past_preparing(fit.progress)
        print()
        print(f"fit progress: 'preparing' shown after {_s(shown)}, moved past it after "
              f"{_s(moved)}; first messages:")
        for when, msg in fit.progress[:6]:
            print(f"    {when:7.1f} s  {msg}")
        print("fit result:")
        for line in fit.stdout.strip().splitlines()[:12]:
            print(f"    {line}")
        out.update(preparing_shown_s=shown, past_preparing_s=moved)
    return out


def _s(x: float | None) -> str:
    return "never" if x is None else f"{x:.1f} s"


if __name__ == "__main__":
    main(sys.argv[1:])
