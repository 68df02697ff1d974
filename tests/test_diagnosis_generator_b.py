"""The diagnosis on generator B's recordings: another simulator's laws for the same physics
(benchmarks/generator_b, written apart from the rig and the catalogue), one file per protocol
read back through the importer, as a lab file.

One seed of each case, on the short records (3 currents × 2 frequencies × 2.5 s at 800 Hz;
current steps every 0.75 s for current_lag; a 25 s hot run for thermal_fade). Each case is
ranked against the two candidates that came closest to it in the short sweep
(`python -m benchmarks.diagnosis_sweep --generators b --short`), to stay inside the CI budget;
the sweep itself ranks the whole catalogue. Where the named effect's add is cheap, the held-out
error after adding it must come within 1.5× the clean floor (the held-out RMS of measured −
true force of the same seed's recording without the effect).
"""
from __future__ import annotations

import pytest

from benchmarks.diagnosis_sweep import b_session, is_correct

pytestmark = pytest.mark.slow

SEED = 0

#: case → (what must be named, the rivals it is ranked against, add and check the floor)
CASES = {
    "none": (None, ("current_lag", "channel_skew", "valve_asymmetry"), False),
    "fluid_inertia": ("fluid_inertia", ("channel_skew", "series_compliance"), True),
    "coulomb_friction": ("coulomb_friction", ("asymmetric_damping", "free_play"), False),
    "gas_spring": ("gas_spring", ("fluid_inertia", "valve_asymmetry"), True),
    # generator B's asymmetry is in the valves (c0 and α by direction), not in the output
    "asymmetric_damping": ("valve_asymmetry", ("asymmetric_damping", "coulomb_friction"), False),
    "thermal_fade": ("thermal_fade", ("channel_skew", "fluid_inertia"), False),
    # B's field has four poles (its driver, the coil, an eddy pair); η and three stages fit them
    "current_lag": ("current_lag", ("channel_skew", "series_compliance"), False),
    "channel_skew": ("channel_skew", ("fluid_inertia", "series_compliance"), True),
    # the LVDT conditioner's low-pass: the force seems to lead the stroke by its delay
    "phase_lead": ("channel_skew", ("fluid_inertia", "series_compliance"), True),
}


def diagnose(case: str, candidates: tuple[str, ...], add: bool):
    from fits.diagnosis.ranking import Diagnosis
    samples, meta, floors, _ = b_session(case, SEED, short=True)
    diag = Diagnosis.start(samples, metadata=meta)
    ranking = diag.rank(effects=candidates)
    if add and ranking.verdict:
        diag.add(ranking.verdict)
    clean_floor, _ = floors(diag)
    return ranking, diag, clean_floor


@pytest.mark.parametrize("case", list(CASES))
def test_generator_b_effect_is_named_and_added_to_the_floor(case):
    expected, rivals, add = CASES[case]
    ranking, diag, floor = diagnose(case, tuple(dict.fromkeys((expected,) * bool(expected)
                                                              + rivals)), add)
    assert ranking.finding == expected, [(c.effect, c.validation_gain, c.delta_bic)
                                         for c in ranking.candidates]
    assert is_correct("b", case, ranking.finding)
    if add:
        after = diag.history[-1].validation_rmse_N
        assert after < 1.5 * floor, (diag.history[0].validation_rmse_N, after, floor)


def test_generator_b_free_play_is_named_and_its_mount_and_load_cell_zero_recovered():
    # B's mount: a 0.2 mm dead band with a 5 MN/m contact; the catalogue's play passes no
    # force through the open gap and its contact gives. Seed 2's load cell reads 4.87 N low:
    # while the gap is open the force sits there, not at 0 N, and a play that must read 0 N
    # stopped at 1.57x the clean floor. add()'s last refit frees that zero. The add runs from
    # the ranking's candidate and the cold start only (test_diagnosis checks the fresh starts)
    from benchmarks.generator_b import generate
    from fits.diagnosis.ranking import Diagnosis
    seed = 2
    samples, meta, floors, _ = b_session("free_play", seed, short=True)
    diag = Diagnosis.start(samples, metadata=meta)
    ranking = diag.rank(effects=("free_play", "series_compliance"))
    assert ranking.finding == "free_play"
    diag.add("free_play", fresh=False)
    floor, _ = floors(diag)
    fitted = diag.model.effects["free_play"]
    assert fitted["gap_m"] == pytest.approx(0.0002, rel=0.15)
    assert fitted["contact_compliance_m_N"] == pytest.approx(2e-7, rel=0.3)
    load_cell_zero = float(generate("free_play", seed, short=True).clean_noise_N.mean())
    assert load_cell_zero < -4.0
    assert fitted["sensor_zero_N"] == pytest.approx(load_cell_zero, abs=1.0)
    assert diag.history[-1].validation_rmse_N < 1.35 * floor
