"""The real Quiroz/UTFSM sessions (five files of one stroke × frequency, 0–1 A) as a user imports
them: the transients each file's import flags, and the diagnosis base's training and held-out
errors with those transients left out (default) and put back (`--include-transients`).

    python -m benchmarks.quiroz_sessions            # all six sessions (several minutes)
    python -m benchmarks.quiroz_sessions 10mm1Hz    # one
    python -m benchmarks.quiroz_sessions --diagnose # also the whole diagnosis of each (verdict,
                                                    # the best candidates and why)
    python -m benchmarks.quiroz_sessions --diagnose --per-level   # on a per-level base (the
                                                    # coil saturates: the global law misses it)

Prints a Markdown table; the target of the import issue is held-out / training ≤ 1.25.
"""
from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

from benchmarks.fitting import COLUMNS, CURRENTS, DATA, ROW_LABEL, file_of


def import_session(row: str, out: Path):
    from sessions.importers import import_files
    return import_files([file_of(row, i) for i in CURRENTS], out, columns=COLUMNS,
                        current_from_name=True)


def base_errors(session, include_transients: bool) -> tuple[float, float, float]:
    """(training RMSE, held-out RMSE, seconds) of the diagnosis base, global mode."""
    from fits.diagnosis.ranking import Diagnosis
    from sessions.store import with_transients_scored
    meta = with_transients_scored(session.metadata, include_transients)
    t0 = time.perf_counter()
    base = Diagnosis.start(session.samples, metadata=meta, mode="global").history[0]
    return base.rmse_N, base.validation_rmse_N, time.perf_counter() - t0


def diagnosis_row(session, mode: str = "global") -> str:
    """Verdict and the three best candidates (size, held-out gain, why) of a whole diagnosis."""
    from fits.diagnosis.ranking import Diagnosis, candidate_note, ranked_for_display, size_text
    t0 = time.perf_counter()
    diag = Diagnosis.start(session.samples, metadata=session.metadata, mode=mode)
    ranking = diag.rank()
    best = "; ".join(f"{c.effect} {size_text(c)} ({100 * c.validation_gain:+.1f} %, ΔBIC "
                     f"{c.delta_bic:.0f}: {candidate_note(c)})"
                     for c in ranked_for_display(ranking)[:3])
    return (f"{ranking.verdict or 'none'} | {ranking.reference.validation_rmse_N:.1f} N | {best} | "
            f"{time.perf_counter() - t0:.0f} s")


def main(argv=()) -> int:
    if not DATA.is_dir():
        print(f"real data not found at {DATA}")
        return 1
    argv = list(argv)
    if "--diagnose" in argv:
        argv.remove("--diagnose")
        mode = "global"
        if "--per-level" in argv:
            argv.remove("--per-level")
            mode = "per_level"
        print(f"base: {mode}\n")
        print("| session | verdict | reference held-out | best three candidates | wall |")
        print("|---|---|---|---|---|")
        with tempfile.TemporaryDirectory() as tmp:
            for row in argv or list(ROW_LABEL):
                s = import_session(row, Path(tmp) / row)
                print(f"| {ROW_LABEL[row]} | {diagnosis_row(s, mode)} |", flush=True)
        return 0
    rows = list(argv) or list(ROW_LABEL)
    print("| session | flagged (run-in + stop, of all samples) | base train / held-out [N], "
          "transients left out | ratio | same with transients scored | ratio |")
    print("|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for row in rows:
            s = import_session(row, Path(tmp) / row)
            from sessions.store import fit_mask
            flagged = 1.0 - fit_mask(s.samples, s.metadata).mean()
            tr, va, sec = base_errors(s, False)
            tr2, va2, sec2 = base_errors(s, True)
            print(f"| {ROW_LABEL[row]} ({len(s.samples):,} samples) | {100 * flagged:.1f} % | "
                  f"{tr:.1f} / {va:.1f} ({sec:.0f} s) | **{va / tr:.2f}** | "
                  f"{tr2:.1f} / {va2:.1f} | {va2 / tr2:.2f} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
