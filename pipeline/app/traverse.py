"""Build (or update) a traverse from the workspaces of its stations, in order (SPEC §15).

    build_traverse([WS_A, WS_B, ...], DIR, new_frames=[...])   -> DIR/traverse.json

Each workspace is a station's planning day (``mastaim run``; a later one with ``--previous``).  The traverse
takes every station's telemetry, the odometry of each drive (the change of telemetry from the previous
station, with the sigma the new station's telemetry states), every passed displacement as a registration
edge (relative to the previous pose it was measured against, with its covariance), solves the pose graph
(:mod:`pipeline.traverse.graph`) and states every station's pose and every picked target in its site frame.
A station in ``new_frames`` opens a new site frame (origin at its rover, axes north-east-down), as a flight
team increments the site index; the stations after it, and their targets, are stated in it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline.errors import BadInput
from pipeline.geometry.frames import invert_T, make_T
from pipeline.inputs.station import Station
from pipeline.products.artifacts import (
    displacement_exists,
    load_displacement,
    load_picks,
    picks_exist,
)
from pipeline.traverse.graph import Between, solve
from pipeline.traverse.model import (
    CataloguedTarget,
    Edge,
    FrameLink,
    SiteFrame,
    StationRecord,
    Traverse,
    UncertainPose,
)
from pipeline.traverse.uncertain import (
    odometry_prior,
    pose_cov,
    relative,
    transform_point,
)

#: the traverse's products, in the traverse folder
PRODUCTS_DIR = "products"

#: the sigma a station without a stated one gets (a first station's telemetry defines the site frame: exact)
FIRST_STATION_COV = np.eye(6) * 1e-12


def _telemetry(st: Station) -> tuple[np.ndarray, np.ndarray]:
    p = st.info.rover_pose
    sig = [p.position_sigma_m, p.heading_sigma_deg, p.attitude_sigma_deg]
    return p.T_site_rover(), (pose_cov(*[s or 0.0 for s in sig]) if any(sig) else FIRST_STATION_COV)


class StationCache:
    """What registering a workspace's station needs, made once per workspace within one traverse build (a station
    is registered against its neighbours and its loop closures): its day opened, its station as its telemetry
    states it, and its features (:class:`~stages.displacement.features3d.StationFeatures`: the stored product's
    keypoints, the rectified images and the DEM loaded once, posed per registration)."""

    def __init__(self):
        self._days: dict[Path, object] = {}
        self._features: dict[tuple, object] = {}

    def day(self, ws: Path):
        from pipeline.app.opening import open_day, recorded_request

        ws = Path(ws).resolve()
        if ws not in self._days:
            self._days[ws] = open_day(recorded_request(ws, "WS"), ws, out_option=None)
        return self._days[ws]

    def features(self, ws: Path, s):
        """The workspace's features with the displacement settings ``s``'s extraction parameters, at its telemetry
        (the pose its DEM was built with)."""
        from stages.displacement.features3d import StationFeatures

        ctx = self.day(ws)
        key = (Path(ws).resolve(), s.max_features, s.feature_downscale, s.sigma_disp_px)
        if key not in self._features:
            self._features[key] = StationFeatures(ctx.station, ctx.ws, ctx.model, s.max_features,
                                                  s.feature_downscale, s.sigma_disp_px)
        return self._features[key]


def register(ws_from: Path, T_from: np.ndarray, ws_to: Path, T_to: np.ndarray, cov_to: np.ndarray,
             cache: StationCache | None = None):
    """The displacement of station ``ws_to`` against station ``ws_from`` (any two stations, e.g. a loop back to
    earlier ground): ``ws_from``'s station posed at ``T_from`` defines the frame, ``T_to`` +- ``cov_to`` is the
    prior (the graph's).  The settings are ``ws_to``'s day's; each station's features and DEM are read with its
    own day's rover, once per workspace in ``cache``.  Returns the
    :class:`~pipeline.products.results.DisplacementResult`."""
    from pipeline.products.context import posed_station
    from pipeline.run.cpu import workers
    from stages.displacement.estimate import estimate

    cache = cache or StationCache()
    s = cache.day(ws_to).settings.displacement
    A, B = cache.features(ws_from, s), cache.features(ws_to, s)
    A = A.at(posed_station(A.station, T_from))
    B = B.at(posed_station(B.station, T_to, cov_to))
    return estimate(A, B, s, workers=workers("MASTAIM_DISPLACEMENT_WORKERS"))


#: the displacement's gates on how precise its estimate is -- its predicted sigmas, and the number and spread of
#: its inliers that the hand-off's accuracy needs: a hand-off needs them, a graph edge does not (it carries its
#: covariance, which says how precise it is); an attempt refused by these alone is still a registration of the
#: pose graph, as long as its inliers are at least the consensus the displacement asks of any motion (its
#: ``coarse_inliers`` minimum).  The gates on whether it is right -- the coarse consensus, the reprojection
#: residuals, the agreement with the odometry prior -- must pass.
PRECISION_GATES = ("sigma_heading_deg", "sigma_position_m", "inliers", "bearing_spread_deg", "range_spread_m")


def usable(rec) -> bool:
    """Whether a displacement attempt is a registration edge: an estimate with its covariance whose only failed
    gates, if any, are :data:`PRECISION_GATES`, with at least as many inliers as its coarse consensus needed."""
    if rec.estimate is None or rec.cov6 is None or not all(g in PRECISION_GATES for g in rec.failed_gates):
        return False
    need = next((g.threshold for g in rec.gates if g.name == "coarse_inliers"), None)
    return "inliers" not in rec.failed_gates or (need is not None and (rec.inliers or 0) >= need)


def loop_candidates(cache: StationCache, wss: list[Path], poses: dict[str, np.ndarray], ids: list[str], k: int,
                    earlier: list[int], max_dist_m: float | None = None) -> list[tuple[float, float, int]]:
    """The earlier stations ``earlier`` (indices) station ``k`` may register against: those whose navcam pairs
    share ground with station k's under ``poses`` as the displacement predicts it (its pair selection,
    :func:`stages.displacement.footprints.shared_ground`: the pairs' stereo footprints, counted where SIFT can
    match the view change), at least the displacement's ``min_shared_m2`` matchable without a window -- the
    ground its first gate asks.  A station whose footprints' bounding circle does not reach station k's is
    skipped without comparing cells.  Returns (shared m2, distance m, index), the most shared ground first."""
    from stages.displacement.footprints import footprints, shared_ground

    s = cache.day(wss[k]).settings.displacement

    def prints(i):
        sf = cache.features(wss[i], s)
        fp = footprints(sf, poses[ids[i]], s)
        cen = np.concatenate([f.centres[:, :2] for f in fp]) if fp else np.zeros((0, 2))
        if len(cen) == 0:
            return fp, None, 0.0
        c = cen.mean(axis=0)
        return fp, c, float(np.max(np.linalg.norm(cen - c, axis=1))) + s.footprint_cell_m

    fk, ck, rk = prints(k)
    out = []
    if ck is None:
        return out
    for i in earlier:
        dist = float(np.linalg.norm(poses[ids[i]][:2, 3] - poses[ids[k]][:2, 3]))
        if max_dist_m is not None and dist > max_dist_m:
            continue
        fi, ci, ri = prints(i)
        if ci is None or np.linalg.norm(ci - ck) > ri + rk:
            continue
        best = max((g.shared_m2 for g in shared_ground(fi, fk, s)), default=0.0)
        if best >= s.min_shared_m2:
            out.append((best, dist, i))
    return sorted(out, key=lambda c: (-c[0], c[1]))


#: a loop-closure attempt of an earlier build is reused while its prior (the two stations' relative pose under
#: the graph) is within these of the one now: the registration is measured from the two stations' features, the
#: prior only seeds its windows (the graph moves it by the corrections of the edges added since)
REUSE_PRIOR_M, REUSE_PRIOR_DEG = 0.02, 0.05


def _try_key(cache: StationCache, ws_from: Path, ws_to: Path) -> str:
    """What a registration of two workspaces' stations reads: their stereo, features and DEM stage keys, the
    registering station's displacement settings, the registration's code."""
    import hashlib
    import json

    from pipeline.run.codehash import code_key, module_closure
    from pipeline.run.workspace import Workspace

    keys = [(Workspace(w).manifest(n) or {}).get("key", "missing") for w in (ws_from, ws_to)
            for n in ("stereo", "features", "dem")]
    s = cache.day(ws_to).settings.displacement.model_dump(mode="json")
    return hashlib.sha256(json.dumps([keys, s, code_key(module_closure("stages.displacement.estimate"))],
                                     sort_keys=True).encode()).hexdigest()


def _earlier_tries(out: str | Path) -> list[dict]:
    """The loop-closure attempts the traverse last built in ``out`` recorded (none when there is none)."""
    try:
        return list(Traverse.load(out).solver.get("loop_tries", []))
    except BadInput:
        return []


def _reusable(tries: list[dict], i: str, k: str, key: str, Z_prior: np.ndarray) -> dict | None:
    """The earlier attempt of ``i`` -> ``k`` with the same key and a prior near ``Z_prior`` (None: register)."""
    from scipy.spatial.transform import Rotation

    for t in tries:
        if (t.get("from"), t.get("to"), t.get("key")) != (i, k, key):
            continue
        P = np.asarray(t["prior"], float)
        d_rot = np.degrees(np.linalg.norm(Rotation.from_matrix(P[:3, :3].T @ Z_prior[:3, :3]).as_rotvec()))
        if np.linalg.norm(P[:3, 3] - Z_prior[:3, 3]) <= REUSE_PRIOR_M and d_rot <= REUSE_PRIOR_DEG:
            return t
    return None


def build_traverse(workspaces: list[str | Path], out: str | Path, new_frames: list[str] = (),
                   loop_closures: bool = True, loop_radius_m: float | None = None, max_loop_tries: int | None = None,
                   register_drives: bool = True, products: bool = True,
                   log=lambda m: None) -> Traverse:
    """The traverse of the workspaces' stations (in order), solved, saved to ``out/traverse.json``.

    ``register_drives``: a drive whose day made no displacement is registered here (its two stations' stereo).
    ``loop_closures``: every station is also registered against an earlier, non-consecutive station it has no
    registration with and shares ground with under the graph of the chain (:func:`loop_candidates`: the
    displacement's own shared-ground model, the pairs' stereo footprints; the most shared ground first, the next
    if that one fails, up to ``max_loop_tries``, None: all; ``loop_radius_m``: an extra cap on the distance, None:
    the footprints alone decide); passed ones enter the graph as edges (the rover back near earlier ground).
    An attempt the traverse last built in ``out`` made (``solver.loop_tries``) is reused, not registered again,
    while the two workspaces' products are unchanged and its prior is near (:data:`REUSE_PRIOR_M`): updating a
    traverse with its next station registers that station's loop closures only.
    ``products``: the traverse's products in ``out/products`` (:mod:`pipeline.traverse.products`: the DEM/DOM
    mosaic in the first site frame, which station each cell came from and its pose sigma, the path with 3-sigma
    ellipses as PNG and GeoJSON, the targets by status); the options are recorded in ``solver.options`` (a replay
    rebuilds the traverse with them)."""
    from pipeline.app.opening import recorded_request

    wss = [Path(w).resolve() for w in workspaces]
    cache = StationCache()
    if len(wss) < 1:
        raise BadInput("a traverse needs at least one station workspace", field="WS")
    reqs = [recorded_request(w, "WS") for w in wss]
    stations = [Station.open(r.station) for r in reqs]
    ids = [s.id for s in stations]
    for k, sid in enumerate(ids):
        if ids.index(sid) != k:
            raise BadInput(f"station {sid!r} is listed twice", file=str(wss[k]), field="WS")
    for f in new_frames:
        if f not in ids[1:]:
            raise BadInput(f"no later station {f!r} to open a site frame at (stations: {', '.join(ids)})",
                           field="--new-frame")
    root = stations[0].info.site_frame
    for k, st in enumerate(stations):
        if st.info.site_frame != root:
            raise BadInput(f"names site frame {st.info.site_frame!r}; the traverse's telemetry is in {root!r}",
                           file=str(st.root / "station.yaml"), field="site_frame")
    tel = [_telemetry(st) for st in stations]

    edges: list[Between] = []
    records: list[Edge] = []
    for k in range(1, len(ids)):  # odometry of each drive, in the previous rover's axes
        Z, C = relative(tel[k - 1][0], tel[k][0], tel[k][1])
        edges.append(Between(ids[k - 1], ids[k], Z, C))
        records.append(Edge(kind="odometry", from_station=ids[k - 1], to_station=ids[k],
                            pose=UncertainPose.of(f"rover:{ids[k - 1]}", Z, C)))
    index = {w: k for k, w in enumerate(wss)}
    day_reg: dict[int, tuple[np.ndarray, np.ndarray, dict]] = {}
    for k, (w, req) in enumerate(zip(wss, reqs)):  # registrations the days made: each passed displacement
        if req.previous is None or not displacement_exists(w):
            continue
        j = index.get(Path(req.previous).resolve())
        rec = load_displacement(w)
        if j is None or not usable(rec):
            continue
        # the pose it was measured against: its prior is that pose composed with the drive's odometry (as the day
        # posed it then -- not the previous station as the traverse being rebuilt now poses it, which has moved)
        T_prev = rec.prior.T() @ invert_T(invert_T(tel[j][0]) @ tel[k][0])
        Z, C = relative(T_prev, rec.T_site_rover, rec.cov)
        if j == k - 1:
            day_reg[k] = (Z, C, {"workspace": str(w), "inliers": rec.inliers, "rms_px": rec.rms_px})
        else:
            edges.append(Between(ids[j], ids[k], Z, C))
            records.append(Edge(kind="registration", from_station=ids[j], to_station=ids[k],
                                pose=UncertainPose.of(f"rover:{ids[j]}", Z, C),
                                detail={"workspace": str(w), "inliers": rec.inliers, "rms_px": rec.rms_px}))
    # each drive registered: the day's displacement, else one made here against the chain so far (its prior:
    # the previous station's chained pose and the drive's odometry, not the drifting absolute telemetry)
    T_chain = [tel[0][0]]
    for k in range(1, len(ids)):
        T_prior, C_prior = odometry_prior(T_chain[-1], tel[k][1], tel[k - 1][0], tel[k][0])
        if k in day_reg:
            Z, C, det = day_reg[k]
        elif not register_drives:
            T_chain.append(T_prior)
            continue
        else:
            rec = register(wss[k - 1], T_chain[-1], wss[k], T_prior, C_prior, cache)
            log(f"drive {ids[k - 1]} -> {ids[k]}: {'passed' if rec.passed else 'refused: ' + (rec.reason or '')}"
                f"{' (an edge all the same: only its precision under the hand-off gates)' if usable(rec) and not rec.passed else ''}")
            if not usable(rec):
                T_chain.append(T_prior)
                continue
            Z, C = relative(T_chain[-1], rec.T_site_rover, rec.cov)
            det = {"made_by": "traverse", "inliers": rec.inliers, "rms_px": rec.rms_px,
                   "failed_gates": rec.failed_gates}
        edges.append(Between(ids[k - 1], ids[k], Z, C))
        records.append(Edge(kind="registration", from_station=ids[k - 1], to_station=ids[k],
                            pose=UncertainPose.of(f"rover:{ids[k - 1]}", Z, C), detail=det))
        T_chain.append(T_chain[-1] @ Z)

    sol = solve(ids, tel[0][0], tel[0][1], edges, dict(zip(ids, T_chain)))
    tries: list[dict] = []  # every loop-closure attempt (kept in solver.loop_tries: the next build reuses them)
    if loop_closures:
        linked = {(e.i, e.j) for e in edges if e.i != e.j} | {(e.j, e.i) for e in edges}
        found = []
        earlier = _earlier_tries(out)
        for k in range(2, len(ids)):
            cands = loop_candidates(cache, wss, sol.poses, ids, k, [i for i in range(k - 1)
                                                                    if (ids[i], ids[k]) not in linked],
                                    loop_radius_m)
            for shared_m2, dist_m, i in cands[:max_loop_tries]:  # the most shared ground first, until one registers
                key = _try_key(cache, wss[i], wss[k])
                Z_prior = invert_T(sol.poses[ids[i]]) @ sol.poses[ids[k]]
                old = _reusable(earlier, ids[i], ids[k], key, Z_prior)
                if old is not None:  # this attempt made by an earlier build: its outcome, not a second registration
                    tries.append(old)
                    log(f"loop closure {ids[i]} -> {ids[k]}: {'passed' if old['edge'] else 'refused'} (as the last "
                        f"build found it: the two stations' products unchanged, the prior within "
                        f"{REUSE_PRIOR_M * 100:g} cm and {REUSE_PRIOR_DEG:g} deg)")
                    if old["edge"] is None:
                        continue
                    e = Edge.model_validate(old["edge"])
                    found.append(Between(ids[i], ids[k], e.pose.matrix, e.pose.cov))
                    records.append(e)
                    break
                rec = register(wss[i], sol.poses[ids[i]], wss[k], sol.poses[ids[k]], sol.covs[ids[k]], cache)
                log(f"loop closure {ids[i]} -> {ids[k]} ({dist_m:.1f} m, {shared_m2:.1f} m2 predicted shared ground): "
                    f"{'passed' if rec.passed else 'refused: ' + (rec.reason or '')}")
                t = {"from": ids[i], "to": ids[k], "key": key, "prior": Z_prior.tolist(), "edge": None}
                tries.append(t)
                if usable(rec):
                    Z, C = relative(sol.poses[ids[i]], rec.T_site_rover, rec.cov)
                    found.append(Between(ids[i], ids[k], Z, C))
                    records.append(Edge(kind="registration", from_station=ids[i], to_station=ids[k],
                                        pose=UncertainPose.of(f"rover:{ids[i]}", Z, C),
                                        detail={"loop_closure": True, "inliers": rec.inliers, "rms_px": rec.rms_px,
                                                "failed_gates": rec.failed_gates,
                                                "predicted_shared_m2": round(shared_m2, 2)}))
                    t["edge"] = records[-1].model_dump(mode="json")
                    break
        if found:
            edges += found
            sol = solve(ids, tel[0][0], tel[0][1], edges, sol.poses)

    # site frames: the first, then one per station in new_frames (origin at its rover, axes north-east-down)
    frames = [SiteFrame(name=root, index=1)]
    links: list[FrameLink] = []
    origin = {root: None}
    frame_of: dict[str, str] = {}
    cur = root
    for k, sid in enumerate(ids):
        if sid in new_frames:
            name = f"{root}.{len(frames) + 1}"
            frames.append(SiteFrame(name=name, index=len(frames) + 1, parent=cur, origin_station=sid))
            origin[name] = k
            cur = name
        frame_of[sid] = cur

    def block(a: int, b: int) -> np.ndarray:
        return sol.joint[6 * a:6 * a + 6, 6 * b:6 * b + 6]

    def origin_T(name: str) -> np.ndarray:  # T_root_frame
        k = origin[name]
        return np.eye(4) if k is None else make_T(None, sol.poses[ids[k]][:3, 3])

    for f in frames[1:]:  # T_parent_child = inv(T_root_parent) T_root_child; translation covariance (joint)
        a, b = origin[f.parent], origin[f.name]
        J = np.zeros((6, 6 * len(ids)))
        J[3:, 6 * b + 3:6 * b + 6] = np.eye(3)
        if a is not None:
            J[3:, 6 * a + 3:6 * a + 6] -= np.eye(3)
        links.append(FrameLink(parent=f.parent, child=f.name, pose=UncertainPose.of(
            f.parent, invert_T(origin_T(f.parent)) @ origin_T(f.name), J @ sol.joint @ J.T)))

    recs = []
    for k, (sid, st, w) in enumerate(zip(ids, stations, wss)):
        f = frame_of[sid]
        o = origin[f]
        T = invert_T(origin_T(f)) @ sol.poses[sid]
        C = sol.covs[sid].copy()
        if o is not None and o != k:  # relative to the frame's origin station: d_t - d_t(origin)
            J = np.zeros((6, 6 * len(ids)))
            J[:, 6 * k:6 * k + 6] = np.eye(6)
            J[3:, 6 * o + 3:6 * o + 6] -= np.eye(3)
            C = J @ sol.joint @ J.T
        elif o == k:
            C[3:, :] = 0.0
            C[:, 3:] = 0.0
        recs.append(StationRecord(id=sid, workspace=w, station=st.root.resolve(), frame=f, opens_frame=o == k,
                                  telemetry=UncertainPose.of(root, *tel[k]), pose=UncertainPose.of(f, T, C),
                                  source="graph" if len(ids) > 1 else "telemetry"))

    tr = Traverse(frames=frames, links=links, stations=recs, edges=records,
                  solver={"iterations": sol.iterations, "error_before": sol.error_before,
                          "error_after": sol.error_after, "edges": len(edges), "marginals": sol.marginals,
                          "options": {"new_frames": list(new_frames), "loop_closures": loop_closures,
                                      "loop_radius_m": loop_radius_m, "max_loop_tries": max_loop_tries,
                                      "register_drives": register_drives},
                          "loop_tries": tries})
    # targets: each station's own picks (made in its telemetry frame), moved onto its solved pose, in its frame
    for k, (sid, w) in enumerate(zip(ids, wss)):
        if not picks_exist(w):
            continue
        T_tel = tel[k][0]
        for pt in load_picks(w).picked:
            p_rover = invert_T(T_tel)[:3, :3] @ pt.p_site + invert_T(T_tel)[:3, 3]
            p, Cp = transform_point(sol.poses[sid], sol.covs[sid], p_rover, np.eye(3) * pt.sigma_m**2)
            f = frame_of[sid]
            if f != root:  # through the link chain from the first frame
                T_f_root, C_f_root = tr.transform_between(f, root)
                p, Cp = transform_point(T_f_root, C_f_root, p, Cp)
            tr.targets.append(CataloguedTarget(id=pt.id, station=sid, frame=f, site_ned_m=tuple(float(v) for v in p),
                                               cov3=(0.5 * (Cp + Cp.T)).tolist()))
    tr.check()
    tr.save(out)
    if products:
        from pipeline.traverse.products import write_products

        summary = write_products(tr, Path(out) / PRODUCTS_DIR, log=log)
        log(f"traverse products of {len(ids)} stations in {summary['seconds']:.1f} s: {Path(out) / PRODUCTS_DIR}")
    return tr
