"""The one camera interface (SPEC §3) and the OpenCV pinhole camera.

Every stage works with a :class:`CameraModel`: ``project`` (points in the
camera's frame of the tree -> pixels, with d(u,v)/d(p)), ``unproject`` (pixels
-> unit rays in that frame), ``ray_origins`` (where the rays start: the
perspective centre, or for the non-central CAHVORE a point on the optical
axis), ``centre_m``, ``in_image`` and ``scaled`` (the same camera for an image
downsampled by an integer factor).  Implementations: :class:`PinholeCamera`
(OpenCV k1, k2, p1, p2, k3; ``K``/``dist`` for OpenCV calls) here, and
``CahvorCamera`` / ``CahvoreCamera`` in :mod:`pipeline.cahvor`.

Optical frame of a pinhole camera (computer-vision convention): z along the
optical axis, x toward increasing column u, y toward increasing row v.  Pixel
(u, v) = (column, row) with (0, 0) the centre of the top-left pixel.  Points
in metres, pixels in px.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .roi import WindowGrid


class CameraModel:
    """Interface shared by every camera model; subclasses are frozen dataclasses.

    Each carries ``name``, ``frame`` (its frame in the rover tree), ``width_px``,
    ``height_px``, ``bit_depth``, ``min_range_m``, ``grid`` and ``default_block``.
    """

    kind = "abstract"
    name: str
    frame: str
    width_px: int
    height_px: int

    def project(self, p_cam: np.ndarray, jacobian: bool = False):  # pragma: no cover - interface
        """Pixels (N, 2) of points (N, 3) in ``frame``; with ``jacobian`` also d(u,v)/dp (N, 2, 3)."""
        raise NotImplementedError

    def unproject(self, uv: np.ndarray) -> np.ndarray:  # pragma: no cover - interface
        """Unit ray directions (N, 3) in ``frame`` for pixels (N, 2)."""
        raise NotImplementedError

    def ray_origins(self, uv: np.ndarray) -> np.ndarray:
        """Start points (N, 3) in ``frame`` of the rays of :meth:`unproject` (central: ``centre_m``)."""
        uv = np.atleast_2d(uv)
        return np.repeat(self.centre_m[None], uv.shape[0], 0)

    @property
    def centre_m(self) -> np.ndarray:
        """Perspective centre in ``frame`` (m)."""
        return np.zeros(3)

    @property
    def axis(self) -> np.ndarray:
        """Unit optical (pointing) axis in ``frame``."""
        return np.array([0.0, 0.0, 1.0])

    def depth(self, p_cam: np.ndarray) -> np.ndarray:
        """Distance (m) of points in front of the camera along its axis (> 0 means in front)."""
        return (np.atleast_2d(p_cam) - self.centre_m) @ self.axis

    def scaled(self, s: int) -> "CameraModel":  # pragma: no cover - interface
        raise NotImplementedError

    def in_image(self, uv: np.ndarray, margin_px: float = 0.0) -> np.ndarray:
        """True where pixel centres lie inside the image (edges at -0.5 and size-0.5)."""
        uv = np.atleast_2d(uv)
        return (
            (uv[:, 0] >= -0.5 + margin_px)
            & (uv[:, 0] <= self.width_px - 0.5 - margin_px)
            & (uv[:, 1] >= -0.5 + margin_px)
            & (uv[:, 1] <= self.height_px - 0.5 - margin_px)
        )


def scale_pixel(c_px: float, s: int) -> float:
    """A pixel coordinate of the full image in an image downsampled by ``s`` (pixel-centre convention)."""
    return (c_px + 0.5) / s - 0.5


def camera_from_spec(name: str, spec) -> CameraModel:
    """The camera of a config entry (:class:`pipeline.rover_config.CameraSpec`), any model kind."""
    if getattr(spec, "model", "pinhole") == "pinhole":
        return PinholeCamera.from_spec(name, spec)
    from .cahvor import cahvor_from_spec

    return cahvor_from_spec(name, spec)


@dataclass(frozen=True)
class PinholeCamera(CameraModel):
    """Intrinsics of one camera; ``frame`` is its optical frame in the rover tree."""

    kind = "pinhole"

    name: str
    frame: str
    width_px: int
    height_px: int
    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float
    distortion: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)
    bit_depth: int = 8
    min_range_m: float = 0.0
    grid: WindowGrid | None = field(default=None)
    default_block: tuple[int, int] = (2, 3)

    @classmethod
    def from_spec(cls, name: str, spec) -> "PinholeCamera":
        grid = None
        block = (2, 3)
        if spec.roi is not None:
            grid = WindowGrid(spec.width_px, spec.height_px, spec.roi.window_px)
            block = tuple(spec.roi.block_windows)
        return cls(name, spec.frame, spec.width_px, spec.height_px, spec.fx_px, spec.fy_px, spec.cx_px, spec.cy_px,
                   tuple(spec.distortion), spec.bit_depth, spec.min_range_m, grid, block)

    def scaled(self, s: int) -> "PinholeCamera":
        """The same camera for an image downsampled by ``s`` (pixel-centre convention kept)."""
        if s == 1:
            return self
        return PinholeCamera(self.name, self.frame, self.width_px // s, self.height_px // s, self.fx_px / s,
                             self.fy_px / s, scale_pixel(self.cx_px, s), scale_pixel(self.cy_px, s), self.distortion,
                             self.bit_depth, self.min_range_m)

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx_px, 0.0, self.cx_px], [0.0, self.fy_px, self.cy_px], [0.0, 0.0, 1.0]])

    @property
    def dist(self) -> np.ndarray:
        return np.array(self.distortion, dtype=float)

    # ------------------------------------------------------------------
    def _distort(self, x: np.ndarray, y: np.ndarray, jacobian: bool = False):
        k1, k2, p1, p2, k3 = self.distortion
        r2 = x * x + y * y
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
        yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
        if not jacobian:
            return xd, yd
        dr = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)  # d radial / d r2
        a = radial + 2.0 * x * x * dr + 2.0 * p1 * y + 6.0 * p2 * x
        b = 2.0 * x * y * dr + 2.0 * p1 * x + 2.0 * p2 * y
        d = radial + 2.0 * y * y * dr + 6.0 * p1 * y + 2.0 * p2 * x
        return xd, yd, a, b, b, d  # dxd/dx, dxd/dy, dyd/dx, dyd/dy

    def project(self, p_cam: np.ndarray, jacobian: bool = False):
        """Pixels (N, 2) of optical-frame points (N, 3); optionally d(u,v)/d(p) (N, 2, 3).

        Points must have z > 0 (in front); callers check that first.
        """
        p = np.atleast_2d(np.asarray(p_cam, dtype=float))
        X, Y, Z = p[:, 0], p[:, 1], p[:, 2]
        iz = 1.0 / Z
        x, y = X * iz, Y * iz
        if not jacobian:
            xd, yd = self._distort(x, y)
            return np.stack([self.fx_px * xd + self.cx_px, self.fy_px * yd + self.cy_px], axis=1)
        xd, yd, a, b, c, d = self._distort(x, y, jacobian=True)
        uv = np.stack([self.fx_px * xd + self.cx_px, self.fy_px * yd + self.cy_px], axis=1)
        J = np.empty((p.shape[0], 2, 3))
        # d(x,y)/d(X,Y,Z) = [[iz, 0, -x iz], [0, iz, -y iz]]
        J[:, 0, 0] = self.fx_px * a * iz
        J[:, 0, 1] = self.fx_px * b * iz
        J[:, 0, 2] = -self.fx_px * (a * x + b * y) * iz
        J[:, 1, 0] = self.fy_px * c * iz
        J[:, 1, 1] = self.fy_px * d * iz
        J[:, 1, 2] = -self.fy_px * (c * x + d * y) * iz
        return uv, J

    def unproject(self, uv: np.ndarray, iterations: int = 20) -> np.ndarray:
        """Unit rays (N, 3) in the optical frame for pixels (N, 2); Newton undistortion."""
        uv = np.atleast_2d(np.asarray(uv, dtype=float))
        xd = (uv[:, 0] - self.cx_px) / self.fx_px
        yd = (uv[:, 1] - self.cy_px) / self.fy_px
        x, y = xd.copy(), yd.copy()
        if any(self.distortion):
            for _ in range(iterations):
                fx, fy, a, b, c, d = self._distort(x, y, jacobian=True)
                ex, ey = fx - xd, fy - yd
                det = a * d - b * c
                dx = (d * ex - b * ey) / det
                dy = (-c * ex + a * ey) / det
                x -= dx
                y -= dy
                if np.max(np.abs(dx) + np.abs(dy)) < 1e-15:
                    break
        rays = np.stack([x, y, np.ones_like(x)], axis=1)
        return rays / np.linalg.norm(rays, axis=1, keepdims=True)
