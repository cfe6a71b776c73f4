"""Stereo rectification of any camera pair, straight from the camera models (SPEC §6).

Works with every :class:`pipeline.cameras.model.CameraModel` (pinhole, CAHVOR,
CAHVORE): the two cameras are replaced by one virtual pinhole orientation whose
x axis is the baseline, as JPL's ground tools do for CAHVOR pairs, and the
remap tables come from ``project`` of each model — no OpenCV distortion model
is needed.

Frames: the rectified frame ``rect`` has its origin at the left camera's
perspective centre ``origin_left_m`` (in the left camera's frame; zero for a
pinhole) and ``p_rect = R1 @ (p_left - origin_left_m)``; for the right camera
``p_rect = R2 @ (p_right - c_right) `` up to the baseline along x.  Rectified
pixels are an ideal pinhole (f_px, cx_px, cy_px) shared by both images, so
disparity d = u_left - u_right and depth Z = f B / d.  The non-central
CAHVORE is rectified for points at infinity (its pupil motion, millimetres, is
reported in ``residual``).  :func:`rectification` rectifies a rover's camera pair from its model,
:func:`rectify_pair` turns an original image pair into the rectified 8-bit images every stage matches on.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import cv2
import numpy as np

from pipeline.cameras.model import CameraModel
from pipeline.geometry.frames import invert_T

if TYPE_CHECKING:
    from pipeline.rover.model import RoverModel


@dataclass(frozen=True)
class EpipolarResidual:
    """Row disagreement (px) of the rectified images for points 2-20 m in front of the left camera."""

    rms_px: float
    max_px: float
    n_points: int


@dataclass
class Rectification:
    """A rectified pair: rotations, the shared pinhole, remap tables and the epipolar residual."""

    R1: np.ndarray  # p_rect = R1 (p_left - origin_left_m)
    R2: np.ndarray  # p_rect - (B, 0, 0) = R2 (p_right - centre of the right camera)
    f_px: float
    cx_px: float
    cy_px: float
    baseline_m: float
    maps_left: tuple[np.ndarray, np.ndarray]
    maps_right: tuple[np.ndarray, np.ndarray]
    size: tuple[int, int]  # (width, height)
    scale: int
    origin_left_m: np.ndarray  # rectified origin in the left camera frame (its perspective centre)
    residual: EpipolarResidual | None = None

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.f_px, 0.0, self.cx_px], [0.0, self.f_px, self.cy_px], [0.0, 0.0, 1.0]])


def _focal_px(cam: CameraModel) -> float:
    """Pixels per radian at the image centre (the finer of the two axes)."""
    c = np.array([[(cam.width_px - 1) / 2, (cam.height_px - 1) / 2]])
    d0 = cam.unproject(c)
    dx = cam.unproject(c + [1.0, 0.0])
    dy = cam.unproject(c + [0.0, 1.0])
    ang = lambda a, b: float(np.arccos(np.clip(np.sum(a * b), -1, 1)))  # noqa: E731
    return 1.0 / min(ang(d0, dx), ang(d0, dy))


def _far_point(cam: CameraModel, d: np.ndarray) -> np.ndarray:
    """A point along directions ``d`` from the camera centre, far for a non-central model."""
    return cam.centre_m + d * (1.0 if cam.kind in ("pinhole", "cahvor") else 1e3)


def rectify_points(rect: Rectification, cam: CameraModel, side: str, uv: np.ndarray) -> np.ndarray:
    """Rectified pixels (N, 2) of original pixels ``uv`` of ``cam`` (already scaled like ``rect``), ``side`` left/right."""
    R = rect.R1 if side == "left" else rect.R2
    d = cam.unproject(uv) @ R.T
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.stack([rect.f_px * d[:, 0] / d[:, 2] + rect.cx_px, rect.f_px * d[:, 1] / d[:, 2] + rect.cy_px], axis=1)


def _maps(cam: CameraModel, R: np.ndarray, f: float, cx: float, cy: float, size: tuple[int, int]):
    if cam.kind == "pinhole":  # OpenCV computes the same table (its distortion model is the pinhole's own)
        P = np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])
        return cv2.initUndistortRectifyMap(cam.K, cam.dist, R, P, size, cv2.CV_32FC1)
    w, h = size
    u, v = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    d = np.stack([(u - cx) / f, (v - cy) / f, np.ones_like(u)], axis=-1).reshape(-1, 3) @ R  # R^T d per row
    front = d @ cam.axis > 1e-6
    uv = np.full((d.shape[0], 2), -1.0)
    uv[front] = cam.project(_far_point(cam, d[front]))
    mx = uv[:, 0].reshape(h, w).astype(np.float32)
    my = uv[:, 1].reshape(h, w).astype(np.float32)
    return mx, my


def opencv_rectify(cl, cr, T_right_left: np.ndarray, downscale: int = 1, check: bool = True) -> Rectification:
    """A pinhole pair through OpenCV's ``stereoRectify`` (``CALIB_ZERO_DISPARITY``, ``alpha=0``: the rectified
    images show only valid pixels); same frames and fields as :func:`stereo_rectify`."""
    a, b = cl.scaled(downscale), cr.scaled(downscale)
    T = np.asarray(T_right_left, dtype=float)
    size = (a.width_px, a.height_px)
    R1, R2, P1, P2, *_ = cv2.stereoRectify(a.K, a.dist, b.K, b.dist, size, T[:3, :3].copy(), T[:3, 3].reshape(3, 1).copy(),
                                           flags=cv2.CALIB_ZERO_DISPARITY, alpha=0)
    ml = cv2.initUndistortRectifyMap(a.K, a.dist, R1, P1, size, cv2.CV_32FC1)
    mr = cv2.initUndistortRectifyMap(b.K, b.dist, R2, P2, size, cv2.CV_32FC1)
    rect = Rectification(R1, R2, float(P1[0, 0]), float(P1[0, 2]), float(P1[1, 2]), float(-P2[0, 3] / P2[0, 0]), ml, mr,
                         size, downscale, np.zeros(3))
    if check:
        rect.residual = epipolar_residual(rect, a, b, T)
    return rect


def rectify_pair_models(cam_left: CameraModel, cam_right: CameraModel, T_right_left: np.ndarray,
                        downscale: int = 1) -> Rectification:
    """The rectification the stereo stage uses: OpenCV's for a pinhole pair, the model-based one otherwise."""
    if cam_left.kind == "pinhole" and cam_right.kind == "pinhole":
        return opencv_rectify(cam_left, cam_right, T_right_left, downscale)
    return stereo_rectify(cam_left, cam_right, T_right_left, downscale)


def stereo_rectify(cam_left: CameraModel, cam_right: CameraModel, T_right_left: np.ndarray, downscale: int = 1,
                   check: bool = True) -> Rectification:
    """Rectify a pair of any camera models; ``T_right_left`` maps the left camera's frame to the right's.

    The rectified x axis is the baseline (left centre -> right centre); z is the
    mean of the two optical axes made perpendicular to it; f is the finer
    centre resolution of the two cameras, and (cx, cy) centre the left camera's
    axis in the image.  With ``check``, the epipolar residual is measured on points
    2-20 m in front of the left camera projected by the true models.
    """
    cl, cr = cam_left.scaled(downscale), cam_right.scaled(downscale)
    T_l_r = invert_T(np.asarray(T_right_left, dtype=float))
    R_l_r = T_l_r[:3, :3]
    c_l = cl.centre_m
    c_r = R_l_r @ cr.centre_m + T_l_r[:3, 3]
    b = c_r - c_l
    B = float(np.linalg.norm(b))
    if B <= 0:
        raise ValueError("the two camera centres coincide: no stereo baseline")
    x = b / B
    z = cl.axis + R_l_r @ cr.axis
    z = z - (z @ x) * x
    z /= np.linalg.norm(z)
    y = np.cross(z, x)
    R1 = np.vstack([x, y, z])
    R2 = R1 @ R_l_r
    f = min(_focal_px(cl), _focal_px(cr))
    size = (cl.width_px, cl.height_px)
    # centre the two optical axes between them, the same cx for both (zero disparity at infinity)
    al, ar = R1 @ cl.axis, R2 @ cr.axis
    cx = (size[0] - 1) / 2 - f * 0.5 * (al[0] / al[2] + ar[0] / ar[2])
    cy = (size[1] - 1) / 2 - f * 0.5 * (al[1] / al[2] + ar[1] / ar[2])
    ml = _maps(cl, R1, f, cx, cy, size)
    mr = _maps(cr, R2, f, cx, cy, size)
    rect = Rectification(R1, R2, float(f), float(cx), float(cy), B, ml, mr, size, downscale, c_l)
    if check:
        rect.residual = epipolar_residual(rect, cl, cr, T_right_left)
    return rect


def epipolar_residual(rect: Rectification, cl: CameraModel, cr: CameraModel, T_right_left: np.ndarray,
                      n: int = 400, seed: int = 0) -> EpipolarResidual:
    """Project points 2-20 m in front of the left camera into both images, rectify those pixels, compare rows."""
    rng = np.random.default_rng(seed)
    uv = np.column_stack([rng.uniform(0, cl.width_px - 1, n), rng.uniform(0, cl.height_px - 1, n)])
    P = cl.ray_origins(uv) + cl.unproject(uv) * rng.uniform(2.0, 20.0, n)[:, None]
    Pr = P @ T_right_left[:3, :3].T + T_right_left[:3, 3]
    ok = (cr.depth(Pr) > 0)
    uvr = cr.project(Pr[ok])
    ok_img = cr.in_image(uvr)
    a = rectify_points(rect, cl, "left", uv[ok][ok_img])
    b = rectify_points(rect, cr, "right", uvr[ok_img])
    dv = np.abs(a[:, 1] - b[:, 1])
    if not len(dv):
        return EpipolarResidual(float("nan"), float("nan"), 0)
    return EpipolarResidual(float(np.sqrt(np.mean(dv * dv))), float(dv.max()), len(dv))


def rectification(model: RoverModel, left: str, right: str, downscale: int = 1) -> Rectification:
    """The rectification of the rover's camera pair ``left`` / ``right`` (camera names of ``model``, a
    :class:`pipeline.rover.model.RoverModel`): both cameras sit on the mast head, so it does not depend on the
    mast angles."""
    cl, cr = model.camera(left), model.camera(right)
    return rectify_pair_models(cl, cr, model.T(cr.frame, cl.frame), downscale)


def to_u8(img: np.ndarray) -> np.ndarray:
    """8-bit matching image from uint8, uint16 (the high byte) or float in [0, 1]."""
    if img.dtype == np.uint8:
        return img
    if img.dtype == np.uint16:
        return (img >> 8).astype(np.uint8)
    return np.clip(np.rint(img * 255.0), 0, 255).astype(np.uint8)


def matching_image(rect: Rectification, img: np.ndarray) -> np.ndarray:
    """An original image as the matchers see it, not yet rectified: 8-bit (:func:`to_u8`), downsampled to
    ``rect.size`` (area average) when the rectification is scaled."""
    img = to_u8(img)
    if rect.scale > 1:
        img = cv2.resize(img, rect.size, interpolation=cv2.INTER_AREA)
    return img


def rectify_pair(rect: Rectification, left: np.ndarray | None, right: np.ndarray | None,
                 right_row_model_px=None):
    """The rectified uint8 images (:func:`matching_image`, then remapped: bilinear, 0 outside) of an original
    pair; a side given as None stays None.  ``right_row_model_px`` (a, b, c): the right image's rows moved by
    dy = a + b x + c y (:func:`shifted_maps`), the stereo stage's epipolar correction of a real pair."""
    maps_right = rect.maps_right if right_row_model_px is None else shifted_maps(rect.maps_right, right_row_model_px)
    out = []
    for img, (mx, my) in ((left, rect.maps_left), (right, maps_right)):
        out.append(None if img is None else cv2.remap(matching_image(rect, img), mx, my, cv2.INTER_LINEAR,
                                                      borderMode=cv2.BORDER_CONSTANT, borderValue=0))
    return out[0], out[1]


def shifted_maps(maps: tuple[np.ndarray, np.ndarray], model_px) -> tuple[np.ndarray, np.ndarray]:
    """Right remap tables moved so that the rectified right pixel (x, y) shows what (x, y - dy(x, y)) showed."""
    mx, my = maps
    h, w = mx.shape
    a, b, c = model_px
    X, Y = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    ys = (Y - (a + b * X + c * Y)).astype(np.float32)
    out = []
    for m in (mx, my):  # the tables are smooth: sample them at the moved rows; outside stays outside (-1)
        out.append(cv2.remap(m, X, ys, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=-1.0))
    return out[0], out[1]
