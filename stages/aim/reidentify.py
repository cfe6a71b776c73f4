"""Re-identification of a handed-over target: its neighbourhood on its own station's orthoimage found on the new
station's (issue 30 item 5).

A target catalogued at an earlier station carries that station's far-field stereo error (centimetres at 8 m
with small navcams): where it sits on that station's DOM is where that station's stereo put it, and a scientist
picks it there.  The same ground seen from the new station, nearer, is placed better.  So the DOM patch around
the catalogued point (a square of ``patch_m``, or ``patch_per_range`` times the earlier station's range to it
when larger: the DOM is coarser there, on the earlier station's DEM grid) is searched for on the new
station's DOM, resampled into the earlier station's axes through the predicted relation of the two DEM frames
(the connection the hand-off uses), over the prediction's 3-sigma (the connection's and the pick's); the
normalised cross-correlation's peak (sub-cell by a parabola on each axis) moves the target by the offset found.
The target's position is then the new station's: its DOM position, its DEM height.

Before the match each DOM is smeared as the other's navcams smear theirs: a navcam pixel covers a long stretch of
ground along the line of sight in the far field (20 cm at 11 m with 512-px navcams), so the earlier DOM is a
blurred, anisotropic view of what the new one shows sharp; matching the two as they are biases the peak.

The match is refused -- the caller falls back to the catalogue position and says so -- when it is ambiguous:
the peak below ``min_score``, a second peak (outside ``exclusion_m`` of the first) within ``min_gap`` of it,
too little of the patch with DOM on either station, or the offset outside the prediction's 3-sigma.

Sigma of the position found, per axis: the peak's localisation, from the correlation surface's curvature kappa
(1/cell^2) at the peak of height rho over the patch's independent samples (its cells over the correlation
area 2 pi / kappa): ``sigma^2 = 2 pi (1 - rho) / (rho kappa^2 n)`` cells^2, at least ``floor_cells``; then
where each DOM puts the ground: one far-field navcam pixel of the earlier DOM (its ground length along the
line of sight L, uniform: L^2 / 12), half a pixel of the new one (L^2 / 4) and half the new DEM's resolution.
(On the simulated traverses, bench_traverse_handoff: position errors 1.0-3.5 cm against sigmas of 2.7-4.4 cm.)
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from pipeline.geometry.frames import transform_points
from pipeline.products.terrain import TerrainProducts


@dataclass(frozen=True)
class ReidSettings:
    patch_m: float = 1.2  # side of the square patch around the target (m), at least
    patch_per_range: float = 0.2  # and this times the earlier station's range to the target (its DOM is coarser far)
    cell_m: float | None = None  # resampling cell (None: the coarser of the two DEM grids)
    min_score: float = 0.5  # the peak's normalised cross-correlation
    min_gap: float = 0.08  # the peak over the second peak
    exclusion_m: float = 0.15  # the second peak is sought this far from the first
    min_valid: float = 0.7  # the part of the patch with DOM (both stations)
    max_search_m: float = 1.0  # the search half-width at most (m)
    min_search_m: float = 0.1  # and at least
    floor_cells: float = 0.3
    match_smear: bool = True  # smear each DOM by the other's navcam pixel along the line of sight before matching


#: the settings a hand-off re-identifies with
DEFAULT_REID = ReidSettings()


@dataclass
class Reidentified:
    """The outcome: ``found`` with the target's horizontal position in the new DEM's frame (N, E; m) and its
    2x2 covariance, or not, with the reason (the caller keeps the catalogue position)."""

    found: bool
    reason: str
    ne_m: np.ndarray | None = None
    cov2_m2: np.ndarray | None = None
    detail: dict = field(default_factory=dict)


def _sample(terrain: TerrainProducts, n: np.ndarray, e: np.ndarray) -> np.ndarray:
    return terrain.dom_at(n.ravel(), e.ravel()).reshape(n.shape)


def _view(terrain: TerrainProducts, p: np.ndarray) -> tuple[np.ndarray, float] | None:
    """(the horizontal unit direction from the navcams to ``p`` (N, E), the ground length of one navcam pixel along
    it, m) on a station's DEM; None without a recorded viewpoint."""
    if terrain.view_head_neu_m is None:
        return None
    L = terrain.pixel_footprint_at(float(p[0]), float(p[1]))
    d = np.array([p[0] - terrain.view_head_neu_m[0], p[1] - terrain.view_head_neu_m[1]], float)
    if L is None or np.linalg.norm(d) < 1e-6:
        return None
    return d / np.linalg.norm(d), float(L)


def _smear(img: np.ndarray, direction: np.ndarray, length_m: float, cell: float) -> np.ndarray:
    """``img`` (rows north, cols east, ``cell`` m) smeared along ``direction`` (N, E) as a navcam pixel of ground
    length ``length_m`` smears a DOM: a Gaussian of sigma length/sqrt(12) along it, a fraction of a cell across."""
    sa, sc = length_m / np.sqrt(12.0), 0.3 * cell
    if sa <= 0.5 * cell:
        return img
    r = int(np.ceil(3 * sa / cell))
    gi, gj = np.meshgrid(np.arange(-r, r + 1) * cell, np.arange(-r, r + 1) * cell, indexing="ij")
    along = gi * direction[0] + gj * direction[1]
    across = -gi * direction[1] + gj * direction[0]
    k = np.exp(-0.5 * ((along / sa) ** 2 + (across / sc) ** 2)).astype(np.float32)
    return cv2.filter2D(img, -1, k / k.sum(), borderType=cv2.BORDER_REFLECT)


def _parabola(c: np.ndarray, i: int, j: int) -> tuple[float, float, float, float]:
    """Sub-cell offsets (di, dj) of the peak at (i, j) and the curvatures along each axis (1/cell^2)."""
    def one(a, b, m):
        k = 2 * b - a - m
        return (0.5 * (m - a) / k if k > 1e-9 else 0.0), max(k, 1e-9)

    di, ki = one(c[i - 1, j], c[i, j], c[i + 1, j]) if 0 < i < c.shape[0] - 1 else (0.0, 1e-9)
    dj, kj = one(c[i, j - 1], c[i, j], c[i, j + 1]) if 0 < j < c.shape[1] - 1 else (0.0, 1e-9)
    return float(np.clip(di, -0.5, 0.5)), float(np.clip(dj, -0.5, 0.5)), ki, kj


def reidentify(terrain_from: TerrainProducts, p_from: np.ndarray, terrain_to: TerrainProducts,
               T_to_from: np.ndarray, cov2_pred_m2: np.ndarray, s: ReidSettings = DEFAULT_REID,
               range_from_m: float | None = None) -> Reidentified:
    """Find the earlier station's DOM patch around ``p_from`` (its DEM frame, NED m) on the new station's DOM.

    ``T_to_from`` maps the earlier DEM frame into the new one (predicted); ``cov2_pred_m2`` is the predicted
    position's horizontal covariance (the new DEM's N, E), which sets the search window and the gate;
    ``range_from_m``, the earlier station's range to the target, widens the patch (``patch_per_range``)."""
    p_from = np.asarray(p_from, float)
    cell = s.cell_m or max(terrain_from.grid.cell_m, terrain_to.grid.cell_m)
    patch = max(s.patch_m, s.patch_per_range * range_from_m if range_from_m else 0.0)
    half = int(np.ceil(0.5 * patch / cell))
    R2 = T_to_from[:2, :2]
    cov_from = R2.T @ cov2_pred_m2 @ R2  # in the earlier frame's axes (the search runs there)
    sig = np.sqrt(np.clip(np.diag(cov_from), 0, None))
    rad = np.clip(3.0 * sig + 2 * cell, s.min_search_m, s.max_search_m)
    ri, rj = (int(np.ceil(r / cell)) for r in rad)
    det = {"patch_m": round(2 * half * cell, 3), "cell_m": cell, "search_m": [round(float(r), 3) for r in rad]}
    # the template: the earlier DOM around the target, on a grid in its axes
    a = np.arange(-half, half + 1) * cell
    tn, te = np.meshgrid(p_from[0] + a, p_from[1] + a, indexing="ij")
    tmpl = _sample(terrain_from, tn, te)
    # the search image: the new DOM sampled at the earlier frame's grid points (moved into the new frame); their
    # heights are the earlier DEM's (a DOM is orthographic: the height only tilts a point by the frames' small tilt)
    bi, bj = np.arange(-half - ri, half + ri + 1) * cell, np.arange(-half - rj, half + rj + 1) * cell
    sn, se = np.meshgrid(p_from[0] + bi, p_from[1] + bj, indexing="ij")
    h = terrain_from.height_at(sn.ravel(), se.ravel())
    h = np.where(np.isfinite(h), h, -p_from[2])
    q = transform_points(T_to_from, np.column_stack([sn.ravel(), se.ravel(), -h]))
    img = terrain_to.dom_at(q[:, 0], q[:, 1]).reshape(sn.shape)
    vt = np.isfinite(tmpl)
    det["template_valid"] = round(float(vt.mean()), 3)
    if vt.mean() < s.min_valid:
        return Reidentified(False, f"the earlier station's DOM covers {100 * vt.mean():.0f} % of the patch around the "
                            f"target (at least {100 * s.min_valid:.0f} % needed)", detail=det)
    vi = np.isfinite(img)
    if vi.mean() < 0.3:
        return Reidentified(False, f"the new station's DOM covers {100 * vi.mean():.0f} % of the search area", detail=det)
    t32 = np.where(vt, tmpl, np.nanmean(tmpl)).astype(np.float32)
    i32 = np.where(vi, img, np.nanmean(img) if vi.any() else 0.0).astype(np.float32)
    if float(t32.std()) < 1e-4:
        return Reidentified(False, "the patch around the target has no texture on the earlier station's DOM",
                            detail=det)
    # each DOM is smeared along its own navcams' line of sight by a pixel's ground length (long in the far
    # field): each is smeared by the other's too, so that both show the ground alike
    view_f = view_t = None
    if s.match_smear:
        view_f = _view(terrain_from, p_from)
        view_t = _view(terrain_to, transform_points(T_to_from, p_from))
        if view_f is not None and view_t is not None:
            i32 = _smear(i32, view_f[0], view_f[1], cell)
            t32 = _smear(t32, R2.T @ view_t[0], view_t[1], cell)
            det["smear_m"] = [round(view_f[1], 3), round(view_t[1], 3)]
    cc = cv2.matchTemplate(i32, t32, cv2.TM_CCOEFF_NORMED)
    cov_valid = cv2.matchTemplate(vi.astype(np.float32), vt.astype(np.float32), cv2.TM_CCORR) / vt.sum()
    cc = np.where(cov_valid >= s.min_valid, cc, -1.0)
    # offsets within the prediction's 3-sigma ellipse only (the gate), else the correlation counts nowhere
    oi, oj = np.meshgrid(np.arange(-ri, ri + 1) * cell, np.arange(-rj, rj + 1) * cell, indexing="ij")
    P = np.linalg.inv(cov_from + (2 * cell) ** 2 * np.eye(2))
    inside = P[0, 0] * oi**2 + 2 * P[0, 1] * oi * oj + P[1, 1] * oj**2 <= 9.0
    c = np.where(inside, cc, -1.0)
    i, j = np.unravel_index(int(np.argmax(c)), c.shape)
    best = float(c[i, j])
    far = np.hypot(oi - oi[i, j], oj - oj[i, j]) > s.exclusion_m
    second = float(c[far].max()) if far.any() else -1.0
    det.update(score=round(best, 3), second=round(second, 3), valid=round(float(cov_valid[i, j]), 3))
    if best < s.min_score:
        return Reidentified(False, f"low score: the best match correlates {best:.2f} (at least {s.min_score:g} needed)",
                            detail=det)
    if best - second < s.min_gap:
        return Reidentified(False, f"ambiguous: a second peak {second:.2f} within {s.min_gap:g} of the best {best:.2f}, "
                            f"more than {s.exclusion_m:g} m away", detail=det)
    di, dj, ki, kj = _parabola(cc, i, j)
    off = np.array([oi[i, j] + di * cell, oj[i, j] + dj * cell])
    n_cells = float(vt.sum())
    var = [max(s.floor_cells**2, 2 * np.pi * (1 - best) / (best * k * k * n_cells)) * cell**2 for k in (ki, kj)]
    ne_from = p_from[:2] + off
    q = transform_points(T_to_from, np.array([ne_from[0], ne_from[1], p_from[2]]))
    res = terrain_to.resolution_at(q[0], q[1])
    place = (0.5 * res) ** 2
    if s.match_smear and view_f is not None and view_t is not None:
        place += view_f[1] ** 2 / 12 + view_t[1] ** 2 / 4
    cov2 = R2 @ np.diag(var) @ R2.T + place * np.eye(2)
    det.update(offset_m=[round(float(x), 4) for x in off], sigma_m=round(float(np.sqrt(np.trace(cov2) / 2)), 4),
               offset_sigma_pred=round(float(np.sqrt(off @ P @ off)), 2))
    return Reidentified(True, f"re-identified on this station's DOM (score {best:.2f}, next {second:.2f}), moved "
                        f"{100 * float(np.hypot(*off)):.1f} cm from the catalogue position", q[:2], cov2, det)
