"""The report's MSCam preview figure: what the plan expects the MSCam to see, annotated.

The picture is :func:`.mscam_view.mscam_render` (the rebuilt DEM textured with
the DOM, never truth) on axes of MSCam pixels (u right, v down, (0, 0) the
centre of the top-left pixel), with the ROI window grid and every window's
number (1-64, row-major; the block's in green), the commanded block outlined,
the aim point, the predicted target pixel with its 3-sigma extent, nodata
striped pale blue, and a title naming the target, yaw/pitch and range.
Artists carry ``gid``s (``block``, ``aim``, ``predicted``, ``three_sigma``,
``window_numbers``: one glyph path per window, in window order).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from matplotlib.collections import PathCollection
from matplotlib.figure import Figure
from matplotlib.font_manager import FontProperties
from matplotlib.lines import Line2D
from matplotlib.patches import Ellipse, Patch, Rectangle
from matplotlib.path import Path
from matplotlib.textpath import TextPath
from matplotlib.transforms import Affine2D

from pipeline.rover.model import RoverModel

from .grey_raster import NODATA_RGB, NODATA_STRIPE_RGB, grey_rgb

DPI = 100
FONT = FontProperties(family="DejaVu Sans", weight="bold")


def mscam_title(cmd: dict) -> str:
    m, e = cmd["mast"], cmd["aiming_error"]
    flow = "hand-over, cross-station" if cmd["flow"] == "cross_station" else "same station"
    lo, hi = cmd["allowed_range_m"]
    return (f"{cmd['target_id']} ({flow}): yaw {m['yaw_deg']:+.3f}°, pitch {m['pitch_deg']:+.3f}°, "
            f"range {cmd['range_m']:.2f} m (allowed {lo:g}–{hi:g} m)\n"
            f"windows {','.join(map(str, cmd['mscam']['roi_windows']))}; 3σ {e['three_sigma_deg']:.2f}° "
            f"(±{e['three_sigma_px'][0]:.0f} × ±{e['three_sigma_px'][1]:.0f} px); margin u {e['margin_px'][0]:.0f}, "
            f"v {e['margin_px'][1]:.0f} px" + ("  FLAGGED" if e["flagged"] else ""))


def draw_mscam_figure(model: RoverModel, cmd: dict, render: np.ndarray) -> Figure:
    """The annotated figure of one command (not saved); ``render`` from :func:`.mscam_view.mscam_render`."""
    cam = model.mscam
    grid = cam.grid
    W, H = cam.width_px, cam.height_px
    # fixed layout (one draw to save): the picture at one display pixel per rendered pixel
    rows, cols = render.shape
    aw, ah = cols / DPI, rows / DPI
    fw, fh = aw + 1.45, ah + 1.75
    fig = Figure(figsize=(fw, fh), dpi=DPI)
    ax = fig.add_axes((0.85 / fw, 1.15 / fh, aw / fw, ah / fh))
    ax.imshow(grey_rgb(render, period_px=8), extent=(-0.5, W - 0.5, H - 0.5, -0.5), origin="upper",
              interpolation="nearest")
    w = grid.window_px
    ax.vlines(np.arange(1, grid.n_cols) * w - 0.5, -0.5, H - 0.5, colors="white", linewidths=0.5, alpha=0.6)
    ax.hlines(np.arange(1, grid.n_rows) * w - 0.5, -0.5, W - 0.5, colors="white", linewidths=0.5, alpha=0.6)
    _window_numbers(ax, grid, set(cmd["mscam"]["roi_windows"]), px_per_display_px=W / cols)
    u0, u1, v0, v1 = cmd["mscam"]["block"]["edges_px"]
    ax.add_patch(Rectangle((u0, v0), u1 - u0, v1 - v0, fill=False, edgecolor="#00e676", lw=2.2, gid="block"))
    e = cmd["aiming_error"]
    pu, pv = cmd["mscam"]["predicted_target_px"]
    ax.add_patch(Ellipse((pu, pv), 2 * e["three_sigma_px"][0], 2 * e["three_sigma_px"][1], fill=False,
                         edgecolor="#ffd600", lw=1.4, linestyle="--", gid="three_sigma"))
    au, av = cmd["mscam"]["aim_px"]
    ax.plot([au], [av], marker="+", markersize=18, markeredgewidth=2.0, color="#00e5ff", linestyle="none", gid="aim")
    ax.plot([pu], [pv], marker="x", markersize=11, markeredgewidth=2.0, color="#ff1744", linestyle="none",
            gid="predicted")
    ax.set_xticks(np.arange(0, W + 1, 2 * w))
    ax.set_yticks(np.arange(0, H + 1, 2 * w))
    ax.set_xlim(-0.5, W - 0.5)
    ax.set_ylim(H - 0.5, -0.5)
    ax.set_xlabel("u (MSCam column, px)")
    ax.set_ylabel("v (MSCam row, px)")
    fig.text(0.5, 1 - 0.1 / fh, mscam_title(cmd), ha="center", va="top", fontsize=8.5)
    handles = [Patch(fill=False, edgecolor="#00e676", lw=2, label="ROI block (numbers: windows 1-64)"),
               Line2D([], [], marker="+", markersize=12, markeredgewidth=2, color="#00e5ff", linestyle="none",
                      label=f"aim point ({au:.1f}, {av:.1f})"),
               Line2D([], [], marker="x", markersize=9, markeredgewidth=2, color="#ff1744", linestyle="none",
                      label=f"predicted target ({pu:.1f}, {pv:.1f})"),
               Patch(fill=False, edgecolor="#ffd600", linestyle="--", label="3σ aiming error"),
               Patch(facecolor=np.array(NODATA_RGB) / 255, edgecolor=np.array(NODATA_STRIPE_RGB) / 255, hatch="///",
                     label="no DEM/DOM data")]
    fig.legend(handles=handles, loc="lower center", bbox_to_anchor=(0.5, 0.02 / fh), ncols=3, fontsize=7.5, frameon=False)
    return fig


@lru_cache(maxsize=8)
def window_number_paths(grid, size_px: float) -> tuple[tuple[int, Path], ...]:
    """(window, glyph outline) of every window's number at its top-left corner, in MSCam pixels (v down);
    the same for every figure of a camera, laid out once per process."""
    w = grid.window_px
    out = []
    for r in range(grid.n_rows):
        for c in range(grid.n_cols):
            k = grid.number(r, c)
            tp = TextPath((0, 0), str(k), size=size_px, prop=FONT)
            out.append((k, tp.transformed(Affine2D().scale(1, -1).translate(c * w + 0.06 * w, r * w + 0.06 * w + size_px))))
    return tuple(out)


def _window_numbers(ax, grid, inside: set[int], px_per_display_px: float) -> None:
    """The numbers as two path collections (outline, fill): 64 Text artists would cost most of the figure's time."""
    size = 9.0 * px_per_display_px  # ~9 display pixels tall
    numbered = window_number_paths(grid, size)
    paths = [p for _, p in numbered]
    fill = ["#00e676" if k in inside else "white" for k, _ in numbered]
    ax.add_collection(PathCollection(paths, facecolors="none", edgecolors="black", linewidths=2.2, gid="window_outline"))
    ax.add_collection(PathCollection(paths, facecolors=fill, edgecolors="none", linewidths=0, gid="window_numbers"))
