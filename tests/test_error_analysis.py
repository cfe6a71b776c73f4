"""Monte Carlo error maps: the paper's 0.85 deg, and agreement with the per-command prediction."""

import numpy as np
import pytest

from pipeline.inputs.settings import ErrorMapSettings
from pipeline.pointing.solve import aim_target
from pipeline.pointing.uncertainty import predict_aiming_error
from pipeline.tools.error_analysis import error_maps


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


@pytest.fixture(scope="module")
def small_maps(model, aim_px):
    return error_maps(model, aim_px, 0.2, 0.1, ErrorMapSettings(step_m=1.0, samples=32, forward_m=(1.0, 6.0),
                                                            lateral_m=(-2.3, 1.7)))


def test_maps_carry_their_inputs_and_the_mast(model, small_maps, aim_px):
    m = small_maps
    mast = model.T_rover("mast_yaw")[:3, 3]
    assert m.mast_yz_m == pytest.approx((mast[1], mast[2])) and m.aim_px == tuple(aim_px) and m.plane_x_m == -0.3
    assert np.isnan(m.combined_3sigma_deg[2, 0])  # right under the mast: pitch beyond its limits, no command


def test_figures_and_grid_data_for_people(small_maps, tmp_path):
    import xml.etree.ElementTree as ET

    from PIL import Image

    from pipeline.tools.error_analysis.plots import _figure, map_title, read_grid_csv, write_error_maps

    files = write_error_maps(small_maps, tmp_path)
    assert len(files["png"]) == len(files["svg"]) == 3
    for p in files["png"]:
        with Image.open(p) as im:
            assert im.info["dpi"][0] == pytest.approx(200, abs=1) and im.size[0] >= 1000
    svg = ET.parse(files["svg"][2]).getroot()
    assert svg.tag.endswith("svg")
    text = "".join(t.text or "" for t in svg.iter() if t.tag.endswith("text"))
    assert "0.2° 1σ" in text and "0.1 m 1σ" in text and "rover Y, right (m)" in text and "rover Z, forward (m)" in text
    t = map_title(small_maps, "combined")
    assert "0.2° 1σ per axis" in t and "0.1 m 1σ per axis" in t
    fig = _figure(small_maps, "combined")
    ax = fig.axes[0]
    mast = [ln for ln in ax.get_lines() if ln.get_label().startswith("mast yaw axis")]
    assert len(mast) == 1 and tuple(mast[0].get_xydata()[0]) == pytest.approx(small_maps.mast_yz_m)
    assert ax.get_ylim()[0] < small_maps.mast_yz_m[1] < ax.get_ylim()[1]
    assert "(m)" in ax.get_xlabel() and "(deg)" in fig.axes[1].get_ylabel()
    # the grid values, re-readable without mastaim
    npz = np.load(files["data"][0])
    for w in ("joint", "target", "combined"):
        assert np.array_equal(npz[f"{w}_3sigma_deg"], getattr(small_maps, f"{w}_3sigma_deg"), equal_nan=True)
    assert float(npz["joint_sigma_deg"]) == 0.2 and np.array_equal(npz["forward_m"], small_maps.forward_m)
    cols = read_grid_csv(files["data"][1])
    assert len(cols["rover_y_m"]) == small_maps.combined_3sigma_deg.size
    back = cols["combined_3sigma_deg"].reshape(small_maps.combined_3sigma_deg.shape)
    assert np.allclose(back, small_maps.combined_3sigma_deg, atol=1e-6, equal_nan=True)
    assert np.array_equal(cols["rover_z_m"].reshape(back.shape)[0], small_maps.forward_m)


def test_error_map_cli_writes_png_svg_and_data(tmp_path):
    import json

    from typer.testing import CliRunner

    from pipeline.app.cli import app

    r = CliRunner().invoke(app, ["error-map", "--samples", "16", "--step-m", "1.0", "--out", str(tmp_path)])
    assert r.exit_code == 0, r.output
    s = json.loads((tmp_path / "error_map.json").read_text())
    assert all(len(s[k]) == n for k, n in (("png", 3), ("svg", 3), ("data", 2)))
    assert all(__import__("pathlib").Path(p).exists() for k in ("png", "svg", "data") for p in s[k])
