"""The types of a station's feature product (``pipeline.products.features`` computes it; ``artifacts`` stores it).

Kept apart from the computation so that the stages that store or read other artifacts do not depend on how
features are extracted (a change of the extraction makes only ``features`` and what reads it stale).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

#: the frame of ``p_rover`` (the product's index names it)
FRAME = "rover"
#: the image the keypoints are on
IMAGE = "left navcam image, not rectified, at the stereo stage's scale (pixel-centre origin)"


@dataclass(frozen=True)
class FeatureParams:
    """How a station's features are extracted: what a product must match to be reused."""

    max_features: int = 16000  # SIFT keypoints per left image (COLMAP's max_num_features)
    downscale: int = 1  # SIFT on the image downsampled by this (keypoints scaled back)
    sigma_disp_px: float = 0.2  # the disparity sigma behind ``sigma_m``
    refine_disparity: bool = True  # disparities refined to sub-pixel by a patch (Lucas-Kanade)
    min_ncc: float = 0.8  # ... and dropped where the patch correlates below this

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass
class PairKeypoints:
    """One pair's features, all its keypoints (the arrays and their units: ``pipeline.products.features``)."""

    pair: str
    keypoints: np.ndarray  # (N, 4) float64
    descriptors: np.ndarray  # (N, 128) uint8
    rect_uvd: np.ndarray  # (N, 3) float64
    p_rover: np.ndarray  # (N, 3) float64, NaN without a disparity
    sigma_m: np.ndarray  # (N,)
    range_m: np.ndarray  # (N,)

    @property
    def valid(self) -> np.ndarray:
        """(N,) bool: keypoints with a 3-D point."""
        return np.isfinite(self.rect_uvd[:, 2])

    def __len__(self) -> int:
        return len(self.keypoints)


@dataclass
class FeatureIndex:
    """A stored feature product's index (``features.json``): how it was extracted and what it holds."""

    params: FeatureParams
    image_size: tuple[int, int]  # (width, height) px of the images the keypoints are on
    frame: str  # the frame of p_rover
    keypoints: dict[str, int]  # per pair
    with_point: dict[str, int]  # per pair: keypoints with a 3-D point

    def as_dict(self) -> dict:
        return {"format": 1, "frame": self.frame, "image": IMAGE, "image_size": list(self.image_size),
                "params": self.params.as_dict(),
                "pairs": {p: {"keypoints": n, "with_point": self.with_point[p]} for p, n in self.keypoints.items()}}
