"""Cross-station refinement: each new-station keypoint moved to where the previous station's keypoint sits.

SIFT finds a ground spot again under the view change between two stations, but
not to the same sub-pixel: the detector's centre moves with the perspective
(the look-back sees the ground foreshortened differently, at another scale).
Here the previous station's patch around its keypoint -- the point whose 3-D
position its own stereo measured -- is resampled as the new station sees it
(the affine of the local ground plane -- the previous station's DEM normal there --
between the two rectified left cameras at the current pose estimate) and matched
in the new station's rectified left image by Lucas-Kanade (translation only,
``pipeline.formats.features.refine_shift``); the new keypoint's disparity is then refined
again at the moved pixel.  A link whose patch does not correlate keeps nothing:
it is dropped.  Frames: site NED; rectified pixels as ``features3d`` keeps them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.formats.features import refine_shift
from pipeline.geometry.frames import invert_T
from pipeline.geometry.ground import ground_affine

from .features3d import StationFeatures


@dataclass
class Refined:
    """The moved new-station observations of the links (rectified u, v, disparity px), NaN where dropped."""

    uvd: np.ndarray  # (n, 3)
    ncc: np.ndarray  # (n,) of the cross-station patch
    moved_px: np.ndarray  # (n,) how far the keypoint moved


def tangents_of(normals: np.ndarray) -> np.ndarray:
    """(n, 3, 2) two unit site vectors spanning the plane of each site normal ``normals`` (n, 3)."""
    nz = normals / np.linalg.norm(normals, axis=1, keepdims=True)
    ref = np.where(np.abs(nz[:, 1:2]) < 0.9, [[0.0, 1.0, 0.0]], [[1.0, 0.0, 0.0]])
    a = np.cross(nz, ref)
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b = np.cross(nz, a)
    return np.stack([a, b], axis=2)


def ground_normals(terrain, X: np.ndarray, step_m: float = 0.05) -> np.ndarray:
    """(n, 3) unit site normals (NED, pointing down-up as the DEM's gradient says) of the DEM at points ``X``
    (n, 3), by central differences over ``step_m``; where the DEM has no height there, the mean plane of the
    points."""
    n, e = X[:, 0], X[:, 1]
    dn = (terrain.height_at(n + step_m, e) - terrain.height_at(n - step_m, e)) / (2 * step_m)
    de = (terrain.height_at(n, e + step_m) - terrain.height_at(n, e - step_m)) / (2 * step_m)
    G = np.column_stack([X[:, :2], np.ones(len(X))])
    c = np.linalg.lstsq(G, X[:, 2], rcond=None)[0]  # down = c0 N + c1 E + c2 (height up = -down)
    bad = ~(np.isfinite(dn) & np.isfinite(de))
    dn, de = np.where(bad, -c[0], dn), np.where(bad, -c[1], de)
    # height h(N, E): the surface D + h = 0 has the normal (dh/dN, dh/dE, 1)
    nrm = np.column_stack([dn, de, np.ones(len(X))])
    return nrm / np.linalg.norm(nrm, axis=1, keepdims=True)


def station_normals(st: StationFeatures, X_site: np.ndarray, T_site_rover: np.ndarray) -> np.ndarray:
    """(n, 3) unit normals of station ``st``'s DEM at site points ``X_site`` (n, 3), the station posed at
    ``T_site_rover``: looked up in the DEM's own frame (the pose it was built with, ``st.T_site_rover_dem``: its
    telemetry, while a corrected pose -- a traverse graph's, the previous day's displacement -- may be metres
    and degrees away) and turned back into ``T_site_rover``'s site axes."""
    M = st.T_site_rover_dem @ invert_T(T_site_rover)  # site under T_site_rover -> the DEM's site
    return ground_normals(st.terrain, X_site @ M[:3, :3].T + M[:3, 3]) @ M[:3, :3]  # R^T n, row by row


def refine_links(A: StationFeatures, B: StationFeatures, links: list[tuple[str, int, str, int]], X_site: np.ndarray,
                 T_site_A: np.ndarray, T_site_B: np.ndarray, normals_site: np.ndarray, half: int = 7,
                 min_ncc: float = 0.8, max_step_px: float = 4.0) -> Refined:
    """Move each link's (A pair, A keypoint, B pair, B keypoint) B keypoint onto A's, in B's rectified image.

    ``X_site`` (n, 3): the links' points (site, from A's stereo); ``T_site_B``: the current estimate;
    ``normals_site`` (n, 3): the ground's normal at each point (site, unit: ``ground_normals``)."""
    n = len(links)
    out = Refined(np.full((n, 3), np.nan), np.full(n, np.nan), np.full(n, np.nan))
    groups: dict[tuple[str, str], list[int]] = {}
    for j, (pa, _, pb, _) in enumerate(links):
        groups.setdefault((pa, pb), []).append(j)
    tang = tangents_of(normals_site)
    for (pa, pb), js in groups.items():
        js = np.array(js)
        fa, fb = A.pair(pa), B.pair(pb)
        ia = np.array([links[j][1] for j in js])
        ib = np.array([links[j][3] for j in js])
        Ta = invert_T(T_site_A @ A.T_rover_rect(pa))
        Tb = invert_T(T_site_B @ B.T_rover_rect(pb))
        Ja = ground_affine(Ta, A.rect.f_px, X_site[js], tang[js])
        Jb = ground_affine(Tb, B.rect.f_px, X_site[js], tang[js])
        det = np.linalg.det(Jb)
        seen = np.abs(det) > 1e-9  # ground seen edge-on: no affine, no refinement
        Jb[~seen] = np.eye(2)
        M = Ja @ np.linalg.inv(Jb)  # B offset -> A offset
        left_a, _ = A.rectified(pa)
        left_b, _ = B.rectified(pb)
        uva, uvb = fa.rect_uvd[ia, :2], fb.rect_uvd[ib, :2]
        s, ncc = refine_shift(left_a, left_b, uva, uvb - uva, half=half, affine=M, max_step_px=max_step_px,
                              iters=int(np.ceil(2 * max_step_px)) + 6)
        new = uva + s
        ok = np.isfinite(s[:, 0]) & (ncc >= min_ncc) & seen
        d = np.full(len(js), np.nan)
        if ok.any():
            d[ok] = B.refined_disparity(pb, new[ok], fb.rect_uvd[ib[ok], 2])
        ok &= np.isfinite(d)
        out.uvd[js[ok]] = np.column_stack([new[ok], d[ok]])
        out.ncc[js] = ncc
        out.moved_px[js[ok]] = np.hypot(*(new[ok] - uvb[ok]).T)
    return out
