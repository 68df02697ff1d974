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
    """A fits.estimation.fit.FitResult of the diagnosis's current model (Spencer + added effects), so
    it can be saved as a fit file (FitResult.to_json) and driven by the simulator."""
    model = diag.model
    sp = model.spencer
    last = diag.history[-1]
    data = diag.data
    cur = data.current_A[data.scored]
    _, reps = current_levels(cur)
    metrics = {"rmse_N": last.rmse_N, "bic": last.bic, "n_params": last.n_params,
               "nrmse": last.rmse_N / max(float(np.ptp(data.force_N[data.scored])), 1e-12)}
    validation = {"rmse_N": last.validation_rmse_N}
    history = "from the diagnosis: " + " → ".join(h.label for h in diag.history)
    m = data.scored
    fitted_on = data_range(displacement_m=data.displacement_m[m], velocity_m_s=data.velocity_m_s[m],
                           current_A=data.current_A[m], force_N=data.force_N[m])
    if isinstance(sp, SpencerParams):
        levels = [LevelFit(float(c), sp.at(float(c)).to_dict()) for c in reps]
        return FitResult("global", levels, effects=dict(model.effects), metrics=metrics,
                         validation=validation, global_params=sp, session_id=session_id,
                         data_range=fitted_on, warnings=[history])
    if isinstance(sp, SpencerLevel):
        table = {float(np.median(cur)): sp}
    else:
        table = {float(c): SpencerLevel(*row)
                 for c, row in zip(sp.levels, sp.rows)}
    levels = [LevelFit(c, lv.to_dict()) for c, lv in sorted(table.items())]
    return FitResult("per_level", levels, effects=dict(model.effects), metrics=metrics,
                     validation=validation, session_id=session_id, data_range=fitted_on,
                     warnings=[history], eta_1_s=float(model.eta))
