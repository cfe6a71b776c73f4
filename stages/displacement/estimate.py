"""Estimate the new station's pose in ``site`` from features it shares with the previous station.

1. Pair selection (``footprints``): every (previous pair, new pair) whose
   predicted shared ground under the odometry prior is at least
   ``min_shared_m2``, largest first, while the time budget lasts.
2. Coarse: SIFT matched without any window on those pairs, each keypoint with
   its 3-D point from its own station's stereo; a 4-DoF RANSAC (heading and
   translation; pitch and roll from the IMU) over all of them, bounded only
   by the wide prior, refined to 6 DoF on its inliers.  When too few agree, every
   selected pair of pairs is matched inside windows of the odometry prior itself
   (its stated sigmas) and the same RANSAC runs on those candidates.
3. Guided: every previous keypoint predicted in the new images by the coarse
   estimate; matched inside a window of ``guided_k`` sigmas of that
   prediction (the coarse covariance, the point's own stereo sigma and the
   calibration floor); 3-D inliers of the coarse estimate kept.  Then each
   new keypoint is moved onto the previous one's spot (``refine``: SIFT finds a
   spot again under the view change only to 1-2 px; the previous patch
   resampled through the ground's affine and matched by Lucas-Kanade, to a few
   tenths), and its disparity refined there; links that do not correlate leave.
4. Bundle adjustment (``bundle``) with the calibration as nuisance: the pose
   and its covariance; each keypoint's u, v sigma grows with its SIFT scale
   (fine keypoints are located better; ``scale_weighted``).
5. Gates: shared ground, coarse inliers, inliers, their spread in range and
   bearing from the new station, predicted sigmas, reprojection RMS and
   agreement with the prior.  Every attempt returns a
   :class:`~pipeline.products.results.DisplacementResult`, passed or not.
"""

from __future__ import annotations

import time

import numpy as np

from pipeline.formats.features import match, match_guided
from pipeline.geometry.frames import hpr_deg_from_T_site_rover
from pipeline.inputs.settings import DisplacementSettings
from pipeline.products.results import DisplacementResult, Gate, PairUse, Pose
from pipeline.run.blas import one_blas_thread

from .bundle import Obs, PairCam, Rect, bundle_adjust, robust_sigmas
from .features3d import PairFeatures, StationFeatures, warm
from .footprints import footprints, shared_ground
from .refine import refine_links, station_normals
from .robust import (
    MotionPrior,
    ransac_4dof,
    refine_rigid,
    refine_rigid_cov,
    rigid_covariance,
)


def _site(T: np.ndarray, p: np.ndarray) -> np.ndarray:
    return p @ T[:3, :3].T + T[:3, 3]


def _calibration_cov(range_m: np.ndarray, cal) -> np.ndarray:
    """(N, 3, 3) isotropic covariance (m^2) of a stereo point from the calibration the images cannot see: the
    rotations of the mast chain (mounts, zero offsets, the pair's encoders) at the point's range, and the mounts'
    translations."""
    ang = np.deg2rad(np.sqrt(cal.mast_mount_deg**2 + cal.head_mount_deg**2 + cal.camera_mount_deg**2
                             + cal.zero_offset_deg**2 + cal.joint_deg**2))
    var = (np.asarray(range_m, float) * ang) ** 2 + 3 * cal.mount_xyz_m**2
    return var[:, None, None] * np.eye(3)


def _guided_links(A: StationFeatures, B: StationFeatures, pairs: list, used: list[int], T_site_A: np.ndarray,
                  T_site_B: np.ndarray, cov6: np.ndarray, floor_px: float, kp_px: float, s: DisplacementSettings):
    """Guided matches of every used pair of pairs in windows of ``T_site_B`` +- ``cov6``: one link (pair of pairs,
    A keypoint, B keypoint) per keypoint over all pairs (the best descriptor distance wins), their points (B rover,
    A site) and covariances (stereo and calibration).  Sets each pair's ``guided_matches``."""
    cand = []  # (descriptor distance, pair index, ia, ib)
    for k in used:
        pu = pairs[k]
        fa, fb = A.pair(pu.pair_from), B.pair(pu.pair_to)
        uv, sig = predict_in_image(fa, fb, B.cam, T_site_A, T_site_B, cov6, floor_px)
        rad = np.clip(s.guided_k * sig, s.guided_min_radius_px, s.guided_max_radius_px)
        m, dist = match_guided(fa.feats, fb.feats, uv, rad, ratio=s.guided_ratio, ratio_window=s.guided_ratio_window)
        pu.guided_matches = len(m)
        cand += [(d, k, ia, ib) for d, (ia, ib) in zip(dist, m)]
    cand.sort()
    seen_a, seen_b, links = set(), set(), []
    for d, k, ia, ib in cand:
        ka, kb = (pairs[k].pair_from, ia), (pairs[k].pair_to, ib)
        if ka in seen_a or kb in seen_b:
            continue
        seen_a.add(ka)
        seen_b.add(kb)
        links.append((k, ia, ib))
    fA = [A.pair(pairs[k].pair_from) for k, _, _ in links]
    fB = [B.pair(pairs[k].pair_to) for k, _, _ in links]
    pB = np.array([f.p_rover[ib] for f, (_, _, ib) in zip(fB, links)]).reshape(-1, 3)
    qA = _site(T_site_A, np.array([f.p_rover[ia] for f, (_, ia, _) in zip(fA, links)]).reshape(-1, 3))
    RA = T_site_A[:3, :3]
    covB = np.array([f.cov_rover(kp_px, B.cam.fx_px)[ib] for f, (_, _, ib) in zip(fB, links)]).reshape(-1, 3, 3)
    covA = np.array([RA @ f.cov_rover(kp_px, A.cam.fx_px)[ia] @ RA.T for f, (_, ia, _) in zip(fA, links)]).reshape(-1, 3, 3)
    # what the calibration adds to each point (it differs between pairs: the survey errors act through the mast
    # angles): without it, the pairs at other mast angles than the main one fail the rigid gate, and the
    # motion's tilt rests on one cluster of points
    covB += _calibration_cov(np.array([f.range_m[ib] for f, (_, _, ib) in zip(fB, links)]), s.calibration)
    covA += _calibration_cov(np.array([f.range_m[ia] for f, (_, ia, _) in zip(fA, links)]), s.calibration)
    return links, pB, qA, covB, covA


def predict_in_image(fa: PairFeatures, fb: PairFeatures, cam_b, T_site_A: np.ndarray, T_site_B: np.ndarray,
                     cov6: np.ndarray, sigma_floor_px: float) -> tuple[np.ndarray, np.ndarray]:
    """Where A's keypoints fall in B's left image under ``T_site_B``, and the 1-sigma (largest axis) of that, px.

    The sigma holds the pose covariance (left rotation, translation), the A point's
    stereo sigma (isotropic) and a floor (keypoint and calibration).
    """
    q = _site(T_site_A, fa.p_rover)
    R, t = T_site_B[:3, :3], T_site_B[:3, 3]
    Rc, tc = fb.T_rover_cam[:3, :3], fb.T_rover_cam[:3, 3]
    v = q - t
    XB = v @ R  # R^T v
    Xc = (XB - tc) @ Rc
    uv = np.full((len(q), 2), np.nan)
    sig = np.full(len(q), np.inf)
    front = Xc[:, 2] > 0.3
    if not front.any():
        return uv, sig
    uvf, Juv = cam_b.project(Xc[front], jacobian=True)
    A = Juv @ (Rc.T @ R.T)  # d uv / d q   (N, 2, 3)
    sk = np.zeros((front.sum(), 3, 3))
    vf = v[front]
    sk[:, 0, 1], sk[:, 0, 2], sk[:, 1, 2] = -vf[:, 2], vf[:, 1], -vf[:, 0]
    sk[:, 1, 0], sk[:, 2, 0], sk[:, 2, 1] = vf[:, 2], -vf[:, 1], vf[:, 0]
    Jp = np.concatenate([A @ sk, -A], axis=2)  # d uv / d (rotation, translation)
    C = Jp @ cov6 @ Jp.transpose(0, 2, 1) + (fa.sigma_m[front] ** 2)[:, None, None] * (A @ A.transpose(0, 2, 1))
    C += np.eye(2) * sigma_floor_px**2
    lam = np.linalg.eigvalsh(C)[:, -1]
    inside = cam_b.in_image(uvf, 2.0)
    idx = np.flatnonzero(front)[inside]
    uv[idx] = uvf[inside]
    sig[idx] = np.sqrt(lam[inside])
    return uv, sig


def _spreads(X: np.ndarray, T_site_B: np.ndarray, mast_rover: np.ndarray) -> tuple[float, float]:
    """10-90 % spans of the points' bearing (deg) and horizontal range (m) from the new station's mast."""
    o = _site(T_site_B, mast_rover[None])[0]
    d = X[:, :2] - o[:2]
    b = np.arctan2(d[:, 1], d[:, 0])
    mean = np.arctan2(np.sin(b).mean(), np.cos(b).mean())
    rel = np.rad2deg((b - mean + np.pi) % (2 * np.pi) - np.pi)
    r = np.hypot(d[:, 0], d[:, 1])
    return float(np.subtract(*np.percentile(rel, [90, 10]))), float(np.subtract(*np.percentile(r, [90, 10])))


LOOK_BACK = "take look-back pairs toward the ground both stations see (the next-station advice prescribes them)"


def _hint(failed: list[str]) -> str:
    if any(f.startswith("prior_") for f in failed):
        return "the images disagree with the odometry prior (check the telemetry and its sigma)"
    if "rms_px" in failed:
        return "the matches do not fit one motion well"
    return "the shared ground is too small or too narrow for this accuracy; " + LOOK_BACK


def estimate(A: StationFeatures, B: StationFeatures, s: DisplacementSettings | None = None,
             workers: int = 1) -> DisplacementResult:
    """B's pose in site (A's pose defines site): the full attempt, passed or refused with every failed gate.

    ``workers`` > 1: the features of the selected pairs not in the stations' stored products are computed on
    that many processes first (the same features; :func:`features3d.warm`).  The small dense products run on
    one BLAS thread (``blas``: the same bits, without a second thread waiting for a busy core)."""
    with one_blas_thread():
        return _estimate(A, B, s or DisplacementSettings(), workers)


def _estimate(A: StationFeatures, B: StationFeatures, s: DisplacementSettings, workers: int) -> DisplacementResult:
    t_all = time.perf_counter()
    secs: dict[str, float] = {}
    T_site_A = A.station.T_site_rover()
    pose = B.station.info.rover_pose
    T_prior = pose.T_site_rover()
    pos_sig = pose.position_sigma_m if pose.position_sigma_m is not None else 1.0
    hd_sig = pose.heading_sigma_deg if pose.heading_sigma_deg is not None else 5.0
    att_sig = pose.attitude_sigma_deg if pose.attitude_sigma_deg is not None else 0.5
    prior_pose = Pose.of(*hpr_deg_from_T_site_rover(T_prior))
    trav = float(np.linalg.norm(T_prior[:2, 3] - T_site_A[:2, 3]))
    gates: list[Gate] = []
    pairs: list[PairUse] = []

    def result(estimate=None, cov=None, coarse=None, hint: str | None = None, **kw) -> DisplacementResult:
        failed = [g.name for g in gates if not g.passed]
        reason = None
        if failed:
            reason = "; ".join(g.text() for g in gates if not g.passed)
            reason = f"displacement {A.station.id} -> {B.station.id} refused: {reason}: {hint or _hint(failed)}"
        secs["total"] = time.perf_counter() - t_all
        return DisplacementResult(
            from_station=A.station.id, to_station=B.station.id, passed=not failed, failed_gates=failed, reason=reason,
            prior=prior_pose, prior_sigma=(pos_sig, hd_sig, att_sig), traverse_m=trav,
            estimate=None if estimate is None else Pose.of(*hpr_deg_from_T_site_rover(estimate)),
            cov6=None if cov is None else cov.tolist(),
            coarse=None if coarse is None else Pose.of(*hpr_deg_from_T_site_rover(coarse)),
            pairs=pairs, gates=gates, seconds={k: round(v, 2) for k, v in secs.items()}, **kw)

    # 1. pair selection by predicted shared ground ------------------------------------------
    t0 = time.perf_counter()
    sg = shared_ground(footprints(A, T_site_A, s), footprints(B, T_prior, s), s)
    secs["footprints"] = time.perf_counter() - t0
    best = max((g.shared_m2 for g in sg), default=0.0)
    gates.append(Gate.check("shared_ground_m2", best, s.min_shared_m2, "min", " m2"))
    if not gates[-1].passed:
        pairs.extend(PairUse(pair_from=g.pair_from, pair_to=g.pair_to, shared_m2=g.shared_m2, guided_m2=g.guided_m2,
                             status="below_min_shared") for g in sg if g.guided_m2 > 0)
        return result(hint="under the odometry prior no navcam pair of this station sees ground the previous station "
                           "imaged at a comparable range and angle; " + LOOK_BACK)

    # 2. coarse: descriptor matches without a window, 4-DoF RANSAC under the wide prior -----------
    t0 = time.perf_counter()
    sel = [g for g in sg if g.guided_m2 >= s.min_shared_m2]
    warm([(A, g.pair_from) for g in sel] + [(B, g.pair_to) for g in sel], workers)
    P, Q, SIG, LINK = [], [], [], []
    for g in sg:
        if g.guided_m2 < s.min_shared_m2:
            if g.guided_m2 > 0:
                pairs.append(PairUse(pair_from=g.pair_from, pair_to=g.pair_to, shared_m2=g.shared_m2, guided_m2=g.guided_m2,
                                     status="below_min_shared"))
            continue
        if time.perf_counter() - t_all > s.time_budget_s:
            pairs.append(PairUse(pair_from=g.pair_from, pair_to=g.pair_to, shared_m2=g.shared_m2, guided_m2=g.guided_m2,
                                 status="over_time_budget"))
            continue
        blind = g.shared_m2 >= s.min_shared_m2  # matchable without a window
        pairs.append(PairUse(pair_from=g.pair_from, pair_to=g.pair_to, shared_m2=g.shared_m2, guided_m2=g.guided_m2,
                             status="matched" if blind else "guided"))
        if not blind:
            continue
        fa, fb = A.pair(g.pair_from), B.pair(g.pair_to)
        m = match(fa.feats, fb.feats, ratio=s.coarse_ratio, mutual=True, approximate=True)
        pairs[-1].coarse_matches = len(m)
        P.append(fb.p_rover[m[:, 1]])
        Q.append(_site(T_site_A, fa.p_rover[m[:, 0]]))
        SIG.append(np.hypot(fa.sigma_m[m[:, 0]], fb.sigma_m[m[:, 1]]))
        LINK.append(np.full(len(m), len(pairs) - 1))
    used = [k for k, pu in enumerate(pairs) if pu.status in ("matched", "guided")]
    P, Q, SIG, LINK = (np.concatenate(a) if a else np.zeros((0, 3)) for a in (P, Q, SIG, LINK))
    LINK = LINK.astype(int)
    # the wide prior: a claimed sigma too small must not hide the true motion (the prior gate judges that)
    prior = MotionPrior(np.deg2rad(prior_pose.heading_deg), np.deg2rad(prior_pose.pitch_deg), np.deg2rad(prior_pose.roll_deg),
                        T_prior[:3, 3], np.deg2rad(max(s.coarse_prior_k * hd_sig, 10.0)),
                        max(s.coarse_prior_k * pos_sig, 0.25 * trav) + 0.5)
    T_c, inl = ransac_4dof(P, Q, SIG, prior, s.ransac_iters, s.inlier_k, np.random.default_rng(s.seed))
    if T_c is not None:
        T_c, inl = refine_rigid(T_c, P, Q, SIG, s.inlier_k)
    cal = s.calibration
    kp_px = s.sigma_px * s.feature_downscale
    floor_px = float(np.hypot(2 * kp_px, B.cam.fx_px * np.deg2rad(np.hypot(cal.joint_deg, cal.camera_mount_deg)) * 2))
    if int(inl.sum()) < s.min_coarse_inliers and used:
        # too few blind matches agree: match every selected pair of pairs inside windows of the odometry prior
        # itself (its stated sigmas; along a traverse the previous corrected pose and the drive's odometry), the
        # same RANSAC under the same wide prior on those candidates; kept when more of them agree
        C_prior = np.diag([np.deg2rad(att_sig) ** 2] * 2 + [np.deg2rad(hd_sig) ** 2] + [pos_sig**2] * 3)
        lk, pB, qA, _, _ = _guided_links(A, B, pairs, used, T_site_A, T_prior, C_prior, floor_px, kp_px, s)
        if len(lk) >= s.min_coarse_inliers:
            SIG2 = np.array([np.hypot(A.pair(pairs[k].pair_from).sigma_m[ia], B.pair(pairs[k].pair_to).sigma_m[ib])
                             for k, ia, ib in lk])
            T2, inl2 = ransac_4dof(pB, qA, SIG2, prior, s.ransac_iters, s.inlier_k, np.random.default_rng(s.seed))
            if T2 is not None:
                T2, inl2 = refine_rigid(T2, pB, qA, SIG2, s.inlier_k)
                if int(inl2.sum()) > int(inl.sum()):
                    T_c, inl, P, Q, SIG = T2, inl2, pB, qA, SIG2
                    LINK = np.array([k for k, _, _ in lk], int)
                    for k in used:  # the candidates per pair of pairs, now from the prior's windows
                        pairs[k].coarse_matches = int((LINK == k).sum())
    secs["coarse"] = time.perf_counter() - t0
    for k in used:
        pairs[k].coarse_inliers = int(inl[LINK == k].sum())
    gates.append(Gate.check("coarse_inliers", int(inl.sum()), s.min_coarse_inliers, "min"))
    if not gates[-1].passed:
        n_c = sum(1 for k in used if pairs[k].status == "matched")
        return result(coarse=T_c, hint=f"of {len(P)} descriptor matches on {n_c} pairs of pairs, too few agree "
                                       "on one motion within the odometry prior")
    cov_c = rigid_covariance(T_c, P[inl], Q[inl], SIG[inl])

    # 3. guided matching in windows from the coarse estimate ---------------------------------
    t0 = time.perf_counter()
    links, pB, qA, covB, covA = _guided_links(A, B, pairs, used, T_site_A, T_c, cov_c, floor_px, kp_px, s)
    n_match = len(links)
    if n_match >= 3:
        T_g, inl_g = refine_rigid_cov(T_c, pB, qA, covB, covA, s.inlier_k)
    else:
        T_g, inl_g = T_c, np.zeros(n_match, bool)
    secs["guided"] = time.perf_counter() - t0
    idx = np.flatnonzero(inl_g)
    if len(idx) > s.max_ba_points:
        idx = np.sort(np.random.default_rng(s.seed).choice(idx, s.max_ba_points, replace=False))
    if len(idx) < 6:
        gates.append(Gate.check("inliers", len(idx), s.min_inliers, "min"))
        return result(coarse=T_c, matches=n_match, hint="the guided matches do not agree with the coarse estimate")

    # 3b. cross-station refinement: each B keypoint moved onto A's spot (A's patch through the ground's affine) ----
    moved: dict[int, np.ndarray] = {}
    refine_kw = {}
    if s.cross_refine:
        t0 = time.perf_counter()
        X = qA[idx]
        lk = [(pairs[links[i][0]].pair_from, links[i][1], pairs[links[i][0]].pair_to, links[i][2]) for i in idx]
        ref = refine_links(A, B, lk, X, T_site_A, T_g, station_normals(A, X, T_site_A), min_ncc=s.refine_min_ncc)
        ok = np.all(np.isfinite(ref.uvd), axis=1)
        moved = {int(i): ref.uvd[j] for j, i in enumerate(idx) if ok[j]}
        refine_kw = {"refined": int(ok.sum()), "refine_dropped": int((~ok).sum()),
                     "refine_moved_px": round(float(np.median(ref.moved_px[ok])), 3) if ok.any() else None}
        idx = idx[ok]
        secs["refine"] = time.perf_counter() - t0
        if len(idx) < 6:
            gates.append(Gate.check("inliers", len(idx), s.min_inliers, "min"))
            return result(coarse=T_c, matches=n_match, hint="the guided matches' patches do not correlate across the "
                                                            "stations", **refine_kw)

    # 4. bundle adjustment with the calibration as nuisance --------------------------------------
    t0 = time.perf_counter()
    cams: list[PairCam] = []
    cam_of: dict[tuple[str, str], int] = {}
    obs_a: dict[int, tuple[list, list]] = {}
    obs_b: dict[int, tuple[list, list]] = {}
    frame = A.cam.frame

    def cam_index(role, st, pid):
        key = (role, pid)
        if key not in cam_of:
            p = st.station.pair(pid)
            cam_of[key] = len(cams)
            cams.append(PairCam.of(role, pid, st.model, frame, p.yaw_deg, p.pitch_deg))
        return cam_of[key]

    for j, i in enumerate(idx):
        k, ia, ib = links[i]
        for d, role, st, pid, kp in ((obs_a, "from", A, pairs[k].pair_from, ia), (obs_b, "to", B, pairs[k].pair_to, ib)):
            f = st.pair(pid)
            u, p, sc = d.setdefault(cam_index(role, st, pid), ([], [], []))
            u.append(moved[int(i)] if role == "to" and int(i) in moved else f.rect_uvd[kp])
            p.append(j)
            sc.append(f.feats.keypoints[kp, 2])
    # a keypoint's u, v sigma grows with its SIFT scale: relative to the median scale, within [1/2, 4]
    ref = float(np.median([x for d in (obs_a, obs_b) for *_, sc in d.values() for x in sc])) if s.scale_weighted else 1.0
    obs = [Obs(c, np.array(u), np.array(p), np.clip(np.array(sc) / ref, 0.5, 4.0) if s.scale_weighted else None)
           for d in (obs_a, obs_b) for c, (u, p, sc) in d.items()]
    rects = {role: Rect(st.rect.R1, st.rect.f_px, st.rect.cx_px, st.rect.cy_px, st.rect.baseline_m,
                        np.asarray(st.rect.origin_left_m, float)) for role, st in (("from", A), ("to", B))}
    att = (pose.pitch_deg, pose.roll_deg, att_sig) if att_sig > 0 else None
    T_mast = A.model.T_rover("mast_base")
    ba = bundle_adjust(T_g, qA[idx], cams, obs, T_site_A, rects, T_mast, s, att)
    sig_obs = None
    for _ in range(3):  # observation sigmas from the residuals; drop points beyond reject_k of them; solve again
        sig_obs = robust_sigmas(ba)
        w = 1.0 / np.array(sig_obs)
        norm = np.zeros(len(idx))
        for o, r in zip(obs, ba.obs_res):
            np.maximum.at(norm, o.point, np.abs(r * w).max(axis=1))
        bad = norm > s.reject_k
        if (~bad).sum() < 6:
            break
        keep = np.flatnonzero(~bad)
        remap = -np.ones(len(idx), int)
        remap[keep] = np.arange(len(keep))
        obs = [o.select(~bad[o.point], remap) for o in obs]
        obs = [o for o in obs if len(o.point)]
        ba = bundle_adjust(ba.T_site_rover, ba.X[keep], cams, obs, T_site_A, rects, T_mast, s, att, sig_obs)
        idx = idx[keep]
        if not bad.any():
            break
    secs["bundle"] = time.perf_counter() - t0
    for k in used:
        pairs[k].inliers = int(sum(1 for i in idx if links[i][0] == k))

    # 5. gates -------------------------------------------------------------------------
    T, cov = ba.T_site_rover, ba.cov6
    pos, hpr = hpr_deg_from_T_site_rover(T)
    trav = float(np.linalg.norm(pos[:2] - T_site_A[:2, 3]))
    b_span, r_span = _spreads(ba.X, T, A.model.T_rover("mast_yaw")[:3, 3])
    sig_h = float(np.rad2deg(np.sqrt(cov[2, 2])))
    sig_p = float(np.sqrt(np.trace(cov[3:, 3:])))
    d_pos = float(np.linalg.norm(pos - prior_pose.position_ned_m))
    d_head = float(abs((hpr[0] - prior_pose.heading_deg + 180) % 360 - 180))
    d_att = float(max(abs(hpr[1] - prior_pose.pitch_deg), abs(hpr[2] - prior_pose.roll_deg)))
    gates += [
        Gate.check("inliers", len(idx), s.min_inliers, "min"),
        Gate.check("bearing_spread_deg", b_span, s.min_bearing_spread_deg, "min", " deg"),
        Gate.check("range_spread_m", r_span, s.min_range_spread_m, "min", " m"),
        Gate.check("sigma_heading_deg", sig_h, s.max_sigma_heading_deg, "max", " deg"),
        Gate.check("sigma_position_m", sig_p, s.max_sigma_position_frac * max(trav, 1.0), "max", " m"),
        Gate.check("rms_px", ba.rms_px, s.max_rms_px, "max", " px"),
        Gate.check("prior_position_m", d_pos, s.prior_k * pos_sig + 0.05, "max", " m"),
        Gate.check("prior_heading_deg", d_head, s.prior_k * hd_sig + 0.05, "max", " deg"),
        Gate.check("prior_attitude_deg", d_att, s.prior_k * att_sig + 0.2, "max", " deg"),
    ]
    cal = {k: np.atleast_1d(v).ravel().round(6).tolist() for k, v in ba.nuisance.items()}
    return result(estimate=T, cov=cov, coarse=T_c, matches=n_match, inliers=len(idx), rms_px=ba.rms_px, calibration=cal,
                  observation_sigmas_px=tuple(sig_obs) if sig_obs else None, **refine_kw)
