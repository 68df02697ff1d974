"""Real measurements (Quiroz/UTFSM): per-file fits no worse than REFERENCE §8, and the global
current-dependent fit of the five 10 mm 1 Hz files at NRMSE ≤ 3 %. One file per table row here;
the full 30-file table is `python -m benchmarks.fitting table`."""
from __future__ import annotations

import pytest

from benchmarks.fitting import COLUMNS, reference_nrmse
from fits.estimation.fit import fit
from sessions.importers import import_files

pytestmark = [pytest.mark.xdist_group("fitting"), pytest.mark.realdata]

ONE_PER_ROW = [("10mm1Hz", 0.5), ("5mm3Hz", 0.75), ("2mm5Hz", 0.0), ("25mm0x1Hz", 1.0),
               ("25mm0x25Hz", 0.25), ("25mm0x5Hz", 0.5)]
TAG = {0.0: "0", 0.25: "0x25", 0.5: "0x5", 0.75: "0x75", 1.0: "1"}


def load(quiroz_dir, tmp_path, names):
    s = import_files([quiroz_dir / f"{n}.txt" for n in names], tmp_path / "s", columns=COLUMNS,
                     current_from_name=True)
    return s.samples


@pytest.mark.parametrize("row,current", ONE_PER_ROW)
def test_per_file_fit_beats_reference(quiroz_dir, tmp_path, row, current):
    samples = load(quiroz_dir, tmp_path, [f"{row}{TAG[current]}A"])
    res = fit(samples, holdout=None, parallel=False)
    assert res.metrics["nrmse"] <= reference_nrmse(row, current)
    assert len(res.levels) == 1 and res.levels[0].current_A == pytest.approx(current)


def test_global_fit_of_the_10mm_1Hz_files(quiroz_dir, tmp_path):
    samples = load(quiroz_dir, tmp_path, [f"10mm1Hz{TAG[c]}A" for c in TAG])
    res = fit(samples, mode="global")
    assert res.metrics["nrmse"] <= 0.03
    assert res.validation["nrmse"] <= 0.04
    g = res.global_params
    assert g is not None and g.alpha_b > 0          # the yield force grows with current
    assert len(res.levels) == 5
