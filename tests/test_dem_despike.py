"""The DEM stage's despiking (stages/terrain/grid.py lone_spikes): a lone cell far from the robust plane of its
neighbourhood is a stray point and becomes nodata; rocks, steps and slopes, which span many cells, stay."""

from __future__ import annotations

import numpy as np

from pipeline.inputs.settings import GridSettings
from stages.terrain.grid import local_plane_residual, lone_spikes

CELL = 0.02


def _ground(n: int = 200, seed: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """A plane rising 1 cm per m north and 3 per m east, 5 mm noise, a 0.5-m dome of 0.2 m radius, a 0.4-m step."""
    rng = np.random.default_rng(seed)
    ii, jj = np.indices((n, n))
    h = 0.01 * ii * CELL + 0.03 * jj * CELL + 0.005 * rng.standard_normal((n, n))
    r = np.hypot(ii - 60, jj - 60) * CELL
    h[r < 0.2] += 0.5 * (1 - (r[r < 0.2] / 0.2) ** 2)
    h[:, 150:] += 0.4  # a step: a rock's face along a whole column
    return h.astype(np.float32), np.full((n, n), 0.01, np.float32)


def test_the_plane_residual_of_a_tilted_plane_is_its_noise():
    h, sig = _ground()
    res = local_plane_residual(h, sig, CELL, 1.0, 0.3, 3.0)
    inner = res[100:140, 60:120]  # away from the dome and the step
    assert 0.003 < np.nanstd(inner) < 0.007
    assert abs(np.nanmean(inner)) < 0.002
    assert np.isnan(res[0:3, 0:3]).sum() == 0  # a corner has more than 10 other cells in its window


def test_lone_spikes_go_and_rocks_steps_and_pairs_stay():
    h, sig = _ground()
    h[120, 100] += 1.0
    h[30, 120] -= 0.8
    h[170, 40:42] += 1.0  # two cells side by side: not lone, the rule leaves them
    h[120, 60] += 0.25  # under 0.3 m
    h[10, 10] += 0.4
    sig[10, 10] = 0.2  # within 3 sigma of its own sigma_z
    m = lone_spikes(h, sig, CELL, GridSettings())
    assert sorted(map(tuple, np.argwhere(m))) == [(30, 120), (120, 100)]
    assert not lone_spikes(h, sig, CELL, GridSettings(despike_m=0)).any()


def test_nodata_neither_counts_nor_judges():
    h, sig = _ground()
    h[:, :100] = np.nan
    h[50, 130] += 1.0
    h[50, 101] += 1.0  # at the nodata edge: fewer neighbours, still more than 10
    res = local_plane_residual(h, sig, CELL, 1.0, 0.3, 3.0)
    assert np.isnan(res[:, :100]).all()
    m = lone_spikes(h, sig, CELL, GridSettings())
    assert sorted(map(tuple, np.argwhere(m))) == [(50, 101), (50, 130)]
