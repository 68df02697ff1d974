"""The metrics are defined once (fits/estimation/metrics.py): check them against hand computations."""
import math

import numpy as np
import pytest

from fits.estimation import metrics

pytestmark = pytest.mark.xdist_group("fitting")


def test_rmse_nrmse_r2_by_hand():
    meas = np.array([0.0, 10.0, -10.0, 5.0])
    pred = np.array([1.0, 9.0, -10.0, 7.0])
    e = pred - meas
    assert metrics.rmse(meas, pred) == pytest.approx(math.sqrt(np.mean(e ** 2)))
    assert metrics.nrmse(meas, pred) == pytest.approx(metrics.rmse(meas, pred) / 20.0)
    ss_tot = np.sum((meas - meas.mean()) ** 2)
    assert metrics.r2(meas, pred) == pytest.approx(1 - np.sum(e ** 2) / ss_tot)


def test_aic_bic_gaussian_form():
    rng = np.random.default_rng(0)
    meas = rng.normal(size=500)
    pred = meas + rng.normal(scale=0.1, size=500)
    n, k = 500, 4
    sse = np.sum((pred - meas) ** 2)
    assert metrics.aic(meas, pred, k) == pytest.approx(n * math.log(sse / n) + 2 * k)
    assert metrics.bic(meas, pred, k) == pytest.approx(n * math.log(sse / n) + k * math.log(n))
    # more parameters, same residual: worse criteria
    assert metrics.bic(meas, pred, k + 3) > metrics.bic(meas, pred, k)


def test_mask_and_nonfinite_predictions_are_penalised():
    meas = np.array([0.0, 1.0, 2.0, 3.0])
    pred = np.array([0.0, 1.0, np.nan, 3.0])
    assert metrics.rmse(meas, pred, mask=[True, True, False, True]) == 0.0
    # a NaN prediction scores as a miss of one peak-to-peak, never as a good fit
    assert metrics.rmse(meas, pred) == pytest.approx(math.sqrt(3.0 ** 2 / 4))
    s = metrics.score(meas, pred, 2)
    assert set(s) >= {"rmse_N", "nrmse", "r2", "aic", "bic", "n_samples", "n_params"}
    assert s["n_samples"] == 4 and s["n_params"] == 2


def test_length_mismatch_raises():
    with pytest.raises(ValueError):
        metrics.rmse([1.0, 2.0], [1.0])
