"""A small bundle adjustment of the new station's pose, with the calibration the images cannot see.

Unknowns: the new station's pose (left rotation ``d`` in site axes and the
translation ``t`` of ``T_site_rover``), every shared point ``X`` (site), and the
nuisance calibration, each with a zero-mean prior of its known 1-sigma
(``Settings.displacement.calibration``): a rotation of the mast base in the
rover frame, of the pitch joint on the yaw joint and of the navcam head on the
pitch joint (rotation and translation each; all common to the two stations: one
rover), the stereo disparity bias, the mast's yaw and pitch zero
offsets (common) and each pair's yaw and pitch encoder error.  Observations: each point in the rectified left image of one pair
of each station, as (u, v, disparity) px, u and v weighted by the keypoint's scale (``Obs.uv_scale``).  The previous station's pose defines
the site frame.  The pose covariance is the pose block of the inverse normal
matrix with the points eliminated (Schur complement) and the nuisance
marginalised, scaled by the reduced chi-square when that exceeds 1.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from pipeline.geometry.frames import hpr_deg_from_T_site_rover, invert_T, make_T
from pipeline.inputs.settings import DisplacementSettings


@dataclass
class Rect:
    """A station's rectified left camera: p_rect = R1 (p_left - origin_m); u = f x/z + cx; disparity = f B / z."""

    R1: np.ndarray
    f_px: float
    cx_px: float
    cy_px: float
    baseline_m: float
    origin_m: np.ndarray = field(default_factory=lambda: np.zeros(3))


@dataclass
class PairCam:
    """One pair's left camera: ``T_rover_cam`` at the recorded angles and its twists per radian of yaw and pitch."""

    station: str  # "from" (pose fixed: the site) or "to" (pose estimated)
    pair: str
    T_rover_cam: np.ndarray
    twist_yaw: np.ndarray  # (6,) rotation, translation in the camera frame
    twist_pitch: np.ndarray
    T_rover_head: np.ndarray  # the yaw joint's frame at the pair's yaw (where the pitch joint is mounted)

    @classmethod
    def of(cls, station: str, pair: str, model, frame: str, yaw_deg: float, pitch_deg: float) -> "PairCam":
        T0 = model.T_rover(frame, yaw_deg, pitch_deg)
        eps = 1e-3
        tw = []
        for dy, dp in ((eps, 0.0), (0.0, eps)):
            D = invert_T(T0) @ model.T_rover(frame, yaw_deg + dy, pitch_deg + dp)
            tw.append(np.concatenate([Rotation.from_matrix(D[:3, :3]).as_rotvec(), D[:3, 3]]) / np.deg2rad(eps))
        return cls(station, pair, T0, tw[0], tw[1], model.T_rover("mast_yaw", yaw_deg, pitch_deg))


@dataclass
class Obs:
    cam: int  # index into the PairCam list
    uvd: np.ndarray  # (n, 3) rectified u, v (px), disparity (px)
    point: np.ndarray  # (n,) indices of the points
    #: (n,) each keypoint's u, v sigma relative to the adjustment's (its SIFT scale over a reference scale:
    #: a keypoint's position error grows with its scale); None: all 1
    uv_scale: np.ndarray | None = None

    def weights(self, w: np.ndarray) -> np.ndarray:
        """(n, 3) weights of the residual rows: ``w`` (u, v, disparity) with u, v divided by ``uv_scale``."""
        if self.uv_scale is None:
            return np.broadcast_to(w, self.uvd.shape)
        return w[None, :] / np.column_stack([self.uv_scale, self.uv_scale, np.ones(len(self.uv_scale))])

    def select(self, keep: np.ndarray, remap: np.ndarray) -> "Obs":
        """The observations ``keep`` (bool, n), their points renumbered by ``remap``."""
        return Obs(self.cam, self.uvd[keep], remap[self.point[keep]],
                   None if self.uv_scale is None else self.uv_scale[keep])


@dataclass
class BundleResult:
    T_site_rover: np.ndarray
    X: np.ndarray
    cov6: np.ndarray  # [left rotation (rad), translation (m)]
    rms_px: float
    chi2_dof: float
    nuisance: dict[str, np.ndarray]
    point_norm_res: np.ndarray  # (n,) largest normalised residual of each point
    obs_res: list[np.ndarray]  # per observation group: (n, 3) residuals u, v, disparity (px; u, v over uv_scale)


def _se3(tw: np.ndarray) -> np.ndarray:
    return make_T(Rotation.from_rotvec(tw[:3]).as_matrix(), tw[3:])


def nuisance_sigmas(cal, n_cams: int) -> np.ndarray:
    """1-sigma of the nuisance vector: mast mount, head mount, camera mount (rotation rad, then translation m,
    each), disparity bias (px), yaw/pitch zero offsets (rad), disparity scale error (1), then per camera the yaw and pitch encoder errors
    (rad) and the pair's own disparity bias (px: stereo error correlated over the pair, the DEM error)."""
    mount = []
    for deg in (cal.mast_mount_deg, cal.head_mount_deg, cal.camera_mount_deg):
        mount += [np.full(3, np.deg2rad(deg)), np.full(3, cal.mount_xyz_m)]
    per_cam = np.tile([np.deg2rad(cal.joint_deg), np.deg2rad(cal.joint_deg), cal.pair_disparity_bias_px], n_cams)
    return np.concatenate(mount + [[cal.disparity_bias_px], np.full(2, np.deg2rad(cal.zero_offset_deg)),
                                   [cal.disparity_scale], per_cam])


def _summing(idx: np.ndarray, n: int):
    """A function of values (M, ...) giving their sums (n, ...) by ``idx`` (M,): ``np.add.at(zeros, idx, v)``, the
    same additions in the same order (each sum from 0 over its rows in row order; to the bit), one vectorised
    addition per row rank (a point's rows: a few) instead of add.at's element by element."""
    order = np.argsort(idx, kind="stable")
    si = idx[order]
    start = np.flatnonzero(np.r_[True, si[1:] != si[:-1]]) if len(si) else np.zeros(0, int)
    rank = np.arange(len(si)) - np.repeat(start, np.diff(np.r_[start, len(si)]))
    steps = [(si[rank == k], order[rank == k]) for k in range(int(rank.max()) + 1 if len(si) else 0)]

    def add(v: np.ndarray) -> np.ndarray:
        out = np.zeros((n,) + v.shape[1:])
        for pts, rows in steps:
            out[pts] += v[rows]
        return out

    return add


class BundleProblem:
    """The adjustment's model: parameters x = [d (3), t (3), nuisance (see nuisance_sigmas), points (3 n)]."""

    N_COMMON = 22  # nuisance entries before the per-camera ones
    N_CAM = 3  # per camera: yaw, pitch, disparity bias

    def __init__(self, T0: np.ndarray, cams: list[PairCam], obs: list[Obs], T_site_from: np.ndarray, rects: dict[str, Rect],
                 T_rover_mast: np.ndarray, s: DisplacementSettings, attitude_prior: tuple[float, float, float] | None,
                 sigmas: tuple[float, float, float] | None = None):
        self.T0, self.cams, self.obs, self.T_site_from, self.rects = T0, cams, obs, T_site_from, rects
        self.T_rover_mast, self.T_mast_rover = T_rover_mast, invert_T(T_rover_mast)
        self.attitude_prior = attitude_prior
        self.n = 1 + max(int(o.point.max()) for o in obs)
        self.sig_nui = np.maximum(nuisance_sigmas(s.calibration, len(cams)), 1e-6)  # zero sigma: (all but) fixed
        self.K = 6 + len(self.sig_nui)
        self.w = 1.0 / np.array(sigmas if sigmas is not None else (s.sigma_px, s.sigma_px, s.sigma_disp_px))
        self.head_inv = [invert_T(pc.T_rover_head) for pc in cams]
        self.obs_w = [o.weights(self.w) for o in obs]

    # ------------------------------------------------------------------ parameters
    def unpack(self, x):
        T = make_T(Rotation.from_rotvec(x[:3]).as_matrix() @ self.T0[:3, :3], x[3:6])
        return T, x[6:self.K], x[self.K:].reshape(-1, 3)

    def pack(self, T: np.ndarray, nu: np.ndarray, X: np.ndarray) -> np.ndarray:
        d = Rotation.from_matrix(T[:3, :3] @ self.T0[:3, :3].T).as_rotvec()
        return np.concatenate([d, T[:3, 3], nu, X.ravel()])

    def camera_poses(self, T: np.ndarray, nu: np.ndarray) -> list[np.ndarray]:
        """T_site_cam of every camera under pose ``T`` of the new station and nuisance ``nu``."""
        M = self.T_rover_mast @ _se3(nu[0:6]) @ self.T_mast_rover
        Hd, C = _se3(nu[6:12]), _se3(nu[12:18])
        out = []
        for c, pc in enumerate(self.cams):
            J = _se3(pc.twist_yaw * (nu[19] + nu[22 + 3 * c]) + pc.twist_pitch * (nu[20] + nu[23 + 3 * c]))
            H = pc.T_rover_head @ Hd @ self.head_inv[c]
            out.append((self.T_site_from if pc.station == "from" else T) @ M @ H @ pc.T_rover_cam @ J @ C)
        return out

    def predict(self, T_site_cam: np.ndarray, X: np.ndarray, rect: Rect, bias: float, scale: float = 0.0) -> np.ndarray:
        """Rectified (u, v, disparity) px of site points in a camera; disparity (1 + scale) f B / z + bias."""
        Tc = invert_T(T_site_cam)
        pr = (X @ Tc[:3, :3].T + Tc[:3, 3] - rect.origin_m) @ rect.R1.T
        z = pr[:, 2]
        return np.column_stack([rect.f_px * pr[:, 0] / z + rect.cx_px, rect.f_px * pr[:, 1] / z + rect.cy_px,
                                (1.0 + scale) * rect.f_px * rect.baseline_m / z + bias])

    def residuals(self, x: np.ndarray, priors: bool = True) -> np.ndarray:
        T, nu, X = self.unpack(x)
        poses = self.camera_poses(T, nu)
        out = [((self.predict(poses[o.cam], X[o.point], self.rects[self.cams[o.cam].station], nu[18] + nu[24 + 3 * o.cam],
                              nu[21]) - o.uvd) * wo).ravel() for o, wo in zip(self.obs, self.obs_w)]
        if priors:
            out.append(nu / self.sig_nui)
            if self.attitude_prior is not None:
                pitch, roll, sig = self.attitude_prior
                _, hpr = hpr_deg_from_T_site_rover(T)
                out.append(np.array([hpr[1] - pitch, hpr[2] - roll]) / sig)
        return np.concatenate(out)

    # ------------------------------------------------------------------ solve
    def row_points(self) -> np.ndarray:
        """For each residual row, the point it observes (-1 for the prior rows)."""
        rows = [np.repeat(o.point, 3) for o in self.obs]
        n_prior = len(self.sig_nui) + (2 if self.attitude_prior is not None else 0)
        return np.concatenate(rows + [np.full(n_prior, -1)])

    def jacobian(self, x: np.ndarray, r0: np.ndarray, rp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Forward-difference Jacobian: (rows, K) over pose and nuisance, and (rows, 3) over each row's own point.

        A row sees one point only, so all points move at once per coordinate: K + 3 evaluations.
        """
        K = self.K
        Jc = np.empty((len(r0), K))
        for c in range(K):
            h = 1e-7 * max(1.0, abs(x[c]))
            xp = x.copy()
            xp[c] += h
            Jc[:, c] = (self.residuals(xp) - r0) / h
        Jx = np.zeros((len(r0), 3))
        for k in range(3):
            h = 1e-7 * max(1.0, float(np.max(np.abs(x[K + k::3]))))
            xp = x.copy()
            xp[K + k::3] += h
            Jx[:, k] = (self.residuals(xp) - r0) / h
        Jx[rp < 0] = 0.0
        return Jc, Jx

    def normal_blocks(self, Jc, Jx, r, rp):
        """J^T J and J^T r in blocks: Hcc (K, K), Hxc (n, 3, K), Hxx (n, 3, 3), gc (K,), gx (n, 3)."""
        n, K = self.n, self.K
        m = np.flatnonzero(rp >= 0)
        add = _summing(rp[m], n)
        Hxc = add(Jx[m, :, None] * Jc[m, None, :])
        Hxx = add(Jx[m, :, None] * Jx[m, None, :])
        gx = add(Jx[m] * r[m, None])
        return Jc.T @ Jc, Hxc, Hxx, Jc.T @ r, gx

    def solve(self, X0: np.ndarray, max_iter: int = 20) -> BundleResult:
        """Levenberg-Marquardt on the normal equations with the points eliminated (Schur complement).

        Plain least squares (a robust loss only slows it far from the solution): outliers leave by rejection.
        """
        K, n = self.K, self.n
        x = self.pack(self.T0, np.zeros(len(self.sig_nui)), X0)
        rp = self.row_points()
        r = self.residuals(x)
        cost = float(r @ r)
        lam = 1e-4
        for _ in range(max_iter):
            Jc, Jx = self.jacobian(x, r, rp)
            Hcc, Hxc, Hxx, gc, gx = self.normal_blocks(Jc, Jx, r, rp)
            improved = False
            for _ in range(8):
                Dx = Hxx + lam * np.einsum("nii->ni", Hxx)[:, :, None] * np.eye(3) + 1e-12 * np.eye(3)
                inv = np.linalg.inv(Dx)
                S = Hcc + lam * np.diag(np.diag(Hcc)) - np.einsum("nak,nab,nbl->kl", Hxc, inv, Hxc)
                rhs = gc - np.einsum("nak,nab,nb->k", Hxc, inv, gx)
                dc = -np.linalg.solve(S, rhs)
                dX = -np.einsum("nab,nb->na", inv, gx + np.einsum("nak,k->na", Hxc, dc))
                xn = x + np.concatenate([dc, dX.ravel()])
                rn = self.residuals(xn)
                cn = float(rn @ rn)
                if cn < cost:
                    improved = True
                    break
                lam *= 10.0
            if not improved:
                break
            done = cost - cn < 1e-9 * cost
            x, r, cost = xn, rn, cn
            lam = max(lam / 10.0, 1e-9)
            if done:
                break
        T, nu, X = self.unpack(x)
        # covariance: Schur complement of the points in J^T J, then the pose block of its inverse
        Jc, Jx = self.jacobian(x, r, rp)
        Hcc, Hxc, Hxx, _, _ = self.normal_blocks(Jc, Jx, r, rp)
        Sc = Hcc - np.einsum("nak,nab,nbl->kl", Hxc, np.linalg.pinv(Hxx), Hxc)
        dof = max(1, len(r) - len(x))
        chi2_dof = cost / dof
        cov = np.linalg.pinv(Sc)[:6, :6] * max(1.0, chi2_dof)
        sol_x = x
        r = self.residuals(sol_x, priors=False).reshape(-1, 3)
        norm = np.zeros(n)
        k0, groups, px = 0, [], []
        for o, wo in zip(self.obs, self.obs_w):
            m = len(o.point)
            np.maximum.at(norm, o.point, np.abs(r[k0:k0 + m]).max(axis=1))
            groups.append(r[k0:k0 + m] / self.w)  # in px of a keypoint of the reference scale
            px.append(r[k0:k0 + m, :2] / wo[:, :2])  # in px
            k0 += m
        rms_px = float(np.sqrt(np.mean(np.concatenate(px) ** 2)))
        nuis = {"mast_mount_deg": np.rad2deg(nu[0:3]), "mast_mount_m": nu[3:6], "head_mount_deg": np.rad2deg(nu[6:9]),
                "head_mount_m": nu[9:12], "camera_mount_deg": np.rad2deg(nu[12:15]), "camera_mount_m": nu[15:18],
                "disparity_bias_px": nu[18:19], "zero_offsets_deg": np.rad2deg(nu[19:21]), "disparity_scale": nu[21:22],
                "joints_deg": np.rad2deg(nu[22:].reshape(-1, 3)[:, :2]), "pair_disparity_bias_px": nu[22:].reshape(-1, 3)[:, 2]}
        return BundleResult(T, X, cov, rms_px, chi2_dof, nuis, norm, groups)


def bundle_adjust(T0: np.ndarray, X0: np.ndarray, cams: list[PairCam], obs: list[Obs], T_site_from: np.ndarray,
                  rects: dict[str, Rect], T_rover_mast: np.ndarray, s: DisplacementSettings,
                  attitude_prior: tuple[float, float, float] | None,
                  sigmas: tuple[float, float, float] | None = None) -> BundleResult:
    """Refine the new station's ``T_site_rover`` from ``T0`` (see the module doc); ``attitude_prior`` = (pitch, roll, sigma) deg.

    ``sigmas``: the observation sigmas (u, v, disparity) px, default the settings'."""
    return BundleProblem(T0, cams, obs, T_site_from, rects, T_rover_mast, s, attitude_prior, sigmas).solve(X0)


def robust_sigmas(res: BundleResult, floor: float = 0.05) -> tuple[float, float, float]:
    """Observation sigmas (u, v, disparity) px from the residuals (1.4826 x median absolute), at least ``floor``.

    u and v share one sigma (the RMS of their two robust sigmas): a keypoint's position error is isotropic.
    Estimated apart, the axis the points absorb best (v: the two stations see a point along similar rows)
    shows small residuals, takes a large weight, fits closer still on the next solve, and the pose
    covariance grows optimistic (roll and pitch 5 sigma off on a 6 m hand-off).
    """
    r = np.concatenate(res.obs_res)
    su, sv, sd = (1.4826 * np.median(np.abs(r[:, k])) for k in range(3))
    s_uv = float(max(floor, np.sqrt(0.5 * (su * su + sv * sv))))
    return s_uv, s_uv, float(max(floor, sd))
