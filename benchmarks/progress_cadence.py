"""How often the long jobs report progress: the largest gap between two progress calls, for
the fits (per level in the worker pool, global) and the diagnosis (base, ranking, add) of the
simulated standard protocol with Coulomb friction hidden. The window's target: the bar moves
at least every 2 s of a job.

    python -m benchmarks.progress_cadence [--effect NAME|all] [--no-fits]

`--effect`: another hidden effect, at `benchmarks.diagnosis`' magnitude and on its protocol
(current steps for current_lag, a hot run for thermal_fade); the diagnosis adds that effect
whatever it names. `all`: every effect of the catalogue in turn (the diagnosis only), with a
last table of base + ranking and add against the issue's 20 s and 30 s.
"""
from __future__ import annotations

import os
import sys
import time


class Clock:
    """A progress callback that keeps the time of each call."""

    def __init__(self):
        self.times = [time.perf_counter()]

    def __call__(self, fraction, message=""):
        self.times.append(time.perf_counter())

    def report(self, name: str) -> str:
        self.times.append(time.perf_counter())
        gaps = [b - a for a, b in zip(self.times, self.times[1:])]
        return (f"| {name} | {self.times[-1] - self.times[0]:.1f} | {len(self.times) - 2} | "
                f"{max(gaps):.2f} | {'yes' if max(gaps) <= 2.0 else 'no'} |")


def main(argv=()) -> int:
    import argparse

    from benchmarks.diagnosis import MAGNITUDES, protocol_for
    from drivers.simrig import simulate_session
    from fits.diagnosis.ranking import Diagnosis
    from fits.estimation.fit import fit

    ap = argparse.ArgumentParser(prog="python -m benchmarks.progress_cadence")
    ap.add_argument("--effect", default="coulomb_friction", choices=sorted(MAGNITUDES) + ["all"])
    ap.add_argument("--no-fits", action="store_true", help="the diagnosis only")
    args = ap.parse_args(argv)
    effects = sorted(MAGNITUDES) if args.effect == "all" else [args.effect]
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores\n")
    print("| job | wall [s] | progress calls | largest gap [s] | every 2 s |\n|---|---|---|---|---|")
    totals = []
    for effect in effects:
        samples, meta = simulate_session(protocol_for(effect), seed=0,
                                         effects={effect: MAGNITUDES[effect]})
        for mode in () if args.no_fits or len(effects) > 1 else ("per_level", "global"):
            clock = Clock()
            fit(samples, metadata=meta, mode=mode, progress=clock)
            print(clock.report(f"fit, {mode}"), flush=True)
        clock = Clock()
        diag = Diagnosis.start(samples, metadata=meta, progress=clock)
        print(clock.report(f"{effect}: base"), flush=True)
        base_s = clock.times[-1] - clock.times[0]
        clock = Clock()
        ranking = diag.rank(progress=clock)
        print(clock.report(f"{effect}: ranking"), flush=True)
        rank_s = clock.times[-1] - clock.times[0]
        clock = Clock()
        diag.add(effect, progress=clock)
        print(clock.report(f"{effect}: add"), flush=True)
        totals.append((effect, base_s + rank_s, clock.times[-1] - clock.times[0],
                       ranking.verdict))
    print("\n| hidden effect | base + ranking [s] | ≤ 20 s | add [s] | ≤ 30 s | verdict |\n"
          "|---|---|---|---|---|---|")
    for effect, diagnosis_s, add_s, verdict in totals:
        print(f"| {effect} | {diagnosis_s:.1f} | {'yes' if diagnosis_s <= 20 else 'no'} | "
              f"{add_s:.1f} | {'yes' if add_s <= 30 else 'no'} | {verdict} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
