"""The terrain chain (two-pass SGBM -> triangulation -> open3d cloud -> range-adaptive grid) against the
truth of two small seeded scenes of different kinds, one navcam pair rendered at half resolution.

The rendering rover is the planning rover here, so what remains is the pipeline's own error: no
bias beyond a millimetre or two, errors near the stereo limit, no spikes, the seen cells covered.
"""

import numpy as np
import pytest

from pipeline.geometry.frames import invert_T, transform_points
from pipeline.inputs.settings import CloudSettings, GridSettings, StereoSettings
from pipeline.rover.model import RoverModel
from pipeline.stereo.points import pixel_rays, triangulate
from pipeline.stereo.rectify import rectification, rectify_pair
from pipeline.tools.simulator.dem_check import envelope_error
from pipeline.tools.simulator.placement import place_rover
from pipeline.tools.simulator.render import Lighting, render_image
from pipeline.tools.simulator.scene import Scene
from pipeline.tools.simulator.terrain import SyntheticTerrain, TerrainParams
from stages.terrain.cloud import Cloud, clean_cloud
from stages.terrain.grid import Viewpoint, grid_spec, make_grids
from stages.terrain.stereo import clean_disparity, match, sgbm

BOX = dict(north_range_m=(-3.0, 15.0), east_range_m=(-9.0, 9.0), far_extent_m=60.0)
SCENES = {
    "gentle": (TerrainParams(seed=3, n_craters=2, **BOX), -28.0),
    "dunes": (TerrainParams(seed=23, slope_deg=8.5, slope_azimuth_deg=20.0, relief_m=0.08, n_craters=1,
                            rock_density_per_m2=0.03, rock_min_m=0.2, rock_max_m=1.0, rock_power=1.8, base_albedo=0.26,
                            detail_contrast=0.24, dune_height_m=0.45, dune_wavelength_m=7.0, dune_azimuth_deg=110.0,
                            **BOX), -24.0),
}


@pytest.fixture(scope="module", params=sorted(SCENES))
def rebuilt(request):
    params, pitch = SCENES[request.param]
    model = RoverModel.load("zhurong-nominal")
    terrain = SyntheticTerrain(params.model_copy(update={"clearings": [(0.0, 0.0, 2.0)]}))
    scene = Scene(terrain)
    T_site_rover, _, _ = place_rover(terrain, 0.0, 0.0, 0.0)
    cams = {s: model.camera(f"navcam_{s}").scaled(2) for s in ("left", "right")}
    T = {s: T_site_rover @ model.T_rover(c.frame, 0.0, pitch) for s, c in cams.items()}
    light = Lighting.from_az_el(120.0, 40.0)
    imgs = {s: render_image(scene, c, T[s], light, seed=7 + k) for k, (s, c) in enumerate(cams.items())}
    st, cl, gs = StereoSettings(downscale=2), CloudSettings(), GridSettings(half_extent_m=13.0, max_range_m=12.0)
    rect = rectification(model, "navcam_left", "navcam_right", 2)
    lr, rr = rectify_pair(rect, imgs["left"], imgs["right"])
    d = match(sgbm(st, 2), lr, rr, st)
    clean_disparity(d, lr, rr, st)
    pts, v, u, sig = triangulate(rect, d, pixel_rays(rect), cl.sigma_disparity_px, cl.max_range_m,
                                 thin=(cl.voxel_m, cl.thin_samples_per_cell))
    ned = transform_points(T["left"], pts)
    cloud, _ = clean_cloud(Cloud.from_ned(ned, lr[v, u], sig), cl.voxel_m, cl.sor_neighbors, cl.sor_std_ratio,
                           tuple(z * z * cl.sigma_disparity_px / (rect.f_px * rect.baseline_m) for z in cl.sor_range_bands_m))
    head = T_site_rover @ np.r_[model.T_rover("mast_pitch")[:3, 3], 1.0]
    g = make_grids(cloud.xyz[:, 1], cloud.xyz[:, 0], cloud.xyz[:, 2], cloud.grey, cloud.sigma_z, gs,
                   T_site_rover[:2, 3], Viewpoint((head[0], head[1], -head[2]), rect.f_px))
    # truth on the same nodes, and the nodes both (true = planning) navcams see
    truth = scene.truth_dem()
    spec = grid_spec(gs, T_site_rover[:2, 3])
    i0 = int(round((spec.north0_m - terrain.north[0]) / gs.cell_m))
    j0 = int(round((spec.east0_m - terrain.east[0]) / gs.cell_m))
    dem_true = np.full(g.dem.shape, np.nan, np.float32)
    a1, b1 = min(spec.n_north, truth.shape[0] - i0), min(spec.n_east, truth.shape[1] - j0)
    dem_true[max(0, -i0):a1, max(0, -j0):b1] = truth[max(0, i0):a1 + i0, max(0, j0):b1 + j0]
    nn, ee = np.meshgrid(spec.north, spec.east, indexing="ij")
    P = np.column_stack([nn.ravel(), ee.ravel(), -np.nan_to_num(dem_true).ravel()])
    seen = np.isfinite(dem_true.ravel())
    for s, c in cams.items():
        pc = transform_points(invert_T(T[s]), P)
        front = pc[:, 2] > 0.5
        uv = np.full((len(P), 2), -1e9)
        uv[front] = c.project(pc[front])
        seen &= front & c.in_image(uv, 2.0)
        idx = np.flatnonzero(seen)
        dd = P[idx] - T[s][:3, 3]
        dist = np.linalg.norm(dd, axis=1)
        t, _, _ = scene.cast(T[s][:3, 3][None], (dd / dist[:, None]).astype(np.float32))
        seen[idx[t < dist - 0.02]] = False
    r = np.hypot(nn - T_site_rover[0, 3], ee - T_site_rover[1, 3])
    slant = np.sqrt((nn - head[0]) ** 2 + (ee - head[1]) ** 2 + (dem_true + head[2]) ** 2)
    return request.param, g, dem_true, seen.reshape(g.dem.shape), r, slant, rect


@pytest.mark.parametrize("lo,hi", [(2.0, 4.0), (4.0, 7.0), (7.0, 10.0)])
def test_dem_against_truth(rebuilt, lo, hi):
    name, g, dem_true, seen, r, slant, rect = rebuilt
    b = seen & (r >= lo) & (r < hi)
    meas = np.isfinite(g.dem) & (g.filled == 0)
    assert 0.85 < (meas & b).sum() / b.sum() <= 1.0, name
    dz = (g.dem - dem_true)[meas & b]
    sz = float(np.median(slant[b] ** 2 * 0.25 / (rect.f_px * rect.baseline_m)))
    rmse = float(np.sqrt(np.mean(dz**2)))
    assert abs(np.median(dz)) < 0.1 * sz + 0.001, (name, np.median(dz), sz)  # unbiased
    assert 0.03 < rmse / sz < 1.5, (name, rmse, sz)
    assert 0.98 < np.mean(np.abs(dz) <= 3 * g.sigma_z[meas & b]) <= 1.0
    # no spikes: no cell outside the true heights around it by > 5 stereo sigma_z and > 0.2 m
    env = envelope_error(g.dem, dem_true)
    sz_cell = slant**2 * 0.25 / (rect.f_px * rect.baseline_m)
    assert not np.any(np.isfinite(g.dem) & (r >= lo) & (r < hi) & (env > 5 * sz_cell) & (env > 0.2))
