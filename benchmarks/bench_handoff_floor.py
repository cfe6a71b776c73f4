"""The calibration floor of the cross-station displacement: what the rover's survey errors alone cost.

For every hand-off scenario cached by ``bench_handoff.py`` (sample_data/build_handoff/),
ground points of the true terrain that both stations see (the same range, image and
view-change tests as the displacement's pair selection) are observed EXACTLY -- no
matching or stereo noise -- through the TRUE rover (the survey errors and, optionally,
the encoder errors the simulator drew), rectified with the planning rover as the stereo
stage does, and fed to the displacement's bundle adjustment (``stages.displacement.bundle``),
which estimates station B with the nominal rover and its calibration nuisance.  The
error of that estimate against the truth is the floor no better matching can go below
with these stations' mast angles; the predicted sigma and the NEES show whether the
nuisance covers it.  Baseline in the same run: the same observations with the true
rover as the planning model (a floor of zero, to the adjustment's tolerance).  Beside
it: the error of the real displacement (``wsB``'s ``displacement.json``, if there).

    nice -n 10 .venv/bin/python benchmarks/bench_handoff_floor.py [case ...] [--terms]

``--terms``: instead, which calibration term sets the floor's predicted sigma (each known exactly in turn).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from pipeline.geometry.ground import ground_affine, view_change  # noqa: E402
from pipeline.inputs.settings import DisplacementSettings  # noqa: E402
from pipeline.inputs.station import Station  # noqa: E402
from pipeline.products.artifacts import displacement_exists, load_displacement, load_rectification  # noqa: E402
from pipeline.rover.model import RoverModel  # noqa: E402
from pipeline.run.workspace import Workspace  # noqa: E402
from pipeline.stereo.rectify import rectification, rectify_points  # noqa: E402
from pipeline.tools.simulator.truth import StationTruth  # noqa: E402
from stages.displacement.bundle import Obs, PairCam, Rect, bundle_adjust  # noqa: E402

CACHE = Path(__file__).resolve().parent.parent / "sample_data" / "build_handoff"
GRID_M = 0.12  # ground sample spacing
CELL_M2 = GRID_M**2


@dataclass
class Floor:
    n_points: int
    pairs_of_pairs: int
    err_pct: float  # position error, % of the traverse
    sig_pct: float  # predicted 1-sigma (norm of the three axes), % of the traverse
    heading_deg: float
    sig_heading_deg: float
    nees: float  # 6-DoF


def floor(root: Path, planning: RoverModel, encoder_errors: bool, max_range_m: float = 10.0, n_max: int = 1500,
          seed: int = 0, settings: DisplacementSettings | None = None) -> Floor:
    """The displacement BA on exact observations through the true rover, planned with ``planning``
    (``settings``: the adjustment's, e.g. its calibration priors; default the product's)."""
    tA, tB = StationTruth.of(root / "A"), StationTruth.of(root / "B")
    true, terr = tA.rover, tA.terrain
    sA, sB = Station.open(root / "A"), Station.open(root / "B")
    nav = sA.navcam
    # the planning model's rectification, as the stereo stage builds it (at the scale the stereo ran)
    rect = rectification(planning, nav.camera_left, nav.camera_right, load_rectification(Workspace(root / "wsA")).scale)
    cl_p, cr_p = (planning.camera(c).scaled(rect.scale) for c in (nav.camera_left, nav.camera_right))
    cl_t, cr_t = (true.camera(c).scaled(rect.scale) for c in (nav.camera_left, nav.camera_right))
    TA, TB = tA.T_site_rover, tB.T_site_rover
    s = settings or DisplacementSettings()
    rng = np.random.default_rng(seed)
    lo = np.minimum(TA[:2, 3], TB[:2, 3]) - max_range_m
    hi = np.maximum(TA[:2, 3], TB[:2, 3]) + max_range_m
    N, E = (a.ravel() for a in np.meshgrid(np.arange(lo[0], hi[0], GRID_M), np.arange(lo[1], hi[1], GRID_M), indexing="ij"))
    X = np.column_stack([N, E, -terr.height_at(N, E)])

    def view(T_site_rover, angles, true_angles):
        """Rectified (u, v, d) of every ground point in one pair, NaN where not seen; T_cam_site of its left camera."""
        def pixels(cam, T_site_cam):
            Xc = (X - T_site_cam[:3, 3]) @ T_site_cam[:3, :3]
            ok = Xc[:, 2] > 0.3
            uv = np.full((len(X), 2), np.nan)
            uv[ok] = cam.project(Xc[ok])
            return uv, ok & cam.in_image(uv, 20.0) & (np.linalg.norm(Xc, axis=1) < max_range_m)

        TL = T_site_rover @ true.T_rover(cl_t.frame, *true_angles)
        ul, okl = pixels(cl_t, TL)
        ur, okr = pixels(cr_t, T_site_rover @ true.T_rover(cr_t.frame, *true_angles))
        ok = okl & okr
        uvd = np.full((len(X), 3), np.nan)
        a, b = rectify_points(rect, cl_p, "left", ul[ok]), rectify_points(rect, cr_p, "right", ur[ok])
        uvd[ok] = np.column_stack([a, a[:, 0] - b[:, 0]])
        T_plan = T_site_rover @ planning.T_rover(cl_p.frame, *angles)
        return uvd, ok, np.linalg.inv(T_plan)

    views = {}
    for role, st, tr, T in (("from", sA, tA, TA), ("to", sB, tB, TB)):
        for p in st.navcam.pairs:
            ang = (p.yaw_deg, p.pitch_deg)
            views[(role, p.id)] = (ang, *view(T, ang, tr.mast[p.id] if encoder_errors else ang))
    combos = []
    for ka, (_, _, oka, Ta) in ((k, v) for k, v in views.items() if k[0] == "from"):
        for kb, (_, _, okb, Tb) in ((k, v) for k, v in views.items() if k[0] == "to"):
            both = np.flatnonzero(oka & okb)
            if len(both) * CELL_M2 < s.min_shared_m2:
                continue
            tilt, scale = view_change(ground_affine(Ta, cl_p.fx_px, X[both]), ground_affine(Tb, cl_p.fx_px, X[both]))
            k = both[(tilt <= s.guided_max_tilt) & (scale <= s.max_scale_ratio) & (scale >= 1 / s.max_scale_ratio)]
            if len(k) * CELL_M2 >= s.min_shared_m2:
                combos.append((ka, kb, k))
    if not combos:
        return Floor(0, 0, *[float("nan")] * 5)
    pts = np.unique(np.concatenate([k for *_, k in combos]))
    if len(pts) > n_max:
        pts = np.sort(rng.choice(pts, n_max, replace=False))
    index = -np.full(len(X), 1)
    index[pts] = np.arange(len(pts))
    seen: dict[tuple, list] = {}
    for ka, kb, k in combos:
        for key in (ka, kb):
            seen.setdefault(key, []).append(k[index[k] >= 0])
    cams, obs = [], []
    for key, ks in seen.items():
        k = np.unique(np.concatenate(ks))
        (ang, uvd, _, _) = views[key]
        cams.append(PairCam.of(key[0], key[1], planning, cl_p.frame, *ang))
        obs.append(Obs(len(cams) - 1, uvd[k], index[k]))
    R = Rect(rect.R1, rect.f_px, rect.cx_px, rect.cy_px, rect.baseline_m, np.asarray(rect.origin_left_m, float))
    pose = sB.info.rover_pose
    T0 = TB.copy()
    T0[:3, 3] += 0.01
    ba = bundle_adjust(T0, X[pts] + rng.normal(0, 0.005, (len(pts), 3)), cams, obs, TA, {"from": R, "to": R},
                       planning.T_rover("mast_base"), s, (pose.pitch_deg, pose.roll_deg, pose.attitude_sigma_deg))
    T, C = ba.T_site_rover, ba.cov6
    e6 = np.r_[Rotation.from_matrix(T[:3, :3] @ TB[:3, :3].T).as_rotvec(), T[:3, 3] - TB[:3, 3]]
    trav = float(np.linalg.norm(TB[:2, 3] - TA[:2, 3]))
    return Floor(len(pts), len(combos), 100 * float(np.linalg.norm(e6[3:])) / trav,
                 100 * float(np.linalg.norm(np.sqrt(np.diag(C[3:, 3:])))) / trav, float(np.rad2deg(e6[2])),
                 float(np.rad2deg(np.sqrt(C[2, 2]))), float(e6 @ np.linalg.solve(C, e6)))


def measured(root: Path) -> tuple[float, float]:
    """The real displacement's position error (% of the traverse) and heading error (deg), NaN if none."""
    ws = Workspace(root / "wsB")
    if not displacement_exists(ws.root):
        return np.nan, np.nan
    r = load_displacement(ws.root)
    if r.estimate is None:
        return np.nan, np.nan
    tA, tB = StationTruth.of(root / "A"), StationTruth.of(root / "B")
    T, Tt = r.T_site_rover, tB.T_site_rover
    trav = float(np.linalg.norm(Tt[:2, 3] - tA.T_site_rover[:2, 3]))
    return (100 * float(np.linalg.norm(T[:3, 3] - Tt[:3, 3])) / trav,
            float((r.estimate.heading_deg - tB.pose.heading_deg + 180) % 360 - 180))


def main(names: list[str] | None = None) -> list[dict]:
    cases = sorted(p.parent.name for p in CACHE.glob("*/.built-B.json") if not names or p.parent.name in names)
    nominal = RoverModel.load("zhurong-nominal")
    print(f"{'case':<13}{'pts':>6}{'pp':>4}{'floor %':>9}{'+enc %':>8}{'sig %':>7}{'head deg':>10}{'+enc deg':>10}"
          f"{'sig deg':>9}{'NEES':>7}{'base %':>9}{'meas %':>8}{'meas deg':>10}")
    rows = []
    for c in cases:
        root = CACHE / c
        if not (root / "wsA").exists() or not (root / "B" / "truth").exists():
            continue
        f0 = floor(root, nominal, encoder_errors=False)
        f1 = floor(root, nominal, encoder_errors=True)
        base = floor(root, StationTruth.of(root / "A").rover, encoder_errors=False)
        m_pct, m_deg = measured(root)
        if f0.n_points == 0:
            print(f"{c:<13}{0:>6}  the stations share no ground")
            continue
        print(f"{c:<13}{f0.n_points:>6}{f0.pairs_of_pairs:>4}{f0.err_pct:>9.3f}{f1.err_pct:>8.3f}{f1.sig_pct:>7.3f}"
              f"{f0.heading_deg:>+10.4f}{f1.heading_deg:>+10.4f}{f1.sig_heading_deg:>9.4f}{f1.nees:>7.2f}{base.err_pct:>9.4f}"
              f"{m_pct:>8.3f}{m_deg:>+10.4f}", flush=True)
        rows.append({"case": c, "floor": f0, "floor_enc": f1, "baseline": base, "measured": (m_pct, m_deg)})
    if rows:
        fl = np.array([r["floor_enc"].err_pct for r in rows])
        me = np.array([r["measured"][0] for r in rows])
        ok = np.isfinite(me)
        print(f"floor (survey + encoder errors, exact matches): {fl.min():.3f}-{fl.max():.3f} % of the traverse; "
              f"baseline (true rover planned): max {max(r['baseline'].err_pct for r in rows):.4f} %")
        if ok.any():
            print(f"measured / floor: median {np.median(me[ok] / fl[ok]):.2f}; cases whose floor alone exceeds 0.2 %: "
                  f"{', '.join(r['case'] for r in rows if r['floor_enc'].err_pct > 0.2) or 'none'}")
    return rows


def terms(names: list[str] | None = None) -> None:
    """What sets the floor's predicted sigma: each calibration term of the adjustment known exactly (its prior
    sigma 0) in turn, the position sigma (% of the traverse) and heading sigma (deg) that remain; the first
    row is the product's priors (the baseline of the same run)."""
    cases = sorted(p.parent.name for p in CACHE.glob("*/.built-B.json") if not names or p.parent.name in names)
    nominal = RoverModel.load("zhurong-nominal")
    cal = DisplacementSettings().calibration
    groups = [None, *type(cal).model_fields]
    roots = [CACHE / c for c in cases if (CACHE / c / "wsA").exists() and (CACHE / c / "B" / "truth").exists()]
    base = {r: floor(r, nominal, encoder_errors=True) for r in roots}  # the product's priors: the first row
    roots = [r for r in roots if base[r].n_points > 0]  # no shared ground: no floor
    print("predicted 1-sigma of the floor (survey + encoder errors) with one calibration term known exactly:")
    print(f"{'term known':<24}" + "".join(f"{r.name:>20}" for r in roots))
    print(f"{'':<24}" + "".join(f"{'pos %':>11}{'head deg':>9}" for _ in roots))
    for g in groups:
        s = DisplacementSettings(calibration={g: 0.0}) if g else DisplacementSettings()
        fl = [floor(r, nominal, encoder_errors=True, settings=s) if g else base[r] for r in roots]
        row = [(f.sig_pct, f.sig_heading_deg) for f in fl]
        print(f"{g or 'none (the priors)':<24}" + "".join(f"{p:>11.3f}{h:>9.4f}" for p, h in row), flush=True)
    print("(a term whose row falls well below the first sets that sigma: knowing it better -- a calibrated config, "
          "more captures averaging it -- is what lowers the floor)")


if __name__ == "__main__":
    args = [a for a in sys.argv[1:] if not a.startswith("--")] or None
    terms(args) if "--terms" in sys.argv else main(args)
