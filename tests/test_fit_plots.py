"""Comparison plots (paper Figs. 4–6): one figure per kind, residual panel beneath."""
import numpy as np
import pytest
from test_fit_sim import sine_session  # tests/ is on sys.path (rootdir conftest, no package)

from fits.report.comparison import comparison_figure, levels_of, save_comparison_plots

pytestmark = pytest.mark.xdist_group("fitting")


def test_figure_has_force_and_residual_panels(tmp_path):
    df = sine_session(currents=(0.0, 0.5), freqs=(2.0,), dur=1.0)
    pred = df["force_N"].to_numpy() + 5.0
    fig = comparison_figure(df, pred, kind="velocity", level=0.5)
    top, bottom = fig.axes
    assert top.get_ylabel() == "force [N]" and bottom.get_ylabel() == "residual [N]"
    assert bottom.get_xlabel() == "velocity [mm/s]"
    resid = bottom.lines[0].get_ydata()
    assert np.allclose(resid, 5.0)
    assert levels_of(df) == pytest.approx([0.0, 0.5])
    paths = save_comparison_plots(df, pred, tmp_path)
    assert len(paths) == 6 and all(p.stat().st_size > 1000 for p in paths)
    with pytest.raises(ValueError):
        comparison_figure(df, pred, kind="acceleration")
