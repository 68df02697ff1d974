"""The diagnosis on the simulated rig, effect hidden: it sees only the recorded channels.

CI runs 2 seeds per case on the shorter records of `benchmarks.diagnosis` (`short=True`:
3 currents × 2 frequencies × 2.5 s at 500 Hz; current steps every 0.75 s at 1 and 4 Hz for
current_lag; a 25 s hot run at 1 A, 4 Hz for thermal_fade), to stay inside the CI time budget.
The 10-seed sweep on the same protocols is `python -m benchmarks.diagnosis --short`, on the full
standard protocol `python -m benchmarks.diagnosis`.

Injected magnitudes (benchmarks.diagnosis.MAGNITUDES): fluid_inertia 10 kg · coulomb_friction
40 N · gas_spring 5 kN/m with a 30 mm gas column · asymmetric_damping 5 % · free_play 0.3 mm ·
current_lag 20 ms · thermal_fade 1 %/kJ · channel_skew 1 ms. RMS change of the force 0.5–3.6 %
of its peak-to-peak, maximum ≤ 6.3 % except free play (33 %) and current lag (16 %), which
delay the force's swing at reversals / current steps for a few ms (checked below).
"""
from __future__ import annotations

import pytest

from benchmarks.diagnosis import (CASES, diagnose_case, effect_size, no_effect_floor,
                                  simulated_session)

pytestmark = [pytest.mark.xdist_group("diagnosis"), pytest.mark.slow]

SEEDS = (0, 1)


@pytest.mark.parametrize("case", CASES)
def test_verdict_names_the_hidden_effect(case):
    results = [diagnose_case(case, seed, short=True, add=(seed == SEEDS[0])) for seed in SEEDS]
    for r in results:
        expected = None if case == "none" else case
        assert r["verdict"] == expected, r
    first = results[0]
    # with the named effect added, the held-out error falls to within 1.5× the floor of the
    # same seed's effect-free session, or of the true model itself where that is higher: on
    # these 500 Hz records free play's take-up falls 2 µm after a sample in every 4 Hz cycle
    # (the stroke is phase-locked to the sample clock), so LVDT noise moves its force step
    # across the sample (own floor 5.9–7.9 N against 2.2 N; the full protocol: 1.1×)
    floor = max(first["floor_N"], no_effect_floor(SEEDS[0], short=True))
    assert first["after_validation_rmse_N"] < 1.5 * floor, first


@pytest.mark.parametrize("case", [c for c in CASES if c != "none"])
def test_injected_magnitudes_are_realistic(case):
    samples, _ = simulated_session(case, 5, short=True)
    size = effect_size(case, samples)
    # RMS change ≤ 4 % of the peak-to-peak; only the delay-like effects (free play, current
    # lag) exceed 10 % pointwise, for a few ms after reversals or current steps
    assert 0.004 < size["rms"] <= 0.04, size
    assert size["max"] <= (0.35 if case in ("free_play", "current_lag") else 0.10), size
