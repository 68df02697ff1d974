"""The diagnosis on the simulated rig, effect hidden: it sees only the recorded channels.

CI runs one seed of one case per kind of effect on the shorter records of
`benchmarks.diagnosis` (`short=True`: 3 currents × 2 frequencies × 2.5 s at 500 Hz; current
steps every 0.75 s at 1 and 4 Hz for current_lag; a 25 s hot run at 1 A, 4 Hz for
thermal_fade), to stay inside the CI time budget.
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

from benchmarks.diagnosis import CASES, diagnose_case, effect_size, no_effect_floor, simulated_session

# no xdist group: the cases are independent and spread over both workers
pytestmark = pytest.mark.slow

SEEDS = (0,)

#: Each effect is ranked against its two closest rivals: the two candidates with the lowest ΔBIC
#: after the truth in the short sweep over the whole catalogue
#: (`python -m benchmarks.diagnosis_sweep --generators rig --short`). "none" is ranked against
#: the three that came closest to a false alarm on the clean session there.
RIVALS = {
    "fluid_inertia": ("channel_skew", "valve_asymmetry"),
    "coulomb_friction": ("series_compliance", "channel_skew"),
    "gas_spring": ("valve_asymmetry", "asymmetric_damping"),
    "asymmetric_damping": ("valve_asymmetry", "current_lag"),
    "free_play": ("channel_skew", "thermal_fade"),
    "current_lag": ("channel_skew", "gas_spring"),
    "thermal_fade": ("channel_skew", "fluid_inertia"),
    "channel_skew": ("series_compliance", "coulomb_friction"),
    "valve_asymmetry": ("asymmetric_damping", "gas_spring"),
    "series_compliance": ("channel_skew", "coulomb_friction"),
}


CLOSEST_TO_A_FALSE_ALARM = ("valve_asymmetry", "current_lag", "channel_skew")


def candidates(case: str):
    return CLOSEST_TO_A_FALSE_ALARM if case == "none" else (case, *RIVALS[case])


#: Every effect of the catalogue, one seed each (the sweep has ten); each effect's physics has
#: its unit tests (tests/test_effects.py).
CI_CASES = tuple(CASES)
#: The add (refit to the noise floor) on the cheapest: add()'s starts have their own tests
#: (tests/test_diagnosis.py); every effect's add is in the benchmark sweep.
ADDED = ("coulomb_friction", "valve_asymmetry", "series_compliance")


@pytest.mark.parametrize("case", CI_CASES)
def test_verdict_names_the_hidden_effect(case):
    add = case in ADDED
    r = diagnose_case(case, SEEDS[0], short=True, add=add, effects=candidates(case))
    assert r["verdict"] == (None if case == "none" else case), r
    if not add:
        return
    # with the named effect added, the held-out error falls to within 1.5× the floor of the
    # same seed's effect-free session (or of the true model itself, where that is higher)
    floor = max(r["floor_N"], no_effect_floor(SEEDS[0], short=True))
    assert r["after_validation_rmse_N"] < 1.5 * floor, r


#: effects that delay the force's swing through a reversal or a current step by a few ms
DELAY_LIKE = ("free_play", "current_lag", "series_compliance")


@pytest.mark.parametrize("case", [c for c in CASES if c != "none"])
def test_injected_magnitudes_are_realistic(case):
    samples, _ = simulated_session(case, 5, short=True)
    size = effect_size(case, samples)
    # RMS change ≤ 4 % of the peak-to-peak; only the delay-like effects exceed 10 %
    # pointwise, for a few ms after reversals or current steps (free play: 35 %, where no
    # force passes the open gap)
    assert 0.004 < size["rms"] <= 0.04, size
    assert size["max"] <= (0.4 if case in DELAY_LIKE else 0.10), size
