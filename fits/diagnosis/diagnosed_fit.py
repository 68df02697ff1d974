"""The diagnosis's current model (Spencer + the effects added) as a fit result, so that it is
saved as a fit file (`FitResult.to_json`) and driven by the vehicle simulator: what
`workbench diagnose --add ... --out FIT.json` and the Diagnose tab's "Save" write."""
from __future__ import annotations

import numpy as np

from fits.diagnosis.residuals import current_levels
from fits.estimation.fit import FitResult, LevelFit
from fits.estimation.fitfile import data_range
from fits.spencer.parameters import SpencerLevel, SpencerParams


def fit_result_of(diag, session_id: str = "") -> FitResult:
    """The diagnosis's current model (Spencer + added effects) as a `FitResult`."""
    sp, data, last = diag.model.spencer, diag.data, diag.history[-1]
    m = data.scored
    cur = data.current_A[m]
    common = dict(
        effects=dict(diag.model.effects), session_id=session_id,
        metrics={"rmse_N": last.rmse_N, "bic": last.bic, "n_params": last.n_params,
                 "nrmse": last.rmse_N / max(float(np.ptp(data.force_N[m])), 1e-12)},
        validation={"rmse_N": last.validation_rmse_N},
        warnings=["from the diagnosis: " + " → ".join(h.label for h in diag.history)],
        data_range=data_range(displacement_m=data.displacement_m[m],
                              velocity_m_s=data.velocity_m_s[m], current_A=cur,
                              force_N=data.force_N[m]))
    if isinstance(sp, SpencerParams):
        levels = [LevelFit(float(c), sp.at(float(c)).to_dict()) for c in current_levels(cur)[1]]
        return FitResult("global", levels, global_params=sp, **common)
    if isinstance(sp, SpencerLevel):
        table = {float(np.median(cur)): sp}
    else:
        table = {float(c): SpencerLevel(*row) for c, row in zip(sp.levels, sp.rows)}
    levels = [LevelFit(c, lv.to_dict()) for c, lv in sorted(table.items())]
    return FitResult("per_level", levels, eta_1_s=float(diag.model.eta), **common)
