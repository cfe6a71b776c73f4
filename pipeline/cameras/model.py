"""The one camera interface (SPEC §3).

Every stage works with a :class:`CameraModel`: ``project`` (points in the
camera's frame of the tree -> pixels, with d(u,v)/d(p)), ``unproject`` (pixels
-> unit rays in that frame), ``ray_origins`` (where the rays start: the
perspective centre, or for the non-central CAHVORE a point on the optical
axis), ``centre_m``, ``in_image`` and ``scaled`` (the same camera for an image
downsampled by an integer factor).  Implementations: :class:`PinholeCamera`
(OpenCV k1, k2, p1, p2, k3; ``K``/``dist`` for OpenCV calls) in :mod:`pipeline.cameras.pinhole`, and
``CahvorCamera`` / ``CahvoreCamera`` in :mod:`pipeline.cameras.cahvor`.

Optical frame of a pinhole camera (computer-vision convention): z along the
optical axis, x toward increasing column u, y toward increasing row v.  Pixel
(u, v) = (column, row) with (0, 0) the centre of the top-left pixel.  Points
in metres, pixels in px.
"""

from __future__ import annotations

import numpy as np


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
