"""Estimate station B's pose in ``site`` from features shared with station A.

1. Overlap: A's stereo points of each pair, moved into B's cameras with the
   odometry prior, tell which (A pair, B pair) views share ground.
2. Matching restricted by the prior: each A keypoint's 3-D point predicts where
   it appears in B's image; only B keypoints within the prior's 3-sigma pixel
   radius compete (ratio test among them, one A keypoint per B keypoint).
3. Metric 3-D from both stations' stereo: a 3-point RANSAC on 3-D-3-D
   correspondences with range-aware tolerances (sigma grows as z^2).
4. A small bundle adjustment: B's 6-DoF pose and the shared points, with each
   point observed by A's and B's stereo as rectified (u, v, disparity); A's
   pose is the site frame's definition.  Its inverse normal matrix gives the
   pose covariance.
5. Gates: inlier count, spatial spread, agreement with the prior.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import lil_matrix
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from pipeline.frames import hpr_deg_from_T_site_rover, invert_T, make_T
from pipeline.errors import TargetRefused

from .features3d import PairFeatures, StationFeatures


@dataclass
class DisplacementSettings:
    min_overlap: float = 0.08
    max_pairs: int = 4
    ratio: float = 0.85
    max_radius_px: float = 600.0
    min_inliers: int = 40
    min_spread_m: float = 0.2
    max_sigma_heading_deg: float = 0.1
    max_sigma_position_frac: float = 0.005  # of the traverse
    ransac_iters: int = 800
    sigma_px: float = 0.5
    sigma_disp_px: float = 0.3
    prior_k: float = 3.0
    seed: int = 0


@dataclass
class Displacement:
    T_site_rover: np.ndarray
    position_ned_m: np.ndarray
    hpr_deg: np.ndarray
    cov6: np.ndarray  # [rotation vector (rad) in site, translation (m)]
    inliers: int
    matches: int
    pairs: list[tuple[str, str, int]]
    rms_px: float
    spread_m: float
    prior_position_ned_m: np.ndarray
    prior_hpr_deg: np.ndarray
    gates: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        sp = np.sqrt(np.diag(self.cov6))
        return {"position_ned_m": self.position_ned_m.tolist(), "heading_deg": float(self.hpr_deg[0]),
                "pitch_deg": float(self.hpr_deg[1]), "roll_deg": float(self.hpr_deg[2]),
                "sigma_position_m": sp[3:].tolist(), "sigma_rotation_deg": np.rad2deg(sp[:3]).tolist(),
                "cov6": self.cov6.tolist(), "inliers": self.inliers, "matches": self.matches,
                "pairs": [list(p) for p in self.pairs], "rms_px": self.rms_px, "spread_m": self.spread_m,
                "correction_m": (self.position_ned_m - self.prior_position_ned_m).tolist(),
                "heading_correction_deg": float(self.hpr_deg[0] - self.prior_hpr_deg[0]), "gates": self.gates}


def _project(cam, p_cam):
    front = p_cam[:, 2] > 0.3
    uv = np.full((p_cam.shape[0], 2), -1e9)
    uv[front] = cam.project(p_cam[front])
    return uv, front & cam.in_image(uv, 10.0)


def overlaps(A: StationFeatures, B: StationFeatures, T_site_A, T_site_B_prior, n_sample: int = 3000):
    """(A pair, B pair, fraction of A's points that fall in B's image) with the prior, best first."""
    from pipeline.products import disparity_px, load_disparity16
    from pipeline.stereo_geometry import pixel_rays, triangulate

    rect = A.rect
    rays = pixel_rays(rect)
    out = []
    T_B_site = invert_T(T_site_B_prior)
    rng = np.random.default_rng(0)
    for pa in A.station.navcam.pairs:
        disp = disparity_px(load_disparity16(A.ws, pa.id))
        pts, *_ = triangulate(rect, disp, rays, 0.25, 15.0)
        if len(pts) == 0:
            continue
        pts = pts[rng.choice(len(pts), min(n_sample, len(pts)), replace=False)]
        T = T_site_A @ A.model.T_rover(A.cam.frame, pa.yaw_deg, pa.pitch_deg)
        p_site = pts @ T[:3, :3].T + T[:3, 3]
        for pb in B.station.navcam.pairs:
            Tc = invert_T(B.model.T_rover(B.cam.frame, pb.yaw_deg, pb.pitch_deg)) @ T_B_site
            _, ok = _project(B.cam, p_site @ Tc[:3, :3].T + Tc[:3, 3])
            out.append((pa.id, pb.id, float(ok.mean())))
    return sorted(out, key=lambda r: -r[2])


def match_with_prior(fa: PairFeatures, fb: PairFeatures, T_site_A, T_site_B_prior, cam_b, pos_sigma_m: float,
                     heading_sigma_deg: float, s: DisplacementSettings):
    """Indices (ia, ib) of matches where each candidate lies inside the prior's pixel window."""
    p_site = fa.p_rover @ T_site_A[:3, :3].T + T_site_A[:3, 3]
    Tc = invert_T(fb.T_rover_cam) @ invert_T(T_site_B_prior)
    pc = p_site @ Tc[:3, :3].T + Tc[:3, 3]
    uv, ok = _project(cam_b, pc)
    dist = np.linalg.norm(pc, axis=1)
    radius = np.minimum(s.prior_k * cam_b.fx_px * (pos_sigma_m / np.maximum(dist, 0.5) + np.deg2rad(heading_sigma_deg)) + 20.0,
                        s.max_radius_px)
    tree = cKDTree(fb.feats.xy)
    best: dict[int, tuple[float, int]] = {}
    for ia in np.flatnonzero(ok):
        cand = tree.query_ball_point(uv[ia], radius[ia])
        if len(cand) < 1:
            continue
        d = np.linalg.norm(fb.feats.descriptors[cand] - fa.feats.descriptors[ia], axis=1)
        o = np.argsort(d)
        if len(cand) > 1 and d[o[0]] >= s.ratio * d[o[1]]:
            continue
        ib = cand[o[0]]
        if ib not in best or d[o[0]] < best[ib][0]:
            best[ib] = (float(d[o[0]]), int(ia))
    if not best:
        return np.zeros((0, 2), int)
    return np.array([[ia, ib] for ib, (_, ia) in best.items()], int)


def kabsch(P: np.ndarray, Q: np.ndarray, w: np.ndarray | None = None) -> np.ndarray:
    """T (4x4) minimising sum w |T P - Q|^2 (P, Q: (N, 3))."""
    w = np.ones(len(P)) if w is None else w
    w = w / w.sum()
    mp, mq = w @ P, w @ Q
    H = ((P - mp) * w[:, None]).T @ (Q - mq)
    U, _, Vt = np.linalg.svd(H)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    return make_T(R, mq - R @ mp)


def ransac_3d(pB: np.ndarray, pA: np.ndarray, sig: np.ndarray, s: DisplacementSettings):
    """Robust T_site_B mapping B-rover points onto A's site points; returns (T, inlier mask)."""
    rng = np.random.default_rng(s.seed)
    n = len(pA)
    best = (None, np.zeros(n, bool))
    if n < 3:
        return best
    tol = 3.0 * sig + 0.01
    for _ in range(s.ransac_iters):
        idx = rng.choice(n, 3, replace=False)
        if np.linalg.norm(np.cross(pA[idx[1]] - pA[idx[0]], pA[idx[2]] - pA[idx[0]])) < 0.05:
            continue
        T = kabsch(pB[idx], pA[idx])
        r = np.linalg.norm(pB @ T[:3, :3].T + T[:3, 3] - pA, axis=1)
        inl = r < tol
        if inl.sum() > best[1].sum():
            best = (T, inl)
    if best[0] is None:
        return best
    T, inl = best
    for _ in range(3):  # re-fit on the inliers with range-aware weights, re-classify
        T = kabsch(pB[inl], pA[inl], 1.0 / sig[inl] ** 2)
        inl = np.linalg.norm(pB @ T[:3, :3].T + T[:3, 3] - pA, axis=1) < tol
    return T, inl


def _rect_obs(X_cam_left: np.ndarray, R1: np.ndarray, rect) -> np.ndarray:
    pr = X_cam_left @ R1.T
    z = pr[:, 2]
    return np.column_stack([rect.f_px * pr[:, 0] / z + rect.cx_px, rect.f_px * pr[:, 1] / z + rect.cy_px,
                            rect.f_px * rect.baseline_m / z])


def bundle_adjust(T0: np.ndarray, obsA: list, obsB: list, XA: np.ndarray, s: DisplacementSettings, rectA, rectB,
                  attitude_prior: tuple[float, float, float] | None = None):
    """Refine T_site_B and the shared points; obs* = [(T_cam_frame (4x4), R1, uvd (N, 3), index of point)].

    ``attitude_prior`` = (pitch_deg, roll_deg, sigma_deg) from the IMU adds two prior residuals.
    """
    n = len(XA)
    rv0 = Rotation.from_matrix(T0[:3, :3]).as_rotvec()
    x0 = np.concatenate([rv0, T0[:3, 3], XA.ravel()])
    w = np.array([1 / s.sigma_px, 1 / s.sigma_px, 1 / s.sigma_disp_px])

    def unpack(x):
        T = make_T(Rotation.from_rotvec(x[:3]).as_matrix(), x[3:6])
        return T, x[6:].reshape(n, 3)

    def res(x):
        T, X = unpack(x)
        out = []
        for T_cam_site, R1, uvd, idx in obsA:
            Xc = X[idx] @ T_cam_site[:3, :3].T + T_cam_site[:3, 3]
            out.append(((_rect_obs(Xc, R1, rectA) - uvd) * w).ravel())
        T_B_site = invert_T(T)
        for T_cam_rover, R1, uvd, idx in obsB:
            Tc = T_cam_rover @ T_B_site
            Xc = X[idx] @ Tc[:3, :3].T + Tc[:3, 3]
            out.append(((_rect_obs(Xc, R1, rectB) - uvd) * w).ravel())
        if attitude_prior is not None:
            _, hpr = hpr_deg_from_T_site_rover(T)
            out.append(np.array([hpr[1] - attitude_prior[0], hpr[2] - attitude_prior[1]]) / attitude_prior[2])
        return np.concatenate(out)

    m = sum(3 * len(o[3]) for o in obsA + obsB) + (2 if attitude_prior is not None else 0)
    J = lil_matrix((m, 6 + 3 * n), dtype=int)
    if attitude_prior is not None:
        J[m - 2:m, 0:3] = 1
    row = 0
    for o in obsA:
        for k, i in enumerate(o[3]):
            J[row + 3 * k:row + 3 * k + 3, 6 + 3 * i:9 + 3 * i] = 1
        row += 3 * len(o[3])
    for o in obsB:
        for k, i in enumerate(o[3]):
            J[row + 3 * k:row + 3 * k + 3, 0:6] = 1
            J[row + 3 * k:row + 3 * k + 3, 6 + 3 * i:9 + 3 * i] = 1
        row += 3 * len(o[3])
    sol = least_squares(res, x0, jac_sparsity=J, method="trf", loss="huber", f_scale=2.0, x_scale="jac", max_nfev=60)
    T, X = unpack(sol.x)
    r = sol.fun[: len(sol.fun) - (2 if attitude_prior is not None else 0)].reshape(-1, 3)
    Jd = sol.jac.toarray() if hasattr(sol.jac, "toarray") else sol.jac
    dof = max(1, len(sol.fun) - len(sol.x))
    s2 = max(1.0, float(np.sum(sol.fun**2)) / dof)
    # pose covariance: Schur complement of the points in J^T J
    H = Jd.T @ Jd
    Hpp, Hpx, Hxx = H[:6, :6], H[:6, 6:], H[6:, 6:]
    Hxx_inv = np.zeros_like(Hxx)
    for i in range(n):  # block-diagonal in the points
        b = slice(3 * i, 3 * i + 3)
        Hxx_inv[b, b] = np.linalg.pinv(Hxx[b, b])
    S = Hpp - Hpx @ Hxx_inv @ Hpx.T
    cov = np.linalg.pinv(S) * s2
    rms_px = float(np.sqrt(np.mean((r[:, :2] / w[:2]) ** 2)))
    return T, X, cov, rms_px


def estimate(A: StationFeatures, B: StationFeatures, s: DisplacementSettings | None = None) -> Displacement:
    """B's corrected pose in site (A's telemetry defines site).  Raises TargetRefused on a failed gate."""
    s = s or DisplacementSettings()
    T_site_A = A.station.T_site_rover()
    pose = B.station.info.rover_pose
    T_prior = pose.T_site_rover()
    pos_sig = pose.position_sigma_m if pose.position_sigma_m is not None else 1.0
    hd_sig = pose.heading_sigma_deg if pose.heading_sigma_deg is not None else 5.0
    att_sig = pose.attitude_sigma_deg if pose.attitude_sigma_deg is not None else 0.5
    ov = [o for o in overlaps(A, B, T_site_A, T_prior) if o[2] >= s.min_overlap][: s.max_pairs]
    if not ov:
        raise TargetRefused("displacement", "overlap", "no navcam pair of the two stations overlaps under the odometry "
                            f"prior (best overlap {max([o[2] for o in overlaps(A, B, T_site_A, T_prior)] or [0]):.0%})")
    pA, pB, sig, used, links = [], [], [], [], []
    for pa, pb, frac in ov:
        fa, fb = A.pair(pa), B.pair(pb)
        m = match_with_prior(fa, fb, T_site_A, T_prior, B.cam, pos_sig, hd_sig, s)
        used.append((pa, pb, int(len(m))))
        if len(m) == 0:
            continue
        pA.append(fa.p_rover[m[:, 0]] @ T_site_A[:3, :3].T + T_site_A[:3, 3])
        pB.append(fb.p_rover[m[:, 1]])
        sig.append(np.hypot(fa.sigma_m[m[:, 0]], fb.sigma_m[m[:, 1]]))
        links += [(fa, fb, ia, ib) for ia, ib in m]
    n_match = sum(u[2] for u in used)
    if n_match < s.min_inliers:
        raise TargetRefused("displacement", "matches", f"only {n_match} prior-consistent SIFT matches between the stations "
                            f"(pairs {[u[:2] for u in used]}); at least {s.min_inliers} are needed")
    pA, pB, sig = np.concatenate(pA), np.concatenate(pB), np.concatenate(sig)
    T0, inl = ransac_3d(pB, pA, sig, s)
    if T0 is None or inl.sum() < s.min_inliers:
        raise TargetRefused("displacement", "inliers", f"{int(inl.sum())} of {n_match} matches agree on one rigid motion; "
                            f"at least {s.min_inliers} are needed")
    idx = np.flatnonzero(inl)
    # observations for the bundle adjustment
    obsA: dict[str, list] = {}
    obsB: dict[str, list] = {}
    for k, i in enumerate(idx):
        fa, fb, ia, ib = links[i]
        obsA.setdefault(fa.pair, [invert_T(T_site_A @ fa.T_rover_cam), fa.R1, [], []])
        obsA[fa.pair][2].append(fa.rect_uvd[ia])
        obsA[fa.pair][3].append(k)
        obsB.setdefault(fb.pair, [invert_T(fb.T_rover_cam), fb.R1, [], []])
        obsB[fb.pair][2].append(fb.rect_uvd[ib])
        obsB[fb.pair][3].append(k)
    pack = lambda d: [(a, b, np.array(c), np.array(e)) for a, b, c, e in d.values()]  # noqa: E731
    T, X, cov, rms = bundle_adjust(T0, pack(obsA), pack(obsB), pA[idx], s, A.rect, B.rect,
                                   (pose.pitch_deg, pose.roll_deg, att_sig) if att_sig > 0 else None)
    ev = np.sort(np.linalg.eigvalsh(np.cov(X.T)))[::-1]
    spread = float(np.sqrt(ev[1]))
    pos, hpr = hpr_deg_from_T_site_rover(T)
    ppos, phpr = hpr_deg_from_T_site_rover(T_prior)
    d_pos = float(np.linalg.norm(pos - ppos))
    d_head = float(abs((hpr[0] - phpr[0] + 180) % 360 - 180))
    d_att = float(max(abs(hpr[1] - phpr[1]), abs(hpr[2] - phpr[2])))
    sd = np.sqrt(np.diag(cov))
    trav = float(np.linalg.norm(pos[:2] - T_site_A[:2, 3]))
    sig_h = float(np.rad2deg(sd[2]))  # rotation about site Z (down) = heading
    sig_p = float(np.linalg.norm(sd[3:]))
    gates = {
        "sigma_heading_deg": {"value": sig_h, "max": s.max_sigma_heading_deg, "passed": sig_h <= s.max_sigma_heading_deg},
        "sigma_position_m": {"value": sig_p, "max": s.max_sigma_position_frac * trav,
                             "passed": sig_p <= s.max_sigma_position_frac * trav},
        "inliers": {"value": int(len(idx)), "min": s.min_inliers, "passed": len(idx) >= s.min_inliers},
        "spread_m": {"value": spread, "min": s.min_spread_m, "passed": spread >= s.min_spread_m},
        "prior_position_m": {"value": d_pos, "max": s.prior_k * pos_sig + 0.05, "passed": d_pos <= s.prior_k * pos_sig + 0.05},
        "prior_heading_deg": {"value": d_head, "max": s.prior_k * hd_sig, "passed": d_head <= s.prior_k * hd_sig},
        "prior_attitude_deg": {"value": d_att, "max": s.prior_k * att_sig + 0.2, "passed": d_att <= s.prior_k * att_sig + 0.2},
    }
    res = Displacement(T, pos, hpr, cov, int(len(idx)), n_match, used, rms, spread, ppos, phpr, gates)
    failed = [k for k, g in gates.items() if not g["passed"]]
    if failed:
        k = failed[0]
        g = gates[k]
        lim = g.get("min", g.get("max"))
        raise TargetRefused("displacement", k, f"gate {k} failed: {g['value']:.3g} vs {'min' if 'min' in g else 'max'} "
                            f"{lim:.3g} (the images disagree with the odometry prior or are too few)")
    return res
