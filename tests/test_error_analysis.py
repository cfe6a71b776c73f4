"""Monte Carlo error maps: the paper's 0.85 deg, and agreement with the per-command prediction."""

import numpy as np
import pytest

from pipeline.settings import ErrorMapSettings
from pipeline.pointing.solve import aim_target
from pipeline.pointing.uncertainty import predict_aiming_error
from stages.error_analysis import error_maps


@pytest.fixture(scope="module")
def aim_px(model):
    return model.mscam.grid.block(2, 3).centre_px


def test_joint_error_reproduces_paper_085(model, aim_px):
    maps = error_maps(model, aim_px, 0.2, 0.0, ErrorMapSettings(step_m=0.5, samples=512))
    top = np.nanmax(maps.joint_3sigma_deg)
    assert abs(top - 0.85) <= 0.03
    # near the mast the error is smaller (the paper's Fig. 7)
    assert np.nanmin(maps.joint_3sigma_deg) < top - 0.05
    assert np.all(maps.target_3sigma_deg == 0)


def test_target_error_falls_with_range(model, aim_px):
    maps = error_maps(model, aim_px, 0.0, 0.1, ErrorMapSettings(step_m=1.0, samples=128))
    m = maps.target_3sigma_deg
    # rows = lateral, columns = forward: farther forward, smaller angle
    assert np.nanmean(m[:, -1]) < np.nanmean(m[:, 0]) / 2


@pytest.mark.parametrize("p", [[-0.3, 0.5, 3.0], [-0.3, -2.0, 6.0], [-0.3, 1.0, 10.0]])
def test_linear_prediction_matches_monte_carlo(model, aim_px, p):
    sol = aim_target(model, p, aim_px)
    block = model.mscam.grid.block(2, 3)
    pred = predict_aiming_error(sol, block, model.mscam.fx_px, model.mscam.fy_px, 0.2, np.eye(3) * 0.05**2)
    rng = np.random.default_rng(0)
    n = 4000
    from pipeline.pointing.solve import solve_batch

    P = np.asarray(p, float)
    Pb = P + rng.normal(0, 0.05, (n, 3))
    sb = solve_batch(model, Pb, aim_px)
    q = np.deg2rad(np.column_stack([sb.yaw_deg, sb.pitch_deg])) + rng.normal(0, np.deg2rad(0.2), (n, 2))
    pc = model.mscam_chain.points(np.repeat(P[None], n, 0), q)
    ray = model.mscam.unproject(np.array([aim_px]))[0]
    ang = np.arccos(np.clip(pc @ ray / np.linalg.norm(pc, axis=1), -1, 1))
    mc = np.rad2deg(3 * np.sqrt(np.mean(ang**2)))
    assert abs(pred.three_sigma_deg - mc) / mc < 0.05
    uv = model.mscam.project(pc)
    su, sv = 3 * uv.std(axis=0)
    assert abs(pred.three_sigma_px[0] - su) / su < 0.06 and abs(pred.three_sigma_px[1] - sv) / sv < 0.06


def test_flag_when_3sigma_leaves_the_block(model, aim_px):
    block = model.mscam.grid.block(2, 3)
    sol = aim_target(model, [-0.3, 0.5, 3.0], aim_px)
    ok = predict_aiming_error(sol, block, 4818, 4818, 0.2, np.eye(3) * 0.005**2)
    bad = predict_aiming_error(sol, block, 4818, 4818, 0.2, np.eye(3) * 0.2**2)
    assert ok.inside_block_3sigma and not bad.inside_block_3sigma
    assert ok.margin_px == (384.0, 256.0) or np.allclose(ok.margin_px, (384.0, 256.0), atol=1e-3)
