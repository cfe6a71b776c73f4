"""What the plan expects the MSCam to see, drawn from the rebuilt terrain (DEM + DOM), never from truth.

Shared by the report stage and the picking page (``pipeline.app.server``):
``footprint`` is where the ROI block's edge rays meet the DEM (site N, E in m),
``mscam_render`` renders the MSCam frame (DOM reflectance, NaN = nodata),
``mscam_preview`` draws it with the window grid and numbers, the block, aim and prediction,
``to_dom_px`` maps site (N, E) to pixels of the north-up DOM image.
"""

from __future__ import annotations

import cv2
import numpy as np

from pipeline.products.terrain import TerrainProducts
from pipeline.rover.model import RoverModel

from .grey_raster import grey_rgb

NUMBER_FONT, NUMBER_SCALE = cv2.FONT_HERSHEY_SIMPLEX, 0.4
NUMBER_OFFSET_PX = (4, 14)  # baseline-left of a window's number from the window's top-left corner (preview px)
LABEL_FONT, LABEL_SCALE = cv2.FONT_HERSHEY_SIMPLEX, 0.6
LABEL_OFFSET_PX = (8, 10)  # baseline-left of the target's name from the bottom-left corner (preview px)


def outlined_text(img: np.ndarray, text: str, org: tuple[int, int], font: int, scale: float, colour,
                  line_type: int = cv2.LINE_8) -> None:
    """Draw ``text`` (1 px strokes) on the BGR ``img`` in place, with a 1-px black outline around the same glyphs.

    The outline is the glyphs' mask dilated by one pixel, not the text drawn again with thicker strokes:
    OpenCV's Hershey fonts advance each glyph by the stroke thickness, so a thick copy drifts off the thin one.
    """
    (w, h), base = cv2.getTextSize(text, font, scale, 1)
    x0, y0 = max(org[0] - 3, 0), max(org[1] - h - 3, 0)  # the text's box with room for the outline and AA
    x1, y1 = min(org[0] + w + 4, img.shape[1]), min(org[1] + base + 4, img.shape[0])
    if x0 >= x1 or y0 >= y1:
        return
    sub = img[y0:y1, x0:x1]
    mask = np.zeros(sub.shape[:2], np.uint8)
    cv2.putText(mask, text, (org[0] - x0, org[1] - y0), font, scale, 255, 1, line_type)
    a = mask.astype(np.float32)[..., None] / 255.0
    ring = cv2.dilate(mask, np.ones((3, 3), np.uint8)).astype(np.float32)[..., None] / 255.0
    out = sub.astype(np.float32) * (1.0 - ring)  # the outline: black
    out = out * (1.0 - a) + np.asarray(colour, np.float32) * a
    sub[...] = np.round(out).astype(img.dtype)


def to_dom_px(terrain: TerrainProducts, ne: np.ndarray) -> np.ndarray:
    i, j = terrain.grid.ij_of(ne[:, 0], ne[:, 1])
    return np.column_stack([j, terrain.grid.n_north - 1 - i])  # (x = col, y = row) of the north-up image


def footprint(model: RoverModel, terrain: TerrainProducts, T_site_rover: np.ndarray, cmd: dict, n: int = 24):
    """Site (N, E) polygon where the ROI block's edge rays meet the DEM (None where they miss)."""
    cam = model.mscam
    u0, u1, v0, v1 = cmd["mscam"]["block"]["edges_px"]
    t = np.linspace(0, 1, n, endpoint=False)
    edge = np.concatenate([np.column_stack([u0 + (u1 - u0) * t, np.full(n, v0)]),
                           np.column_stack([np.full(n, u1), v0 + (v1 - v0) * t]),
                           np.column_stack([u1 - (u1 - u0) * t, np.full(n, v1)]),
                           np.column_stack([np.full(n, u0), v1 - (v1 - v0) * t])])
    T = T_site_rover @ model.T_rover(cam.frame, cmd["mast"]["yaw_deg"], cmd["mast"]["pitch_deg"])
    d = cam.unproject(edge) @ T[:3, :3].T
    hit = terrain.cast(T[:3, 3], d)
    ok = np.isfinite(hit)
    if ok.sum() < 3:
        return None
    return (T[:3, 3] + d[ok] * hit[ok, None])[:, :2]


def _samples(cam, step: int) -> tuple[np.ndarray, np.ndarray]:
    """MSCam pixel centres (u, v) that :func:`mscam_render` samples, as (rows, cols) grids."""
    return np.meshgrid(np.arange(step / 2 - 0.5, cam.width_px, step), np.arange(step / 2 - 0.5, cam.height_px, step))


def mscam_rays(model: RoverModel, step: int = 4) -> np.ndarray:
    """Unit rays (MSCam optical frame) of the pixels :func:`mscam_render` samples, row-major, (H/step * W/step, 3)."""
    u, v = _samples(model.mscam, step)
    return model.mscam.unproject(np.column_stack([u.ravel(), v.ravel()]))


def mscam_render(model: RoverModel, terrain: TerrainProducts, T_site_rover: np.ndarray, cmd: dict,
                 step: int = 4, rays: np.ndarray | None = None) -> np.ndarray:
    """The MSCam frame at 1/step resolution: DOM reflectance (0-1) where each pixel's ray meets the DEM.

    Pixel (r, c) is the ray through MSCam pixel (u, v) = (c*step + step/2 - 0.5, r*step + step/2 - 0.5);
    NaN where the ray misses the DEM or the DOM has no data there.  ``rays``: :func:`mscam_rays` of the
    same model and step, when many commands are rendered.
    """
    cam = model.mscam
    shape = _samples(cam, step)[0].shape
    T = T_site_rover @ model.T_rover(cam.frame, cmd["mast"]["yaw_deg"], cmd["mast"]["pitch_deg"])
    d = (mscam_rays(model, step) if rays is None else rays) @ T[:3, :3].T
    t = terrain.cast(T[:3, 3], d)
    img = np.full(t.shape, np.nan, np.float32)
    ok = np.isfinite(t)
    P = T[:3, 3] + d[ok] * t[ok, None]
    img[ok] = terrain.dom_at(P[:, 0], P[:, 1])
    return img.reshape(shape)


def mscam_preview(model: RoverModel, terrain: TerrainProducts, T_site_rover: np.ndarray, cmd: dict, step: int = 4,
                  render: np.ndarray | None = None) -> np.ndarray:
    """BGR picture of :func:`mscam_render` (nodata striped pale blue) with the window grid and numbers (1-64),
    the ROI block (green), the aim point (cyan +) and the predicted target (red x)."""
    cam = model.mscam
    img = mscam_render(model, terrain, T_site_rover, cmd, step) if render is None else render
    rgb = cv2.cvtColor(grey_rgb(img, period_px=8), cv2.COLOR_RGB2BGR)
    w = cam.grid.window_px // step
    for k in range(1, cam.grid.n_cols):
        cv2.line(rgb, (k * w, 0), (k * w, rgb.shape[0]), (90, 90, 90), 1)
    for k in range(1, cam.grid.n_rows):
        cv2.line(rgb, (0, k * w), (rgb.shape[1], k * w), (90, 90, 90), 1)
    inside = set(cmd["mscam"]["roi_windows"])
    for r in range(cam.grid.n_rows):
        for c in range(cam.grid.n_cols):
            k = cam.grid.number(r, c)
            org = (c * w + NUMBER_OFFSET_PX[0], r * w + NUMBER_OFFSET_PX[1])
            outlined_text(rgb, str(k), org, NUMBER_FONT, NUMBER_SCALE, (0, 230, 0) if k in inside else (255, 255, 255))
    u0, u1, v0, v1 = (np.array(cmd["mscam"]["block"]["edges_px"]) + 0.5) / step
    cv2.rectangle(rgb, (int(u0), int(v0)), (int(u1) - 1, int(v1) - 1), (0, 220, 0), 2)
    a = np.array(cmd["mscam"]["aim_px"]) / step
    cv2.drawMarker(rgb, (int(a[0]), int(a[1])), (255, 255, 0), cv2.MARKER_CROSS, 16, 1)
    p = np.array(cmd["mscam"]["predicted_target_px"]) / step
    cv2.drawMarker(rgb, (int(p[0]), int(p[1])), (40, 40, 255), cv2.MARKER_TILTED_CROSS, 12, 1)
    outlined_text(rgb, cmd["target_id"], (LABEL_OFFSET_PX[0], rgb.shape[0] - LABEL_OFFSET_PX[1]), LABEL_FONT,
                  LABEL_SCALE, (0, 255, 255), cv2.LINE_AA)
    return rgb
