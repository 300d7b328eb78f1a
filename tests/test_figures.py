"""Fig. 5 (learning curves): the multiplier panel appears exactly when a run logged SACL's lambda."""

from __future__ import annotations

import matplotlib.image as mpimg
import numpy as np
import pandas as pd
import pytest

from evsafe.figures import plot_learning_curves


def _curve(seed: int, lam: float) -> pd.DataFrame:
    days = np.array([0.0, 1.0, 2.0])
    return pd.DataFrame({"train_days": days, "cost_aud": 100.0 - days, "vvn": 10.0 - days, "lambda": lam * days, "seed": seed})


@pytest.mark.parametrize(("lam", "width_px"), [(0.5, 1800), (np.nan, 1200)])  # 15 or 10 inches at 120 dpi
def test_lambda_panel_only_for_runs_that_logged_a_multiplier(tmp_path, lam, width_px):
    curves = {"sacl": pd.concat([_curve(0, lam), _curve(1, lam)])}
    references = {"mpc": pd.Series({"cost_aud": 90.0, "vvn": 5.0})}
    path = plot_learning_curves(curves, references, tmp_path / "fig5.png")
    assert mpimg.imread(path).shape[1] == width_px
