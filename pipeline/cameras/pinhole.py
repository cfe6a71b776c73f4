"""The OpenCV pinhole camera (k1, k2, p1, p2, k3): optical frame z forward, x toward +u, y toward +v;
pixel (0, 0) the centre of the top-left pixel (see :mod:`pipeline.cameras.model`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pipeline.cameras.model import CameraModel, scale_pixel
from pipeline.geometry.roi import WindowGrid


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
