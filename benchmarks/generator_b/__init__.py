"""Generator B: a second, independent hidden-effect generator for benchmarking the diagnosis.

Written apart from the project's simulated rig (drivers/simrig.py, fits/): it imports nothing
from `drivers`, `fits` or `workbench` — only numpy, scipy, numba, pandas and `sessions.schema`
for the column names — and uses other laws for the same physics, another integrator, other
noise and other sample rates.

    from benchmarks.generator_b import generate, write_csv, CASES
    gen = generate("free_play", seed=0, short=True)
    write_csv(gen, "rig.csv")       # one file for the whole protocol, as a rig exports it

Modules: `damper` (Spencer model and its integrator), `lti` (linear filters on the fine grid),
`effects` (the effect laws and magnitudes), `protocols` (what the rig does), `chain` (sensors,
noise, sampling), `session` (one recording), `export` (the rig's CSV file).
"""
from benchmarks.generator_b.effects import CASES, injected
from benchmarks.generator_b.export import align_rows, write_csv
from benchmarks.generator_b.session import GeneratedSession, effect_size, generate

__all__ = ["CASES", "GeneratedSession", "align_rows", "effect_size", "generate", "injected",
           "write_csv"]
