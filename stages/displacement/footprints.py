"""Which pairs of the two stations see the same ground: predicted shared ground under the odometry prior.

A pair's footprint is the set of site cells (``footprint_cell_m``) its own
stereo points fall in: the previous station's pairs through its pose (which
defines the site frame), the new station's pairs through the odometry prior --
the footprints of the pairs on the two stations' DEMs.  A cell both see counts
as shared ground when SIFT can match it between the two views: the affine map
of the local ground (taken level) from one image to the other has a tilt
(ratio of its singular values) of at most ``max_tilt`` and a scale within
``max_scale_ratio`` (``pipeline.geometry.ground.ground_views``) -- views
from opposite sides at similar ranges qualify, oblique views from crossing
directions do not.  Guided matching (a small
window around a good prediction) reaches further: ``guided_max_tilt``.  The
shared ground is the number of such cells times the cell area.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.geometry.ground import ground_views
from pipeline.inputs.settings import DisplacementSettings

from .features3d import StationFeatures


@dataclass
class Footprint:
    pair: str
    keys: np.ndarray  # (K,) int64 cell keys, sorted
    centres: np.ndarray  # (K, 3) site, mean of the pair's points in each cell
    T_cam_site: np.ndarray  # the pair's left camera under the pose used
    f_px: float


@dataclass
class SharedGround:
    pair_from: str
    pair_to: str
    shared_m2: float  # matchable without a window (tilt <= max_tilt)
    guided_m2: float  # matchable in a window of a good estimate (tilt <= guided_max_tilt)
    weight_m2: float  # guided_m2 weighted by the stereo precision of the farther view, (near_m / range)^2 <= 1


def _keys(ne: np.ndarray, cell: float) -> np.ndarray:
    ij = np.floor(ne / cell).astype(np.int64)
    return (ij[:, 0] + (1 << 20)) * (1 << 21) + (ij[:, 1] + (1 << 20))


def footprints(st: StationFeatures, T_site_rover: np.ndarray, s: DisplacementSettings) -> list[Footprint]:
    """Each pair's footprint in site cells, through ``T_site_rover`` (the pose its DEM was built with)."""
    out = []
    for p in st.station.navcam.pairs:
        T_site_cam = T_site_rover @ st.T_rover_cam(p.id)
        T_cam_site = np.linalg.inv(T_site_cam)
        pts, _ = st.pair_points(p.id, max_range_m=s.footprint_max_range_m)
        if len(pts) == 0:
            out.append(Footprint(p.id, np.zeros(0, np.int64), np.zeros((0, 3)), T_cam_site, st.rect.f_px))
            continue
        site = pts @ T_site_rover[:3, :3].T + T_site_rover[:3, 3]
        key = _keys(site[:, :2], s.footprint_cell_m)
        uk, inv, cnt = np.unique(key, return_inverse=True, return_counts=True)
        cen = np.zeros((len(uk), 3))
        np.add.at(cen, inv, site)
        out.append(Footprint(p.id, uk, cen / cnt[:, None], T_cam_site, st.rect.f_px))
    return out


def shared_ground(fa: list[Footprint], fb: list[Footprint], s: DisplacementSettings) -> list[SharedGround]:
    """Shared ground of every (previous pair, new pair), largest first."""
    out = []
    area = s.footprint_cell_m**2
    for a in fa:
        for b in fb:
            common, ia, _ = np.intersect1d(a.keys, b.keys, assume_unique=True, return_indices=True)
            if len(common) == 0:
                out.append(SharedGround(a.pair, b.pair, 0.0, 0.0, 0.0))
                continue
            v = ground_views(a.T_cam_site, a.f_px, b.T_cam_site, b.f_px, a.centres[ia], s.near_m)
            g = v.matchable(s.guided_max_tilt, s.max_scale_ratio)
            out.append(SharedGround(a.pair, b.pair, float(np.sum(v.matchable(s.max_tilt, s.max_scale_ratio)) * area),
                                    float(g.sum() * area), float(np.sum(v.weight[g]) * area)))
    return sorted(out, key=lambda g: (-g.weight_m2, -g.shared_m2))
