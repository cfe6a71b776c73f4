"""The real Curiosity Navcam B pair of sol 1431 through rectification and epipolar alignment.

Run: ``python benchmarks/bench_real_stereo.py`` (reads ../shared/real/msl_navcam_pair_sol1431; 3-5 min on a busy 2-core machine).
Rectifies the pair with the config's left-B and right-B models (msl-curiosity, 256-px definitions upscaled to
the 1024-px frames), then prints per scale (full frame, 2x downsampled): the SIFT matches' vertical disparity
dy = y_left - y_right before and after stages/terrain/epipolar.py's correction (median, |dy| median and p90,
the fitted affine model), measured again on new matches of the corrected pair; and SGBM's valid fraction
(the project's stereo settings, flip pass included, before cleaning) on the pair as rectified and as corrected.
Then the pair as a station archive (pipeline.tools.labels.real_pair: no label, so the mast angles are
estimated) through the day's stereo, cloud and DEM stages (5 cm cells to 40 m), and the DEM's coverage per
range bin inside the left camera's horizontal field (+-22.5 deg about the rover's forward axis).

Spikes (the issue's acceptance): a DEM cell is a spike when it lies more than 0.3 m and more than 3 of its own
sigma_z (sigma_z.tif) from a robust plane through the cells of its 1 m neighbourhood (21 x 21 cells at 5 cm, the
cell itself left out; least squares, then again without the cells the first fit put beyond max(0.3 m, 3 sigma)),
counted per range bin in the 5-30 m band (bench_terrain.py's spike counter judges against the simulator's truth
and cannot serve a real DEM).

Against the reference mesh (``reference/NLB_524534514XYZ_mesh_nodelocal.ply``, from JPL's XYZ product of this
pair, frame and scale unknown): a similarity transform (scale included) from the DEM's points (site NED) to the
mesh, with open3d's registration API: both clouds centred and scaled to unit rms radius, the DEM's up axis
turned onto the mesh's dominant face-normal axis (either sign), 12 headings about it and 3 starting scales
(0.85, 1, 1.18: the clouds need not cover the same ground) tried, each by point-to-point ICP (rigid, then with
scale); the start with the most mutual overlap (DEM points near the mesh times mesh points near the DEM, 0.03
rms radii; a fit that shrinks the DEM into the mesh scores low) is refined by point-to-point ICP with scale
alternating with point-to-plane ICP with a Tukey kernel (5, 3, 2 % of the rms radius). Printed: the scale (mesh
units per DEM metre), the rotation (angle, axis), the inlier fraction, and every DEM cell's distance to the mesh
surface in DEM metres per range bin (median, p90, fraction within 0.1 m).  Run on the DEM of the project's
settings; one starting scale (the rms ratio) alone lands in a wrong basin on a DEM with the low-texture
mismatches (scale 1/11.1 instead of 1/9.4, medians 7-13 cm).

The terrain runs three times: with the project's settings (texture threshold 2.5 DN; matches whose left and right
windows correlate below ``min_match_ncc`` 0.5 dropped: noise matched to noise), without that correlation check
(``min_match_ncc: -1``: this JPEG pair's smooth sand and sky pass 2.5 DN on their noise, and those matches are
the spikes), and without it but with ``min_texture_dn: 5`` (above this pair's noise; a fixed DN cannot fit both
the simulated PNGs and real JPEGs).

    nice .venv/bin/python benchmarks/bench_real_stereo.py
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

import itertools  # noqa: E402
import tempfile  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from pipeline.inputs.settings import StereoSettings  # noqa: E402
from pipeline.rover.model import RoverModel  # noqa: E402
from pipeline.stereo.rectify import rectify_pair, stereo_rectify  # noqa: E402
from stages.terrain import epipolar as ep  # noqa: E402
from stages.terrain.stereo import match, sgbm  # noqa: E402

PAIR = REPO.parent / "shared" / "real" / "msl_navcam_pair_sol1431"
LEFT, RIGHT = "NLB_524534514EDR_F0562034NCAM00280M_.jpeg", "NRB_524534514EDR_F0562034NCAM00280M_.jpeg"
REFERENCE = PAIR / "reference" / "NLB_524534514XYZ_mesh_nodelocal.ply"


def main() -> int:
    if not (PAIR / LEFT).is_file():
        print(f"missing: {PAIR / LEFT} (the real data is read from ../shared/real beside the project)", file=sys.stderr)
        return 2
    m = RoverModel.load("msl-curiosity")
    cl, cr = m.camera("navcam_left_b").upscaled(4), m.camera("navcam_right_b").upscaled(4)
    T = m.T(cr.frame, cl.frame)
    L = cv2.imread(str(PAIR / LEFT), cv2.IMREAD_GRAYSCALE)
    R = cv2.imread(str(PAIR / RIGHT), cv2.IMREAD_GRAYSCALE)
    print(f"sol 1431 Navcam B pair {L.shape[1]}x{L.shape[0]}; models: msl-curiosity navcam_left_b (reference "
          f"temperature) and navcam_right_b, upscaled(4); baseline {np.linalg.norm(T[:3, 3]):.4f} m")
    for scale in (1, 2):
        t0 = time.perf_counter()
        rect = stereo_rectify(cl, cr, T, scale, check=False)
        lr, rr = rectify_pair(rect, L, R)
        fixed, al = ep.align_pair(rect, lr, rr, R)
        again, _, _ = ep.measure(lr, fixed)
        a, b, c = al.model_px
        print(f"\nscale 1/{scale} ({rect.size[0]} px, rectified px), {time.perf_counter() - t0:.1f} s")
        print(f"  before: {al.n_matches} matches, dy median {al.median_dy_px:+.3f}, |dy| median "
              f"{al.median_abs_dy_px:.3f}, p90 {al.p90_abs_dy_px:.3f}; model dy = {a:+.3f} {b:+.2e} x {c:+.2e} y "
              f"(rms {al.model_rms_px:.3f}) -> {'corrected' if al.corrected else 'not corrected'} "
              f"(threshold {ep.THRESHOLD_PX} px)")
        print(f"  after:  |dy| median {al.median_abs_dy_after_px:.3f}, p90 {al.p90_abs_dy_after_px:.3f} "
              f"(new matches of the corrected pair: {again.n_matches}, dy median {again.median_dy_px:+.3f}, "
              f"residual model rms {again.model_rms_px:.3f})")
        s = StereoSettings()
        mt = sgbm(s, scale)
        for name, right in (("as rectified", rr), ("corrected", fixed)):
            d = match(mt, lr, right, s)
            inside = lr > 0
            print(f"  SGBM ({name}): valid on {np.isfinite(d)[inside].mean():.1%} of the rectified left image")
    dem_coverage()
    return 0


SETTINGS = """terrain:
  stereo: {min_disparity_px: 0, num_disparities_px: 64}
  cloud: {max_range_m: 40.0}
  grid: {half_extent_m: 40.0, max_range_m: 40.0, cell_m: 0.05}
"""
BINS_M = ((5, 10), (10, 12), (12, 15), (15, 20), (20, 25), (25, 30), (30, 40))
#: the project's stereo settings (texture threshold 2.5 DN, matches whose windows correlate below 0.5 dropped), and
#: the same without the correlation check (2.5 DN passes the sky's and the smooth sand's JPEG noise: SGBM matched it
#: noise to noise, 308 spike cells at 20-30 m) and with a texture threshold above this pair's noise instead
VARIANTS = (("the default settings (texture threshold 2.5 DN, min_match_ncc 0.5)", SETTINGS),
            ("min_match_ncc -1 (no correlation check)", SETTINGS.replace("stereo: {", "stereo: {min_match_ncc: -1.0, ")),
            ("min_match_ncc -1, min_texture_dn 5", SETTINGS.replace("stereo: {", "stereo: {min_match_ncc: -1.0, "
                                                                     "min_texture_dn: 5.0, ")))


def dem_coverage() -> None:
    from pipeline.tools.labels.real_pair import import_real_pair

    with tempfile.TemporaryDirectory(prefix="real_pair-") as tmp:
        tmp = Path(tmp)
        t0 = time.perf_counter()
        r = import_real_pair(PAIR / LEFT, PAIR / RIGHT, tmp / "station", sol=1431, station_id="sol1431")
        e = r.estimated
        print(f"\nstation archive (no label): azimuth {e.azimuth_deg:.2f}, elevation {e.elevation_deg:.2f}, rover roll "
              f"{e.rover_roll_deg:.2f} deg estimated (ground plane: {e.plane_inlier_fraction:.0%} of {e.n_points} "
              f"points, rms {e.plane_rms_m:.3f} m), {time.perf_counter() - t0:.1f} s")
        dems = []
        for k, (name, text) in enumerate(VARIANTS):
            print(f"\nterrain with {name}:")
            dems.append(terrain(tmp, f"v{k}", text))
        # the reference fit on the DEM of the project's settings
        reference_fit(*dems[0])


def terrain(tmp: Path, name: str, text: str) -> tuple[np.ndarray, np.ndarray]:
    """The station's stereo, cloud and dem with ``text`` as settings: coverage per range bin, spikes; returns the
    DEM's valid cells as site NED points and their horizontal range."""
    from pipeline.app.day import make_request, run_stages
    from pipeline.formats.geotiff import read_geotiff

    settings, ws = tmp / f"settings_{name.split()[0]}.yaml", tmp / f"ws_{name.split()[0]}"
    settings.write_text(text)
    t0 = time.perf_counter()
    _, log = run_stages(make_request(tmp / "station", until="dem", settings_file=settings), ws)
    figs = {s["stage"]: s["figures"] for s in log["stages"]}
    al = figs["stereo"]["epipolar_alignment"][0]
    print(f"stereo, cloud, dem in {time.perf_counter() - t0:.1f} s; stereo valid {figs['stereo']['valid_fraction'][0]:.1%}"
          f" (epipolar |dy| {al['median_abs_dy_px']:.2f} -> {al['median_abs_dy_after_px']:.2f} px, corrected "
          f"{al['corrected']}); DEM {figs['dem']['valid_cells']} valid cells, "
          f"{figs['dem']['lone_spikes_removed']} lone spike cells made nodata by the dem stage")
    dem, g, _ = read_geotiff(ws / "stages" / "dem" / "dem.tif")
    sig, _, _ = read_geotiff(ws / "stages" / "dem" / "sigma_z.tif")
    d = dem[0] if dem.ndim == 3 else dem
    sz = sig[0] if sig.ndim == 3 else sig
    N, E = np.meshgrid(g.north, g.east, indexing="ij")
    rng, bearing = np.hypot(N, E), np.degrees(np.arctan2(E, N))
    valid = np.isfinite(d)
    print("  range bin      coverage  median height (m, up, site frame: the rover origin at 0)")
    for a, b in BINS_M:
        ring = (rng >= a) & (rng < b) & (np.abs(bearing) < 22.5)
        h = d[ring & valid]
        print(f"  {a:4.0f}-{b:<4.0f} m   {(valid & ring).sum() / ring.sum():7.1%}   "
              f"{np.median(h) if h.size else float('nan'):+.2f}")
    spikes(d, sz, g.cell_m, N, E, rng)
    return np.column_stack([N[valid], E[valid], -d[valid]]), rng[valid]


SPIKE_M, SPIKE_K, WINDOW_M = 0.3, 3.0, 1.0
SPIKE_BINS_M = ((5, 10), (10, 15), (15, 20), (20, 25), (25, 30))


def local_plane_residual(h: np.ndarray, sigma: np.ndarray, cell_m: float, N: np.ndarray, E: np.ndarray,
                         window_m: float = WINDOW_M) -> tuple[np.ndarray, np.ndarray]:
    """Each cell's height minus a robust plane through the other valid cells of its ``window_m`` square
    (``stages.terrain.grid.local_plane_residual``, the DEM stage's despiking test), and whether it was judged."""
    from stages.terrain.grid import local_plane_residual as residual

    res = residual(h.astype(np.float64), sigma.astype(np.float64), cell_m, window_m, SPIKE_M, SPIKE_K)
    return res, np.isfinite(res)


def spikes(h, sigma, cell_m, N, E, rng) -> None:
    res, _ = local_plane_residual(h, sigma, cell_m, N, E)
    judged = np.isfinite(res)
    spike = judged & (np.abs(res) > SPIKE_M) & (np.abs(res) > SPIKE_K * sigma)
    print(f"\nspikes: cells more than {SPIKE_M} m and {SPIKE_K:g} sigma_z from a robust plane through their "
          f"{WINDOW_M:g} m neighbourhood (>= 10 other cells)")
    print("  range bin   cells  judged   spikes   |res| p99 (m)   max |res|/sigma_z")
    for a, b in SPIKE_BINS_M:
        ring = (rng >= a) & (rng < b) & np.isfinite(h)
        j = ring & judged
        r = np.abs(res[j])
        print(f"  {a:4.0f}-{b:<4.0f} m {ring.sum():7d} {j.sum():7d} {int((spike & ring).sum()):8d}   "
              f"{np.percentile(r, 99) if r.size else float('nan'):13.3f}   "
              f"{np.max(r / sigma[j]) if r.size else float('nan'):9.1f}")
    band = (rng >= 5) & (rng < 30)
    above = int((spike & band & (res > 0)).sum())
    print(f"  5-30 m band: {int((spike & band).sum())} spike cells of {int((judged & band).sum())} judged "
          f"({above} above their plane, {int((spike & band).sum()) - above} below; "
          f"{int((band & np.isfinite(h) & ~judged).sum())} cells with too few neighbours to judge)")


REF_BINS_M = ((5, 10), (10, 15), (15, 20), (20, 25), (25, 30), (30, 40))
#: starting scales about the rms-radius ratio (the two clouds need not cover the same ground)
START_SCALES = (0.85, 1.0, 1.18)


def _rot_onto(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The rotation taking unit vector ``a`` onto unit vector ``b`` (Rodrigues)."""
    v, c = np.cross(a, b), float(a @ b)
    if np.linalg.norm(v) < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + K + K @ K / (1 + c)


def reference_fit(P_ned: np.ndarray, rng: np.ndarray) -> None:
    """A similarity transform from the DEM's points (site NED, m) onto the reference mesh (open3d registration)."""
    import open3d as o3d
    from scipy.spatial import cKDTree
    from scipy.spatial.transform import Rotation

    reg = o3d.pipelines.registration
    t0 = time.perf_counter()
    mesh = o3d.io.read_triangle_mesh(str(REFERENCE))
    V, F = np.asarray(mesh.vertices), np.asarray(mesh.triangles)
    cr = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    unit = cr / np.maximum(np.linalg.norm(cr, axis=1, keepdims=True), 1e-300)
    up_mesh = np.linalg.eigh(unit.T @ cr)[1][:, -1]  # dominant face-normal axis (area weighted), sign unknown
    o3d.utility.random.seed(0)
    surf = mesh.sample_points_uniformly(100000, use_triangle_normal=True)
    T = np.asarray(surf.points)
    mu_p, mu_t = P_ned.mean(0), T.mean(0)
    s_p, s_t = (float(np.sqrt(((X - m) ** 2).sum(1).mean())) for X, m in ((P_ned, mu_p), (T, mu_t)))
    src = o3d.geometry.PointCloud(o3d.utility.Vector3dVector((P_ned - mu_p) / s_p)).voxel_down_sample(0.04)
    tgt = o3d.geometry.PointCloud(o3d.utility.Vector3dVector((T - mu_t) / s_t))
    tgt.normals = surf.normals
    tgt = tgt.voxel_down_sample(0.02)
    S, Tt = np.asarray(src.points), np.asarray(tgt.points)
    tree = cKDTree(Tt)

    def overlap(M, tau=0.03):
        X = S @ M[:3, :3].T + M[:3, 3]
        return float((tree.query(X)[0] < tau).mean()) * float((cKDTree(X).query(Tt)[0] < tau).mean())

    crit = reg.ICPConvergenceCriteria(max_iteration=30)
    starts = []
    for sign in (1.0, -1.0):
        R0 = _rot_onto(np.array([0.0, 0.0, -1.0]), sign * up_mesh)  # the DEM's up (-D) onto the mesh's axis
        for yaw, k0 in itertools.product(np.radians(np.arange(0.0, 360.0, 30.0)), START_SCALES):
            c, s_ = np.cos(yaw), np.sin(yaw)
            M = np.eye(4)
            M[:3, :3] = k0 * R0 @ np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])
            M = reg.registration_icp(src, tgt, 0.2, M, reg.TransformationEstimationPointToPoint(False), crit).transformation
            M = reg.registration_icp(src, tgt, 0.08, M, reg.TransformationEstimationPointToPoint(True), crit).transformation
            starts.append((overlap(M), M))
    best, M = max(starts, key=lambda t: t[0])
    crit = reg.ICPConvergenceCriteria(max_iteration=50)
    for thr in (0.05, 0.03, 0.02):
        M = reg.registration_icp(src, tgt, thr, M, reg.TransformationEstimationPointToPoint(True), crit).transformation
        r = reg.registration_icp(src, tgt, thr, M, reg.TransformationEstimationPointToPlane(reg.TukeyLoss(k=thr / 2)),
                                 crit)
        M = r.transformation
    k = float(np.cbrt(np.linalg.det(M[:3, :3])))
    scale = k * s_t / s_p  # mesh units per DEM metre
    rot = Rotation.from_matrix(M[:3, :3] / k)
    rv = rot.as_rotvec()
    # every DEM point (not the thinned cloud) moved into the mesh's frame, its distance to the surface in DEM metres
    X = (((P_ned - mu_p) / s_p) @ M[:3, :3].T + M[:3, 3]) * s_t + mu_t
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
    dist = scene.compute_distance(o3d.core.Tensor(X.astype(np.float32))).numpy() / scale
    print(f"\nagainst the reference mesh ({REFERENCE.name}: {len(V)} vertices; frame and scale unknown), "
          f"{time.perf_counter() - t0:.0f} s")
    print(f"  coarse: {len(starts)} starts (up axis either sign x 12 headings x {len(START_SCALES)} scales), best mutual overlap {best:.3f} "
          f"(next {sorted(t[0] for t in starts)[-2]:.3f})")
    print(f"  similarity DEM (site NED, m) -> mesh: scale {scale:.5f} mesh units per m (1/{1 / scale:.2f}), "
          f"rotation {np.degrees(np.linalg.norm(rv)):.2f} deg about "
          f"[{', '.join(f'{v:+.3f}' for v in rv / max(np.linalg.norm(rv), 1e-12))}]")
    print(f"  point-to-plane ICP (Tukey): inlier fraction {r.fitness:.3f} of {len(S)} thinned DEM points within "
          f"{0.02 * s_p / k:.2f} m, inlier rms {r.inlier_rmse * s_p / k:.3f} m")  # a target unit is s_p / k DEM m
    print("  distance of every DEM cell to the mesh after the fit (in sample: the fit chose scale, rotation and shift to\n"
          "  bring these points close; a shape agreement, not an independent accuracy)")
    print("  range bin     points  |d| median  p90 (m)  within 0.1 m")
    for a, b in REF_BINS_M:
        m = (rng >= a) & (rng < b)
        e = dist[m]
        if not e.size:
            print(f"  {a:4.0f}-{b:<4.0f} m {0:8d}   (no DEM cells)")
            continue
        print(f"  {a:4.0f}-{b:<4.0f} m {m.sum():8d}   {np.median(e):9.3f} {np.percentile(e, 90):8.3f}  "
              f"{(e < 0.1).mean():10.1%}")


if __name__ == "__main__":
    raise SystemExit(main())
