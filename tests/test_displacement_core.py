"""The displacement's parts on synthetic data with known motion: RANSAC, rigid fit covariance, the bundle
adjustment and its covariance (NEES), matching in windows, view change, the attempt record, the
re-localised target, the visibility tolerance and the prescribed look-back pairs."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from scipy.stats import chi2

from pipeline.errors import TargetRefused
from pipeline.formats.features import Features, match_guided, refine_shift
from pipeline.formats.geotiff import GridSpec
from pipeline.geometry.frames import (
    T_site_rover_from_pose,
    hpr_deg_from_T_site_rover,
    invert_T,
    make_T,
    transform_points,
)
from pipeline.geometry.ground import ground_affine, view_change
from pipeline.inputs.settings import DisplacementSettings, Settings
from pipeline.products.results import DisplacementResult, Gate, Pose
from pipeline.products.terrain import TerrainProducts
from stages.aim.relocalise import relocalise
from stages.displacement.bundle import (
    BundleProblem,
    BundleResult,
    Obs,
    PairCam,
    Rect,
    _se3,
    nuisance_sigmas,
    robust_sigmas,
)
from stages.displacement.estimate import _calibration_cov
from stages.displacement.refine import ground_normals, tangents_of
from stages.displacement.robust import MotionPrior, ransac_4dof, refine_rigid, refine_rigid_cov, rigid_covariance

T_A = T_site_rover_from_pose([0.0, 0.0, -0.3], 30.0, 1.0, -2.0)
T_B = T_site_rover_from_pose([6.0, 3.5, -0.45], 32.0, -1.5, 3.0)


def _rot_err_deg(T, Tt):
    return float(np.rad2deg(np.linalg.norm(Rotation.from_matrix(T[:3, :3] @ Tt[:3, :3].T).as_rotvec())))


def _correspondences(rng, n=300, outliers=0.6):
    """B-frame points p and site points q = T_B p + noise, a fraction replaced by random points."""
    q = np.column_stack([rng.uniform(-3, 10, n), rng.uniform(-3, 9, n), rng.normal(0, 0.2, n)])
    p = transform_points(invert_T(T_B), q)
    sig = 0.002 + 0.0005 * np.linalg.norm(q - T_B[:3, 3], axis=1) ** 2
    q = q + rng.normal(0, 1, q.shape) * sig[:, None] / np.sqrt(3)
    bad = rng.random(n) < outliers
    q[bad] = np.column_stack([rng.uniform(-3, 10, bad.sum()), rng.uniform(-3, 9, bad.sum()), rng.normal(0, 0.2, bad.sum())])
    return p, q, sig, ~bad


def _prior(T, heading_off_deg=2.0, offset_m=0.5):
    pos, hpr = hpr_deg_from_T_site_rover(T)
    return MotionPrior(np.deg2rad(hpr[0] + heading_off_deg), np.deg2rad(hpr[1]), np.deg2rad(hpr[2]),
                       pos + [offset_m, -offset_m, 0.0], np.deg2rad(10.0), 2.0)


def test_ransac_4dof_finds_the_motion_among_60_percent_outliers():
    rng = np.random.default_rng(3)
    p, q, sig, good = _correspondences(rng)
    T, inl = ransac_4dof(p, q, sig, _prior(T_B), 1500, 3.5, rng)
    # the two-point hypothesis alone (heading, translation; pitch and roll from the prior) already holds the inliers
    assert (inl & good).sum() >= 0.8 * good.sum() and _rot_err_deg(T, T_B) < 0.3
    T, inl = refine_rigid(T, p, q, sig, 3.5)
    err = np.linalg.norm(T[:3, 3] - T_B[:3, 3])
    assert 0 < err < 0.01 and 0 < _rot_err_deg(T, T_B) < 0.1
    assert (inl & good).sum() >= 0.9 * good.sum() and (inl & ~good).sum() <= 0.02 * (~good).sum()


def test_ransac_4dof_respects_the_prior_bounds():
    rng = np.random.default_rng(4)
    p, q, sig, _ = _correspondences(rng, outliers=0.3)
    far = _prior(T_B, heading_off_deg=30.0)  # the true heading lies 30 deg outside a 10 deg bound
    T, inl = ransac_4dof(p, q, sig, far, 800, 3.5, rng)
    assert T is None or _rot_err_deg(T, T_B) > 1.0


def test_rigid_covariance_matches_the_scatter_of_fits():
    rng = np.random.default_rng(5)
    q0 = np.column_stack([rng.uniform(-3, 10, 80), rng.uniform(-3, 9, 80), rng.normal(0, 0.3, 80)])
    p = transform_points(invert_T(T_B), q0)
    sig = np.full(80, 0.01)
    errs = []
    for _ in range(300):
        q = q0 + rng.normal(0, 0.01, q0.shape)
        T, _ = refine_rigid(T_B, p, q, sig, 10.0, rounds=1)
        errs.append(np.r_[Rotation.from_matrix(T[:3, :3] @ T_B[:3, :3].T).as_rotvec(), T[:3, 3] - T_B[:3, 3]])
    C = rigid_covariance(T_B, p, q0, sig)
    E = np.array(errs)
    ratio = np.var(E, axis=0) / np.diag(C)
    assert np.all((0.7 < ratio) & (ratio < 1.4)), ratio
    nees = np.einsum("ni,ij,nj->n", E, np.linalg.inv(C), E)  # the cross terms too
    assert 5.0 < nees.mean() < 7.0


# ------------------------------------------------------------------ bundle adjustment
def _bundle_case(model, rng, s, pairs_a, pairs_b, per_pair=60, calibration_errors=True, uv_scales=None,
                 weighted=True):
    """``uv_scales``: each observation's keypoint scale drawn from these (its u, v noise that many sigma_px);
    ``weighted``: the observations carry them (``Obs.uv_scale``)."""
    rect = Rect(np.eye(3), 2384.0, 1023.5, 1023.5, 0.27)
    frame = model.camera("navcam_left").frame
    cams = [PairCam.of("from", f"a{i}", model, frame, y, p) for i, (y, p) in enumerate(pairs_a)] + \
           [PairCam.of("to", f"b{i}", model, frame, y, p) for i, (y, p) in enumerate(pairs_b)]
    T_mast = model.T_rover("mast_base")
    nu = rng.normal(0, nuisance_sigmas(s.calibration, len(cams))) * calibration_errors
    probe = BundleProblem(T_B, cams, [Obs(0, np.zeros((1, 3)), np.array([0]))], T_A, {"from": rect, "to": rect}, T_mast, s,
                          None)
    Tc = probe.camera_poses(T_B, nu)
    obs, X = [], []
    na = len(pairs_a)
    for ia in range(na):
        for ib in range(len(pairs_b)):
            c = np.column_stack([rng.uniform(-2, 9, 6000), rng.uniform(-3, 8, 6000), rng.normal(0, 0.1, 6000)])
            ua, ub = probe.predict(Tc[ia], c, rect, 0.0), probe.predict(Tc[na + ib], c, rect, 0.0)
            ok = np.all((ua[:, :2] > 0) & (ua[:, :2] < 2047) & (ub[:, :2] > 0) & (ub[:, :2] < 2047), 1)
            ok &= (ua[:, 2] > 60) & (ub[:, 2] > 60) & (ua[:, 2] < 700) & (ub[:, 2] < 700)
            P = c[ok][:per_pair]
            if len(P) < 10:
                continue
            k0 = sum(len(x) for x in X)
            X.append(P)
            for ci in (ia, na + ib):
                noise = rng.normal(0, 1, (len(P), 3)) * [s.sigma_px, s.sigma_px, s.sigma_disp_px]
                sc = None if uv_scales is None else rng.choice(uv_scales, len(P))
                if sc is not None:
                    noise[:, :2] *= sc[:, None]
                u = probe.predict(Tc[ci], P, rect, nu[18] + nu[24 + 3 * ci], nu[21]) + noise
                obs.append(Obs(ci, u, k0 + np.arange(len(P)), sc if weighted else None))
    X = np.concatenate(X)
    _, hpr = hpr_deg_from_T_site_rover(T_B)
    att = (hpr[1] + rng.normal(0, 0.1), hpr[2] + rng.normal(0, 0.1), 0.1)
    T0 = T_B @ _se3(np.r_[rng.normal(0, 0.002, 3), rng.normal(0, 0.02, 3)])
    prob = BundleProblem(T0, cams, obs, T_A, {"from": rect, "to": rect}, T_mast, s, att)
    return prob, X + rng.normal(0, 0.01, X.shape)


def test_bundle_adjustment_nees_within_chi2_bounds(model):
    """Observations drawn from the adjustment's own model, calibration drawn from its priors: NEES ~ chi2(6)."""
    rng = np.random.default_rng(7)
    s = DisplacementSettings()
    nees, errs = [], []
    for _ in range(8):
        prob, X0 = _bundle_case(model, rng, s, [(0.0, -28.0), (35.0, -28.0)], [(175.0, -28.0), (150.0, -22.0)])
        ba = prob.solve(X0)
        T = ba.T_site_rover
        e = np.r_[Rotation.from_matrix(T[:3, :3] @ T_B[:3, :3].T).as_rotvec(), T[:3, 3] - T_B[:3, 3]]
        nees.append(float(e @ np.linalg.solve(ba.cov6, e)))
        errs.append(np.linalg.norm(e[3:]))
        assert 0.7 < ba.chi2_dof < 1.3
    lo, hi = chi2.ppf([0.005, 0.995], 6 * len(nees))
    assert lo < sum(nees) < hi, nees
    assert 0 < np.median(errs) < 0.02


def test_observation_weights_divide_u_and_v_by_the_keypoint_scale():
    """Weights (2, 2, 5) per px: a keypoint of scale 0.5 weighs 4, 4, 5; of scale 4: 0.5, 0.5, 5; none: 2, 2, 5."""
    w = np.array([2.0, 2.0, 5.0])
    o = Obs(0, np.zeros((2, 3)), np.array([0, 1]), np.array([0.5, 4.0]))
    assert np.allclose(o.weights(w), [[4.0, 4.0, 5.0], [0.5, 0.5, 5.0]])
    assert np.allclose(Obs(0, np.zeros((2, 3)), np.array([0, 1])).weights(w), [[2, 2, 5], [2, 2, 5]])
    kept = o.select(np.array([False, True]), np.array([-1, 0]))
    assert kept.point.tolist() == [0] and kept.uv_scale.tolist() == [4.0]


def test_scale_weighted_adjustment_trusts_fine_keypoints(model):
    """Keypoints of scales 1 and 4 (u, v noise 0.5 and 2 px), no calibration errors: weighted by their scales the
    adjustment's chi2 per dof is about 1 and its position error smaller than unweighted on the same data."""
    s = DisplacementSettings(calibration={k: 0.0 for k in type(DisplacementSettings().calibration).model_fields})
    errs = {True: [], False: []}
    for k in range(5):
        for weighted in (True, False):
            rng = np.random.default_rng(100 + k)  # the same data both ways
            prob, X0 = _bundle_case(model, rng, s, [(0.0, -28.0)], [(175.0, -28.0)], calibration_errors=False,
                                    uv_scales=np.array([1.0, 4.0]), weighted=weighted)
            ba = prob.solve(X0)
            errs[weighted].append(np.linalg.norm(ba.T_site_rover[:3, 3] - T_B[:3, 3]))
            if weighted:
                assert 0.7 < ba.chi2_dof < 1.3
            else:
                assert ba.chi2_dof > 2.0  # the coarse keypoints' noise, unexplained
    assert 0 < np.mean(errs[True]) < 0.9 * np.mean(errs[False])


def test_calibration_nuisance_widens_the_covariance(model):
    rng = np.random.default_rng(8)
    s = DisplacementSettings()
    # data without calibration errors: only the priors differ between the two adjustments
    prob, X0 = _bundle_case(model, rng, s, [(0.0, -28.0)], [(175.0, -28.0)], calibration_errors=False)
    with_cal = prob.solve(X0)
    s0 = DisplacementSettings(calibration={k: 0.0 for k in type(s.calibration).model_fields})
    prob0 = BundleProblem(prob.T0, prob.cams, prob.obs, T_A, prob.rects, prob.T_rover_mast, s0, prob.attitude_prior)
    without = prob0.solve(X0)
    sh, sh0 = np.sqrt(with_cal.cov6[2, 2]), np.sqrt(without.cov6[2, 2])
    sp, sp0 = np.sqrt(np.trace(with_cal.cov6[3:, 3:])), np.sqrt(np.trace(without.cov6[3:, 3:]))
    assert 5e-5 < sh0 < 0.7 * sh < 0.7 * 2e-3 and 5e-4 < sp0 < 0.7 * sp < 0.7 * 0.05  # rad, m


def test_robust_sigmas_share_one_keypoint_sigma_for_u_and_v():
    """u residuals 0.4 px, v 0.1 px, disparity 0.2 px (all in absolute value): u and v get one sigma, the RMS of their
    robust sigmas (1.4826 x 0.4 and x 0.1: 0.4323 px), the disparity its own (0.2965 px); the floor holds."""
    r = np.array([[0.4, 0.1, 0.2], [-0.4, -0.1, -0.2]] * 50)
    res = BundleResult(np.eye(4), np.zeros((1, 3)), np.eye(6), 0.0, 1.0, {}, np.zeros(1), [r[:60], r[60:]])
    su, sv, sd = robust_sigmas(res)
    assert su == sv and abs(su - 1.4826 * np.sqrt((0.16 + 0.01) / 2)) < 1e-9 and abs(sd - 1.4826 * 0.2) < 1e-9
    assert robust_sigmas(res, floor=0.5) == (0.5, 0.5, 0.5)


def test_calibration_cov_at_hand_computed_ranges():
    """Default calibration sigmas: the chain's rotations 0.0656 deg RSS (1.145 mrad) x range, and 3 mounts' 1.2 mm."""
    cal = DisplacementSettings().calibration
    C = _calibration_cov(np.array([0.0, 5.0]), cal)
    ang = np.deg2rad(np.sqrt(0.042**2 + 2 * 0.03**2 + 2 * 0.02**2))
    assert C.shape == (2, 3, 3) and np.allclose(C[:, 0, 1], 0.0)
    assert abs(C[0, 0, 0] - 3 * 0.0012**2) < 1e-12 and abs(C[1, 2, 2] - ((5.0 * ang) ** 2 + 3 * 0.0012**2)) < 1e-12
    assert 0.0060 < np.sqrt(C[1, 0, 0]) < 0.0062


def test_rigid_gate_keeps_a_second_pair_shifted_by_its_calibration():
    """Two pairs of pairs: 100 points ahead at 3-5 m, 30 to the side at 4 m whose B ends are turned by 0.07 deg about
    the vertical (what the chain's survey errors do at another mast angle).  With the stereo covariance alone the
    side pair fails the 3.5-sigma gate (4.9 mm across 0.8-mm lateral sigmas) and the motion would rest on the
    front pair; with the calibration's covariance added both pairs pass."""
    rng = np.random.default_rng(3)
    front = np.column_stack([rng.uniform(3, 5, 100), rng.uniform(-1, 1, 100), rng.normal(0.3, 0.05, 100)])
    side = np.column_stack([rng.uniform(-0.5, 0.5, 30), rng.uniform(3.8, 4.2, 30), rng.normal(0.3, 0.05, 30)])
    q = np.vstack([front, side])
    p = q.copy()
    p[100:] = side @ Rotation.from_euler("z", 0.07, degrees=True).as_matrix().T
    rng_m = np.linalg.norm(q, axis=1)
    ray = q / rng_m[:, None]
    lat = (rng_m * 0.5 / 2384.0) ** 2
    dep = (rng_m**2 * 0.2 / (2384.0 * 0.27)) ** 2
    cov = lat[:, None, None] * np.eye(3) + (dep - lat)[:, None, None] * ray[:, :, None] * ray[:, None, :]
    p += rng.multivariate_normal(np.zeros(3), np.eye(3) * 1e-8, len(p))
    _, inl = refine_rigid_cov(np.eye(4), p, q, cov, cov, 3.5)
    assert inl[:100].mean() > 0.95 and inl[100:].mean() < 0.2
    cal = _calibration_cov(rng_m, DisplacementSettings().calibration)
    _, inl = refine_rigid_cov(np.eye(4), p, q, cov + cal, cov + cal, 3.5)
    assert inl.mean() > 0.95


# ------------------------------------------------------------------ matching and views
def test_match_guided_takes_the_match_inside_the_window():
    rng = np.random.default_rng(9)
    d = rng.normal(size=(200, 128)).astype(np.float32)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    xy1 = rng.uniform(0, 2000, (200, 2))
    shift = np.array([35.0, -12.0])
    # f2: the same features moved by ``shift`` (descriptors slightly perturbed), plus a decoy of each far away
    d2 = d + rng.normal(0, 0.02, d.shape).astype(np.float32)
    d2 /= np.linalg.norm(d2, axis=1, keepdims=True)
    decoy = d + rng.normal(0, 0.01, d.shape).astype(np.float32)
    decoy /= np.linalg.norm(decoy, axis=1, keepdims=True)
    f1 = Features(np.column_stack([xy1, np.ones(200), np.zeros(200)]), d)
    xy2 = np.concatenate([xy1 + shift, xy1 + shift + 400.0])
    f2 = Features(np.column_stack([xy2, np.ones(400), np.zeros(400)]), np.concatenate([d2, decoy]))
    m, dist = match_guided(f1, f2, xy1 + shift + rng.normal(0, 2, xy1.shape), np.full(200, 10.0))
    assert len(m) > 190 and np.all(m[:, 1] == m[:, 0]) and np.all(dist < 0.5)
    # an equally good second candidate inside the window: the ratio test drops it
    twin = Features(np.column_stack([xy1 + shift + 3.0, np.ones(200), np.zeros(200)]), d2.copy())
    both = Features(np.concatenate([f2.keypoints, twin.keypoints]), np.concatenate([f2.descriptors, twin.descriptors]))
    m, _ = match_guided(f1, both, xy1 + shift, np.full(200, 10.0))
    assert len(m) < 20
    # a window that misses the true position finds nothing true
    m, _ = match_guided(f1, f2, xy1, np.full(200, 10.0))
    assert np.all(m[:, 1] != m[:, 0]) if len(m) else True
    # a look-alike just outside the window (12 px off, window 10 px): alone in its window the true feature
    # passes, but a ratio test twice as wide sees the look-alike and drops the ambiguous match
    near = Features(np.column_stack([xy1 + shift + [12.0, 0.0], np.ones(200), np.zeros(200)]), d2.copy())
    both = Features(np.concatenate([f2.keypoints, near.keypoints]), np.concatenate([f2.descriptors, near.descriptors]))
    m1, _ = match_guided(f1, both, xy1 + shift, np.full(200, 10.0))
    m2, _ = match_guided(f1, both, xy1 + shift, np.full(200, 10.0), ratio_window=2.0)
    assert len(m1) > 190 and np.all(m1[:, 1] == m1[:, 0]) and len(m2) < 20
    # the best of the wide window must lie inside the window itself
    far = Features(np.column_stack([xy1 + shift + [12.0, 0.0], np.ones(200), np.zeros(200)]), d.copy())  # closer descriptors
    m3, _ = match_guided(f1, far, xy1 + shift, np.full(200, 10.0), ratio_window=2.0)
    assert len(m3) == 0


def _cam_looking_at(eye, target):
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])  # image right
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return invert_T(make_T(np.column_stack([x, y, z]), eye))  # T_cam_site


def test_view_change_tilt_and_scale():
    X = np.array([[5.0, 0.0, 0.0]])
    up = np.array([0.0, 0.0, -1.7])
    same = ground_affine(_cam_looking_at(up, X[0]), 2000.0, X)
    opposite = ground_affine(_cam_looking_at(up + [10.0, 0, 0], X[0]), 2000.0, X)
    crossing = ground_affine(_cam_looking_at(up + [5.0, -5.0, 0], X[0]), 2000.0, X)
    near = ground_affine(_cam_looking_at(up + [2.5, 0, 0], X[0]), 2000.0, X)
    t, s = view_change(same, same)
    assert abs(t[0] - 1) < 1e-9 and abs(s[0] - 1) < 1e-9
    t, s = view_change(same, opposite)  # from the other side, same range: a rotation, no tilt
    assert t[0] < 1.01 and 0.99 < s[0] < 1.01
    t, _ = view_change(same, crossing)  # 90 deg apart at a grazing 19 deg: strongly anisotropic
    assert t[0] > 5
    t, s = view_change(same, near)  # half the range: twice the scale, tilt from the steeper view
    assert 1.5 < s[0] < 3.5 and 1.2 < t[0] < 2.5


def test_view_change_hand_computed_affines():
    """a -> b = Jb Ja^-1: diag(2, 0.5) has tilt 4, scale 1; a 30-deg rotation times diag(3, 1) tilt 3, scale
    sqrt(3) (singular values 3 and 1, whatever the rotation); a shear [[1, 1], [0, 1]] singular values
    (sqrt(5) +- 1) / 2: tilt 2.618, scale 1; a degenerate Ja: tilt inf, scale 0."""
    c, s30 = np.cos(np.pi / 6), np.sin(np.pi / 6)
    rot = np.array([[c, -s30], [s30, c]])
    Ja = np.stack([np.eye(2), np.diag([2.0, 4.0]), np.eye(2), np.zeros((2, 2))])
    Jb = np.stack([np.diag([2.0, 0.5]), rot @ np.diag([3.0, 1.0]) @ np.diag([2.0, 4.0]), [[1.0, 1.0], [0.0, 1.0]],
                   np.eye(2)])
    t, s = view_change(Ja, Jb)
    assert np.allclose(t[:3], [4.0, 3.0, (np.sqrt(5) + 1) / (np.sqrt(5) - 1)]) and np.isinf(t[3])
    assert np.allclose(s, [1.0, np.sqrt(3.0), 1.0, 0.0])


def _texture(rng, shape=(220, 220), blur_px=2.0):
    import cv2

    img = cv2.GaussianBlur(rng.normal(0.0, 1.0, shape).astype(np.float32), (0, 0), blur_px)
    return (img - img.min()) / (img.max() - img.min()) * 200.0 + 20.0


def test_refine_shift_through_the_view_affine_finds_the_spot_a_view_change_moved():
    """img shows ref through a known affine (img offset d -> ref offset M d) with ref's (110.3, 104.7) at
    img's (97.6, 118.2): started 1.9 px off (a SIFT error under view change), the patch resampled through M lands
    on the spot to a few hundredths and correlates; without M it neither lands nor correlates as well."""
    import cv2

    rng = np.random.default_rng(3)
    ref = _texture(rng)
    M = np.array([[1.45, 0.25], [-0.12, 0.72]])
    ca, cb = np.array([110.3, 104.7]), np.array([97.6, 118.2])
    v, u = np.mgrid[0:240, 0:240].astype(np.float64)
    xr = ca[0] + M[0, 0] * (u - cb[0]) + M[0, 1] * (v - cb[1])
    yr = ca[1] + M[1, 0] * (u - cb[0]) + M[1, 1] * (v - cb[1])
    img = cv2.remap(ref, xr.astype(np.float32), yr.astype(np.float32), cv2.INTER_CUBIC)
    start = (cb + [1.5, -1.2] - ca)[None]
    s, ncc = refine_shift(ref, img, ca[None], start, half=7, iters=14, max_step_px=4.0, affine=M[None])
    err = float(np.hypot(*(ca + s[0] - cb)))
    assert 0 < err < 0.05 and ncc[0] > 0.99
    s0, ncc0 = refine_shift(ref, img, ca[None], start, half=7, iters=14, max_step_px=4.0)
    assert ncc0[0] < ncc[0] - 0.1
    assert not np.isfinite(s0[0, 0]) or np.hypot(*(ca + s0[0] - cb)) > 5 * err
    # the identity affine is the plain translation
    s1, ncc1 = refine_shift(ref, img, ca[None], start, half=7, iters=14, max_step_px=4.0, affine=np.eye(2)[None])
    assert np.array_equal(np.isnan(s1), np.isnan(s0)) and np.allclose(np.nan_to_num(s1), np.nan_to_num(s0), atol=1e-4)


def test_ground_affine_of_a_plane_is_the_derivative_along_its_tangents():
    """Level tangents (north, east) give the level affine; for a sloped plane the columns are the pixel
    motion per metre along each tangent (central differences of the projection)."""
    X = np.array([[5.0, 1.0, 0.2], [3.0, -2.0, -0.1]])
    T = _cam_looking_at(np.array([0.0, 0.0, -1.7]), X[0])
    level = np.broadcast_to(np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]]), (2, 3, 2))
    assert np.allclose(ground_affine(T, 2000.0, X, level), ground_affine(T, 2000.0, X))
    t = tangents_of(np.array([[0.3, -0.2, 1.0], [-0.1, 0.4, 1.0]]))
    J = ground_affine(T, 2000.0, X, t)

    def px(P):
        Pc = P @ T[:3, :3].T + T[:3, 3]
        return 2000.0 * Pc[:, :2] / Pc[:, 2:3]

    for k in range(2):
        h = 1e-5
        num = (px(X + h * t[:, :, k]) - px(X - h * t[:, :, k])) / (2 * h)
        assert np.allclose(J[:, :, k], num, rtol=1e-6)


def test_tangents_span_the_plane_and_ground_normals_read_the_dem_slope():
    """tangents_of: two orthonormal vectors orthogonal to each normal (also a normal along east, where the
    helper axis changes).  ground_normals of a DEM h = 0.1 N - 0.05 E + 2: the normal (0.1, -0.05, 1) (NED:
    the surface D + h = 0); where the DEM has no height, the mean plane of the points, the same here."""
    nrm = np.array([[0.0, 0.0, 1.0], [0.3, -0.2, 1.0], [0.0, 1.0, 0.0]])
    t = tangents_of(nrm)
    nz = nrm / np.linalg.norm(nrm, axis=1, keepdims=True)
    for k in range(3):
        assert np.allclose(t[k].T @ t[k], np.eye(2)) and np.allclose(nz[k] @ t[k], 0.0)

    class Dem:
        def height_at(self, n, e):
            h = 0.1 * np.asarray(n) - 0.05 * np.asarray(e) + 2.0
            return np.where(np.asarray(n) > 4.0, np.nan, h)  # no data north of 4 m

    rng = np.random.default_rng(0)
    ne = rng.uniform(-3, 6, (40, 2))
    X = np.column_stack([ne, -(0.1 * ne[:, 0] - 0.05 * ne[:, 1] + 2.0)])
    got = ground_normals(Dem(), X)
    want = np.array([0.1, -0.05, 1.0]) / np.linalg.norm([0.1, -0.05, 1.0])
    assert (ne[:, 0] > 4.0 - 0.05).any() and (ne[:, 0] < 3.9).any()
    assert np.allclose(got, want, atol=1e-9)


# ------------------------------------------------------------------ the record
def test_attempt_record_roundtrip_and_refusal():
    g = [Gate.check("inliers", 35, 40, "min"), Gate.check("sigma_heading_deg", 0.02, 0.05, "max", " deg"),
         Gate.check("rms_px", 2.0, 1.5, "max", " px")]
    assert [x.passed for x in g] == [False, True, False]
    r = DisplacementResult(from_station="A", to_station="B", passed=False, failed_gates=["inliers", "rms_px"],
                           reason="refused: " + "; ".join(x.text() for x in g if not x.passed),
                           prior=Pose.of([1, 2, 3], [10, 1, 2]), prior_sigma=(0.5, 3.0, 0.1), traverse_m=7.0,
                           estimate=Pose.of([1.1, 2.0, 3.0], [10.5, 1.0, 2.0]), cov6=(np.eye(6) * 1e-6).tolist(), gates=g)
    back = DisplacementResult.from_dict(json.loads(json.dumps(r.as_dict())))
    assert back == r and back.as_dict()["correction_m"] == pytest.approx([0.1, 0.0, 0.0])
    with pytest.raises(TargetRefused) as e:
        back.raise_if_failed()
    assert e.value.check == "inliers" and "inliers 35 (min 40)" in e.value.reason and "rms_px 2" in e.value.reason


def test_displacement_settings_in_settings_file(tmp_path: Path):
    f = tmp_path / "s.yaml"
    f.write_text("displacement:\n  min_inliers: 55\n  calibration:\n    joint_deg: 0.05\n")
    s = Settings.load(f)
    assert s.displacement.min_inliers == 55 and s.displacement.calibration.joint_deg == 0.05
    f.write_text("displacement:\n  min_inlier: 55\n")
    from pipeline.errors import BadInput

    with pytest.raises(BadInput):
        Settings.load(f)


# ------------------------------------------------------------------ the target at the new station
def _flat_terrain(height=0.2, sigma=0.004, n=400, cell=0.05, origin=(-5.0, -5.0)):
    g = GridSpec(origin[0], origin[1], cell, n, n)
    dem = np.full((n, n), height, np.float32)
    return TerrainProducts(g, dem, np.full((n, n), sigma, np.float32), np.zeros((n, n), np.uint8),
                           np.zeros((n, n), np.float32), Path("."))


def test_relocalise_moves_the_height_onto_the_new_dem():
    terrain = _flat_terrain(height=0.2)
    T_tel = T_site_rover_from_pose([0.0, 0.0, -0.5], 20.0, 0.0, 0.0)  # the new station's DEM frame (telemetry)
    T_corr = T_site_rover_from_pose([0.3, -0.2, -0.5], 21.0, 0.0, 0.0)  # the corrected pose
    T_dem_site = T_tel @ invert_T(T_corr)
    p_dem_true = np.array([3.0, 1.0, -0.2])  # on the new DEM
    p_site = transform_points(invert_T(T_dem_site), p_dem_true + [0, 0, 0.03])  # the previous height: 3 cm low
    cov6 = np.diag([1e-8, 1e-8, 1e-8, 1e-6, 1e-6, 1e-6])
    loc = relocalise(terrain, p_site, 0.02, T_corr, cov6, T_tel)
    p_dem = transform_points(T_dem_site, loc.site_ned_m)
    assert 0 < abs(p_dem[2] - p_dem_true[2]) < 0.005  # fused: the new DEM (sigma 4 mm) outweighs the old 2 cm
    assert 0.025 < loc.detail["height_change_m"] < 0.03 and loc.detail["sigma_down_m"] < 0.01
    assert np.allclose(loc.rover_m, transform_points(invert_T(T_corr), loc.site_ned_m))
    # no data at the target: the previous height stays
    far = transform_points(invert_T(T_dem_site), np.array([40.0, 0.0, -0.2]))
    loc = relocalise(terrain, far, 0.02, T_corr, cov6, T_tel)
    assert np.allclose(loc.site_ned_m, far) and "kept" in loc.detail["new_dem"]


def test_advice_prescribes_a_look_back_pair(model):
    from stages.aim.advice import prescribe_pairs

    terrain = _flat_terrain(height=0.0, n=500, cell=0.05, origin=(-6.0, -12.0))
    T_prev = T_site_rover_from_pose([0.0, 0.0, -0.3], 0.0, 0.0, 0.0)  # heading north
    prev = [(80.0, -28.0), (40.0, -28.0), (0.0, -28.0), (-40.0, -28.0), (-80.0, -28.0)]
    T_new = T_site_rover_from_pose([7.0, 0.0, -0.3], 0.0, 0.0, 0.0)  # 7 m ahead, same heading
    pairs = prescribe_pairs(model, terrain, T_prev, prev, T_new, np.array([11.0, 0.0, 0.0]))
    look = [p for p in pairs if p.purpose == "look-back"]
    assert [p.purpose for p in pairs[:5]] == ["panorama"] * 5
    assert look and all(abs(p.yaw_deg) >= 140 for p in look) and 0 < look[0].shared_m2 < 60
    # standing where the previous station never looked (far behind it): nothing to look back at
    T_away = T_site_rover_from_pose([-30.0, 0.0, -0.3], 180.0, 0.0, 0.0)
    assert not [p for p in prescribe_pairs(model, terrain, T_prev, prev, T_away) if p.purpose == "look-back"]


def test_approximate_matching_is_reproducible_whatever_ran_before():
    """FLANN's kd-trees are random: seeded in ``match``, the same features give the same matches in any
    process history (unseeded, two calls in a row differ)."""
    import cv2

    from pipeline.formats.features import Features, match

    rng = np.random.default_rng(3)
    d1, d2 = (rng.random((3000, 128)).astype(np.float32) for _ in range(2))  # no clear neighbours: trees matter
    f1, f2 = (Features(np.zeros((len(d), 4)), d / np.linalg.norm(d, axis=1, keepdims=True)) for d in (d1, d2))
    first = match(f1, f2, ratio=1.0, mutual=False, approximate=True)
    cv2.setRNGSeed(12345)  # anything else that used OpenCV's RNG in between
    cv2.FlannBasedMatcher({"algorithm": 1, "trees": 4}, {"checks": 64}).knnMatch(d2, d1, k=2)
    again = match(f1, f2, ratio=1.0, mutual=False, approximate=True)
    exact = match(f1, f2, ratio=1.0, mutual=False)
    assert len(first) == len(again) == 3000 and np.array_equal(first, again)
    assert 0.05 < np.mean(first[:, 1] != exact[:, 1]) < 0.95  # approximate indeed: the trees decide


def test_a_features_worker_never_runs_the_callers_script_again(tmp_path):
    """The spawned features worker starts with ``__main__`` hidden: a caller's script without a main guard
    runs once (spawned plainly, the worker would run its whole body again, a second day in its workspace)."""
    import subprocess
    import sys

    root = Path(__file__).resolve().parent.parent
    log = tmp_path / "runs.txt"
    body = (f"import sys; sys.path.insert(0, {str(root)!r})\n"
            f"open({str(log)!r}, 'a').write('run\\n')\n"
            "import multiprocessing, os\n"
            "from concurrent.futures import ProcessPoolExecutor\n"
            "from pipeline.products.features import main_hidden as _main_hidden\n"
            "with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context('spawn')) as ex:\n"
            "    with _main_hidden():\n"
            "        f = ex.submit(os.getpid)\n"
            "    assert f.result() != os.getpid()\n")
    script = tmp_path / "unguarded.py"
    script.write_text(body)
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert log.read_text() == "run\n"
    # the same script with the worker started plainly runs twice: the test sees the hazard
    log.unlink()
    script.write_text(body.replace("    with _main_hidden():\n        f = ex.submit", "    f = ex.submit"))
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120)
    assert log.read_text().count("run") == 2


def test_guided_links_carry_the_calibration_covariance_and_the_wide_ratio_test():
    """``_guided_links`` on two stations seeing the same 60 points (no motion): every keypoint links to its
    twin, and each point's covariance is its stereo one plus the calibration's at its range (B and A).  One B
    keypoint has a look-alike 1.5 window radii from the predicted pixel: the ratio test looking 2 radii wide
    drops that link, one looking 1 radius wide keeps it."""
    from types import SimpleNamespace

    from pipeline.formats.features import Features
    from pipeline.rover.model import RoverModel
    from stages.displacement.estimate import _guided_links
    from stages.displacement.features3d import PairFeatures

    model = RoverModel.load(Path(__file__).resolve().parent.parent / "configs" / "rovers" / "zhurong-nominal.yaml")
    cam = model.camera("navcam_left")
    T = model.T_rover(cam.frame, 0.0, -30.0)  # rover <- left optical
    rng = np.random.default_rng(8)
    n = 60
    Xc = np.column_stack([rng.uniform(-1.0, 1.0, n), rng.uniform(-0.6, 0.6, n), rng.uniform(3.0, 6.0, n)])
    p_rover = Xc @ T[:3, :3].T + T[:3, 3]
    uv = cam.project(Xc)
    desc = rng.normal(size=(n, 128)).astype(np.float32)
    desc /= np.linalg.norm(desc, axis=1, keepdims=True)

    def pf(xy, d, p):
        k = len(xy)
        rng_m = np.linalg.norm(p - T[:3, 3], axis=1)
        return PairFeatures("000", Features(np.column_stack([xy, np.ones(k), np.zeros(k)]), d), p,
                            np.zeros((k, 3)), 1e-5 * rng_m**2, rng_m, T, np.eye(3))  # windows at their 6-px floor

    fa = pf(uv, desc, p_rover)
    # B: the twins, and a look-alike of keypoint 0 at 1.5 radii (radius: guided_min_radius_px, 6 px)
    s = DisplacementSettings()
    decoy_xy = uv[:1] + [1.5 * s.guided_min_radius_px, 0.0]
    fb = pf(np.vstack([uv, decoy_xy]), np.vstack([desc, desc[:1]]), np.vstack([p_rover, p_rover[:1]]))
    A = SimpleNamespace(pair=lambda _: fa, cam=cam)
    B = SimpleNamespace(pair=lambda _: fb, cam=cam)
    pairs = [SimpleNamespace(pair_from="000", pair_to="000", guided_matches=0)]
    cov6 = np.diag([1e-10] * 6)
    links, pB, qA, covB, covA = _guided_links(A, B, pairs, [0], np.eye(4), np.eye(4), cov6, 0.5, 0.5, s)
    got = {ia: ib for _, ia, ib in links}
    assert len(links) == n - 1 and 0 not in got and all(got[i] == i for i in got)
    ib = np.array([ib for _, _, ib in links])
    cal = _calibration_cov(fb.range_m[ib], s.calibration)
    assert np.allclose(covB, fb.cov_rover(0.5, cam.fx_px)[ib] + cal)
    assert np.allclose(covA, fa.cov_rover(0.5, cam.fx_px)[ib] + cal) and np.all(cal[:, 0, 0] > 0)
    # a ratio test one radius wide does not see the look-alike: keypoint 0 links to its twin
    links1, *_ = _guided_links(A, B, pairs, [0], np.eye(4), np.eye(4), cov6, 0.5, 0.5,
                               s.model_copy(update={"guided_ratio_window": 1.0}))
    assert len(links1) == n and (0, 0, 0) in links1
