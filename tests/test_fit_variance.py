"""The fit's variance factor of unit weight, computed again by hand from its own residuals (linear loss)."""

from __future__ import annotations

import numpy as np

from pipeline.rover.fitting import PixelObservation, fit, param_values, with_values
from pipeline.rover.model import RoverModel
from tests.test_fitting import DELTA, PARAMS


def test_the_variance_factor_is_the_data_residuals_sum_of_squares_over_the_data_rows(model):
    """Linear loss: vf = sum((pixel error / sigma)^2) / (2 N): N views give 2 N data rows, the 5 prior rows
    add 5 rows and take 5 parameters' worth of freedom; the prior's own residuals are not data."""
    ps = [PARAMS[i] for i in (0, 1, 3, 4, 5)]
    mt = RoverModel(with_values(model.config, ps, param_values(model.config, ps) + DELTA[[0, 1, 3, 4, 5]] * 3))
    rng = np.random.default_rng(5)
    obs = []
    for _ in range(12):
        y, p, uv = rng.uniform(-150, 150), rng.uniform(-60, 20), rng.uniform(100, 1900, 2)
        T = mt.T_rover(mt.mscam.frame, y, p)
        P = T[:3, :3] @ (mt.mscam.unproject(uv[None])[0] * rng.uniform(3, 15)) + T[:3, 3]
        obs.append(PixelObservation("mscam", y, p, tuple(P), tuple(uv + rng.normal(0, 0.15, 2)), 0.5))
    r = fit(model, ps, obs, loss="linear")
    assert not r.held
    by_hand = float(np.sum((np.asarray(r.after.pixel_px) / 0.5) ** 2) / (2 * len(obs)))
    assert 0.02 < by_hand < 0.3  # (0.15 / 0.5)^2 = 0.09 expected
    assert abs(r.variance_factor - by_hand) < 1e-6 * by_hand
    prior_rows = np.sum(((r.values - param_values(model.config, ps)) / [p.prior_sigma for p in ps]) ** 2)
    assert prior_rows > 0.2 * by_hand * 2 * len(obs)  # the prior's rows weigh enough to show if they were counted
