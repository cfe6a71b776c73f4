"""The report's site maps: the DOM or the hillshade, north up, in site metres, with the day drawn on it.

Axes are site east (x, right) and north (y, up) in metres of the site frame the
DEM was built in (the station's telemetry pose).  Drawn: a scale bar, a north
arrow, a legend, the rover (origin and heading), each commanded target with its
ROI footprint (hand-overs from the previous station in their own colour), each
refused target with its check, and the advised drive spot of an out-of-range
target (star, heading arrow, dashed drive line), and the stations visited before this one with the traverse
from them to this station (dash-dotted).  Nodata is striped pale blue
(:mod:`.grey_raster`), never a grey.  Artists carry ``gid``s (``rover``,
``commanded:ID``, ``handover:ID``, ``refused:ID``, ``footprint:ID``, ``drive:ID``, ``station:ID``,
``traverse``)
so that tests and tools can find them.  Labels never overlap: on a crowded map (hundreds of targets)
those with no room are left off and counted in the legend (:class:`_Labels`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from typing import Literal

import cv2
import numpy as np
from matplotlib import patheffects
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Polygon
from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar

from pipeline.products.terrain import TerrainProducts

from .grey_raster import NODATA_RGB, NODATA_STRIPE_RGB, grey_rgb, stretch01

DPI = 110
MAP_W_IN, MAP_MAX_H_IN = 7.4, 9.0  # the map itself (at most); the legend takes LEGEND_W_IN to its right
MARGIN_L_IN, MARGIN_B_IN, MARGIN_T_IN, LEGEND_W_IN = 0.75, 0.6, 0.4, 3.4
COLORS = {"commanded": "#00e676", "handover": "#ff40ff", "refused": "#ff1744", "drive": "#ff9100", "rover": "#00e5ff"}
STROKE = [patheffects.withStroke(linewidth=2.6, foreground="black")]


@dataclass
class MapTarget:
    """A target of the day on the map; ``ne_m`` is site (N, E) in the DEM's frame (m), None if unknown."""

    id: str
    kind: Literal["commanded", "handover", "refused"]
    ne_m: tuple[float, float] | None
    check: str | None = None  # refused: the check that refused it
    handover_from: str | None = None  # station it was handed over from
    footprint_ne_m: np.ndarray | None = None  # (k, 2) site N, E of the ROI footprint on the DEM
    position_note: str | None = None  # where the position comes from, when it is not a command's


@dataclass
class DriveSpot:
    """The advised drive spot of an out-of-range target, in the DEM's site frame."""

    target_id: str
    ne_m: tuple[float, float]
    heading_deg: float
    drive_m: float
    range_m: float


@dataclass
class EarlierStation:
    """A station visited before this one: its rover origin (site N, E m) and heading (deg) in the DEM's frame,
    and how its pose was carried into that frame."""

    station: str
    ne_m: tuple[float, float]
    heading_deg: float
    note: str


@dataclass
class MapScene:
    station: str
    site_frame: str
    T_site_rover: np.ndarray  # the pose the DEM was built with (site NED)
    targets: list[MapTarget] = field(default_factory=list)
    drive_spots: list[DriveSpot] = field(default_factory=list)
    no_drive_spot: list[str] = field(default_factory=list)  # out-of-range targets the advice found no spot for
    earlier: list[EarlierStation] = field(default_factory=list)  # stations before this one, oldest first

    @property
    def rover_ne(self) -> np.ndarray:
        return self.T_site_rover[:2, 3]

    @property
    def rover_heading_deg(self) -> float:
        f = self.T_site_rover[:3, 2]  # rover Z (forward) in site NED
        return float(np.degrees(np.arctan2(f[1], f[0])))


def _unit(heading_deg: float) -> np.ndarray:
    h = np.deg2rad(heading_deg)
    return np.array([np.cos(h), np.sin(h)])  # (N, E)


def view_bounds(scene: MapScene, valid: np.ndarray, terrain: TerrainProducts, margin_m: float = 0.6):
    """(n_min, n_max, e_min, e_max) in m: the measured cells and everything drawn, with a margin."""
    g = terrain.grid
    pts = [scene.rover_ne] + [np.array(t.ne_m) for t in scene.targets if t.ne_m is not None]
    pts += [np.array(d.ne_m) for d in scene.drive_spots]
    pts += [np.array(s.ne_m) for s in scene.earlier]
    if valid.any():
        ii, jj = np.nonzero(valid.any(axis=1))[0], np.nonzero(valid.any(axis=0))[0]
        pts += [np.array([g.north0_m + ii[0] * g.cell_m, g.east0_m + jj[0] * g.cell_m]),
                np.array([g.north0_m + ii[-1] * g.cell_m, g.east0_m + jj[-1] * g.cell_m])]
    P = np.array(pts)
    lo, hi = P.min(axis=0) - margin_m, P.max(axis=0) + margin_m
    return lo[0], hi[0], lo[1], hi[1]


def _window(terrain: TerrainProducts, bounds) -> tuple[tuple[int, int, int, int], tuple]:
    """Cell index window (i0, i1, j0, j1), inclusive and possibly beyond the grid, covering ``bounds``; its extent."""
    g = terrain.grid
    n0, n1, e0, e1 = bounds
    i0, i1 = int(np.floor((n0 - g.north0_m) / g.cell_m)), int(np.ceil((n1 - g.north0_m) / g.cell_m))
    j0, j1 = int(np.floor((e0 - g.east0_m) / g.cell_m)), int(np.ceil((e1 - g.east0_m) / g.cell_m))
    h = g.cell_m / 2
    extent = (g.east0_m + j0 * g.cell_m - h, g.east0_m + j1 * g.cell_m + h,
              g.north0_m + i0 * g.cell_m - h, g.north0_m + i1 * g.cell_m + h)
    return (i0, i1, j0, j1), extent


def _canvas(arr: np.ndarray, terrain: TerrainProducts, bounds) -> tuple[np.ndarray, tuple]:
    """``arr`` [i_north, j_east] cut (or NaN-padded) to ``bounds``, rows flipped north-up; its extent."""
    g = terrain.grid
    (i0, i1, j0, j1), extent = _window(terrain, bounds)
    out = np.full((i1 - i0 + 1, j1 - j0 + 1), np.nan, np.float32)
    a0, a1, b0, b1 = max(i0, 0), min(i1, g.n_north - 1), max(j0, 0), min(j1, g.n_east - 1)
    if a0 <= a1 and b0 <= b1:
        out[a0 - i0: a1 - i0 + 1, b0 - j0: b1 - j0 + 1] = arr[a0: a1 + 1, b0: b1 + 1]
    return out[::-1], extent


def hillshade01(dem: np.ndarray, cell_m: float, azimuth_deg: float = 315.0, altitude_deg: float = 45.0) -> np.ndarray:
    """Hillshade (0-1) of a DEM [i_north, j_east] (height up, m), NaN where the DEM is nodata.

    matplotlib's LightSource on the north-up array: sun azimuth clockwise from north.
    """
    from matplotlib.colors import LightSource

    ok = np.isfinite(dem)
    if not ok.any():
        return np.full(dem.shape, np.nan, np.float32)
    d = np.where(ok, dem, np.nanmean(dem))[::-1]
    hs = LightSource(azdeg=azimuth_deg, altdeg=altitude_deg).hillshade(d, vert_exag=1.0, dx=cell_m, dy=cell_m)
    return np.where(ok, hs[::-1], np.nan).astype(np.float32)


def _nice(x: float) -> float:
    """A 1-2-5 number close to x (for the scale bar)."""
    k = 10 ** np.floor(np.log10(x))
    return float(min((1, 2, 5, 10), key=lambda m: abs(m * k - x)) * k)


def _raster(base01: np.ndarray, terrain: TerrainProducts, bounds, size_px: tuple[int, int]) -> tuple[np.ndarray, tuple]:
    """RGB picture of ``base01`` over ``bounds`` resampled (area average) to ``size_px`` (w, h); its extent.

    A display pixel is nodata when less than half of the cells under it have data; the nodata
    stripes are drawn at display resolution, so they look the same on every map.
    """
    arr, extent = _canvas(base01, terrain, bounds)
    ok = np.isfinite(arr)
    g = cv2.resize(np.where(ok, arr, 0).astype(np.float32), size_px, interpolation=cv2.INTER_AREA)
    frac = cv2.resize(ok.astype(np.float32), size_px, interpolation=cv2.INTER_AREA)
    g = np.where(frac >= 0.5, g / np.maximum(frac, 1e-6), np.nan)
    return grey_rgb(g, period_px=10), extent


def _layout(extent) -> tuple[float, float, float, float]:
    """Map width and height (in), figure width and height (in) for the map's extent at equal scale."""
    ratio = (extent[3] - extent[2]) / (extent[1] - extent[0])
    w = MAP_W_IN
    h = w * ratio
    if h > MAP_MAX_H_IN:
        h, w = MAP_MAX_H_IN, MAP_MAX_H_IN / ratio
    return w, h, MARGIN_L_IN + w + LEGEND_W_IN, MARGIN_B_IN + h + MARGIN_T_IN


def draw_site_map(scene: MapScene, terrain: TerrainProducts, layer: Literal["dom", "hillshade"]) -> Figure:
    """The map figure (not saved); see the module doc for what it shows.  Fixed layout: one draw to save."""
    valid = np.isfinite(terrain.dem if layer == "hillshade" else terrain.dom)
    bounds = view_bounds(scene, valid, terrain)
    base = stretch01(hillshade01(terrain.dem, terrain.grid.cell_m) if layer == "hillshade" else terrain.dom)
    _, extent = _window(terrain, bounds)
    mw, mh, fw, fh = _layout(extent)
    rgb, extent = _raster(base, terrain, bounds, (int(round(mw * DPI)), int(round(mh * DPI))))
    fig = Figure(figsize=(fw, fh), dpi=DPI)
    ax = fig.add_axes((MARGIN_L_IN / fw, MARGIN_B_IN / fh, mw / fw, mh / fh))
    im = ax.imshow(rgb, extent=extent, origin="upper", interpolation="nearest", aspect="auto")
    im.set_gid("background")
    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2], extent[3])
    ax.set_xlabel(f"east (m), site frame {scene.site_frame}")
    ax.set_ylabel(f"north (m), site frame {scene.site_frame}")
    what = ("DOM (orthoimage, 1-99 % stretch)" if layer == "dom"
            else "hillshade of the DEM (sun from azimuth 315°, elevation 45°; 1-99 % stretch)")
    ax.set_title(f"Station {scene.station}: {what}", fontsize=10)
    ax.grid(True, color="white", alpha=0.25, linewidth=0.5)
    handles = [Patch(facecolor=np.array(NODATA_RGB) / 255, edgecolor=np.array(NODATA_STRIPE_RGB) / 255, hatch="///",
                     label="no data (not seen by the navcams,\nor beyond the DEM's range)")]
    arrow_m = max(1.0, 0.06 * (extent[1] - extent[0]))  # heading arrows visible at any map scale
    labels = _Labels()
    handles += _draw_earlier(ax, scene, arrow_m, labels)
    handles += _draw_rover(ax, scene, arrow_m, labels)
    handles += _draw_targets(ax, scene, labels)
    handles += _draw_drive_spots(ax, scene, arrow_m, labels)
    labels.place(ax)
    fig.unlabelled = labels.unplaced  # the labels left off for want of room (see _Labels)
    if labels.unplaced:
        handles.append(Line2D([], [], linestyle="none", label=f"{len(labels.unplaced)} of {len(labels.todo)} labels "
                              "left off for want of room\n(their markers drawn; every target is in the report)"))
    # scale bar and north arrow (north is up: the axes are site N/E)
    scale = _nice((extent[1] - extent[0]) / 6)
    bar = AnchoredSizeBar(ax.transData, scale, f"{scale:g} m", "lower right", pad=0.5, borderpad=0.6, sep=4,
                          color="black", frameon=True, size_vertical=(extent[3] - extent[2]) / 120, label_top=True)
    bar.patch.set_alpha(0.85)
    bar.set_gid("scalebar")
    ax.add_artist(bar)
    ax.annotate("", xy=(0.055, 0.91), xytext=(0.055, 0.79), xycoords="axes fraction",
                arrowprops=dict(arrowstyle="-|>,head_width=0.5,head_length=0.9", lw=2.2, color="white",
                                path_effects=STROKE), gid="north")
    ax.text(0.055, 0.92, "N", transform=ax.transAxes, ha="center", va="bottom", fontsize=12, fontweight="bold",
            color="white", path_effects=STROKE)
    for t in scene.targets:
        if t.ne_m is None:
            handles.append(Line2D([], [], linestyle="none", label=f"{t.id}: not drawn, no position ({t.check})"))
    for tid in scene.no_drive_spot:
        handles.append(Line2D([], [], linestyle="none", label=f"{tid}: out of range, no drive spot\nfound on this DEM"))
    fig.legend(handles=handles, loc="upper left", bbox_to_anchor=((MARGIN_L_IN + mw + 0.15) / fw, 1 - MARGIN_T_IN / fh),
               fontsize=8, framealpha=0.95, labelspacing=0.9, borderaxespad=0.0)
    return fig


class _BoxGrid:
    """Axis-aligned boxes (x0, y0, x1, y1, display px) in a uniform grid of cells: a box is tested against the
    boxes sharing a cell with it only, so placing n labels costs O(n) box tests, not O(n^2)."""

    def __init__(self, cell_px: float = 48.0):
        self.cell = cell_px
        self.boxes: list[np.ndarray] = []
        self.cells: dict[tuple[int, int], list[int]] = {}

    def _span(self, box) -> tuple[range, range]:
        c = self.cell
        return (range(int(np.floor(box[0] / c)), int(np.floor(box[2] / c)) + 1),
                range(int(np.floor(box[1] / c)), int(np.floor(box[3] / c)) + 1))

    def add(self, box: np.ndarray) -> None:
        k = len(self.boxes)
        self.boxes.append(box)
        xs, ys = self._span(box)
        for i in xs:
            for j in ys:
                self.cells.setdefault((i, j), []).append(k)

    def hits(self, box) -> bool:
        """Whether ``box`` overlaps a box added (a positive area: boxes that only touch do not)."""
        c = self.cell
        for i in range(int(np.floor(box[0] / c)), int(np.floor(box[2] / c)) + 1):
            for j in range(int(np.floor(box[1] / c)), int(np.floor(box[3] / c)) + 1):
                for k in self.cells.get((i, j), ()):
                    b = self.boxes[k]
                    if min(box[2], b[2]) > max(box[0], b[0]) and min(box[3], b[3]) > max(box[1], b[1]):
                        return True
        return False


class _Labels:
    """Marker labels, placed last and greedily in the order added: each at the first candidate position around
    its marker (the four corners next to it, then rings of eight directions ever farther out) where its text box
    overlaps no marker and no label placed before, inside the map if it can be.  When some label finds no such
    position, the labels are placed again by priority (the rover, stations and drive spots, then refusals and
    hand-overs, then the commands) and those still without one are left off (their markers drawn; the legend
    counts them): labels never overlap, and a map of hundreds of targets labels those it has room for, as map
    labelling engines do.  A label set off its marker's corner is
    tied to it by a leader line.  Text artists carry ``gid`` ``label:<k>`` (k: the order added), their marker's
    box ``label_anchor_box_px``; ``unplaced`` lists the texts left off.

    The text box is measured by the renderer once per label; every other candidate's box is the same box moved
    (its offset and alignment), and the overlap tests go through a grid of the boxes placed (:class:`_BoxGrid`):
    near-linear in the number of labels."""

    CORNERS = ((8, 6, "left", "bottom"), (8, -6, "left", "top"), (-8, 6, "right", "bottom"), (-8, -6, "right", "top"))
    RINGS_PT = (16, 26, 38, 52, 68, 86, 108)
    FONT_PT = 8.0
    MARKER_HALF_PT = 7.0
    PAD_PX = 1.5  # the text's stroke (path effect) beyond its glyph box
    HA = {"left": 0.0, "center": 0.5, "right": 1.0}  # the anchor's place across the box
    VA = {"bottom": 0.0, "center": 0.5, "top": 1.0}

    def __init__(self):
        self.todo: list[tuple[float, float, str, str, int]] = []
        self.priority: list[int] = []
        self.unplaced: list[str] = []

    def add(self, e: float, n: float, text: str, color: str, first: int = 0, priority: int = 0) -> None:
        """``priority``: the order (lowest first) labels are placed in when there is no room for all."""
        self.todo.append((e, n, text, color, first))
        self.priority.append(priority)

    @classmethod
    @lru_cache(maxsize=8)
    def candidates(cls, first: int) -> tuple[tuple[float, float, str, str, bool], ...]:
        """(dx_pt, dy_pt, ha, va, leader) in the order tried."""
        out = [(*cls.CORNERS[(first + i) % 4], False) for i in range(4)]
        for i, r in enumerate(cls.RINGS_PT):
            for a in range(8):  # every other ring turned by half a step
                t = np.deg2rad(45.0 * ((a + 2 * first) % 8) + 22.5 * (i % 2))
                c, s_ = np.cos(t), np.sin(t)
                ha = "left" if c > 0.3 else "right" if c < -0.3 else "center"
                va = "bottom" if s_ > 0.3 else "top" if s_ < -0.3 else "center"
                out.append((round(r * c, 2), round(r * s_, 2), ha, va, True))
        return tuple(out)

    def place(self, ax) -> None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg

        fig = ax.figure
        if not hasattr(fig.canvas, "get_renderer"):
            FigureCanvasAgg(fig)
        renderer = fig.canvas.get_renderer()
        k = fig.dpi / 72.0
        frame = ax.get_window_extent(renderer)
        anchors = ax.transData.transform(np.array([(e, n) for e, n, *_ in self.todo], float).reshape(-1, 2))
        m = self.MARKER_HALF_PT * k
        marker_boxes = [np.r_[a - m, a + m] for a in anchors]  # the markers themselves
        sizes = []  # (w, h, rx, ry): each text's box size and the point it is aligned on (display px, candidate 0)
        for idx, (e, n, text, color, first) in enumerate(self.todo):
            dx0, dy0, ha0, va0, _ = self.candidates(first)[0]
            ann = ax.annotate(text, (e, n), xytext=(dx0, dy0), ha=ha0, va=va0, **self._style(color, idx))
            bb = ann.get_window_extent(renderer)
            ann.remove()
            w, h = bb.x1 - bb.x0, bb.y1 - bb.y0
            sizes.append((w, h, bb.x0 + self.HA[ha0] * w - dx0 * k, bb.y0 + self.VA[va0] * h - dy0 * k))
        order = list(range(len(self.todo)))
        spots = self._solve(order, sizes, marker_boxes, frame, k)
        if any(s_ is None for s_ in spots.values()):
            # no room for every label: the rover, stations, drive spots, then refusals first, the commands after
            order = sorted(order, key=lambda i: self.priority[i])
            spots = self._solve(order, sizes, marker_boxes, frame, k)
        for idx, (e, n, text, color, first) in enumerate(self.todo):
            if spots[idx] is None:  # no room anywhere around its marker: left off, never drawn over another
                self.unplaced.append(text)
                continue
            dx, dy, ha, va, leader = spots[idx]
            style = self._style(color, idx)
            if leader:
                style["arrowprops"] = dict(arrowstyle="-", color=color, lw=1.0, shrinkA=1.0, shrinkB=m / k + 1.0,
                                           path_effects=[patheffects.withStroke(linewidth=2.2, foreground="black")])
            ann = ax.annotate(text, (e, n), xytext=(dx, dy), ha=ha, va=va, **style)
            ann.label_anchor_box_px = marker_boxes[idx]

    def _style(self, color: str, idx: int) -> dict:
        return dict(textcoords="offset points", fontsize=self.FONT_PT, color=color, path_effects=STROKE,
                    fontweight="bold", gid=f"label:{idx}")

    def _solve(self, order, sizes, marker_boxes, frame, k) -> dict:
        """label index -> its candidate (dx, dy, ha, va, leader), or None when no candidate is free."""
        placed = _BoxGrid()
        for b in marker_boxes:
            placed.add(b)
        out = {}
        for idx in order:
            w, h, rx, ry = sizes[idx]
            best = None
            for cand in self.candidates(self.todo[idx][4]):
                dx, dy, ha, va, _ = cand
                x0, y0 = rx + dx * k - self.HA[ha] * w, ry + dy * k - self.VA[va] * h
                box = np.array([x0 - self.PAD_PX, y0 - self.PAD_PX, x0 + w + self.PAD_PX, y0 + h + self.PAD_PX])
                if placed.hits(box):
                    continue
                inside = frame.x0 <= box[0] and box[2] <= frame.x1 and frame.y0 <= box[1] and box[3] <= frame.y1
                if best is None or inside:
                    best = (cand, box)
                if inside:
                    break
            out[idx] = None if best is None else best[0]
            if best is not None:
                placed.add(best[1])
        return out


def _draw_earlier(ax, scene: MapScene, arrow_m: float, labels: _Labels) -> list:
    """The earlier stations (hollow rover markers with their heading) and the traverse through them to this one."""
    if not scene.earlier:
        return []
    path = np.array([s.ne_m for s in scene.earlier] + [tuple(scene.rover_ne)])
    ax.plot(path[:, 1], path[:, 0], linestyle="-.", color=COLORS["rover"], lw=1.8, path_effects=STROKE, gid="traverse",
            zorder=4)
    for st in scene.earlier:
        n, e = st.ne_m
        tip = np.array([n, e]) + 0.7 * arrow_m * _unit(st.heading_deg)
        ax.annotate("", xy=(tip[1], tip[0]), xytext=(e, n),
                    arrowprops=dict(arrowstyle="-|>,head_width=0.35,head_length=0.6", lw=1.8, color=COLORS["rover"],
                                    path_effects=STROKE))
        ax.plot([e], [n], marker="o", markersize=9, markerfacecolor="none", markeredgewidth=2.2, color=COLORS["rover"],
                linestyle="none", path_effects=STROKE, gid=f"station:{st.station}", zorder=6)
        labels.add(e, n, f"station {st.station} (earlier)", COLORS["rover"], first=1)
    notes = sorted({s.note for s in scene.earlier})
    return [Line2D([], [], marker="o", markerfacecolor="none", markeredgewidth=2, color=COLORS["rover"], markersize=8,
                   linestyle="-.", lw=1.6, label="earlier station and the traverse to this one\n(pose " +
                   "; ".join(notes) + ")")]


def _draw_rover(ax, scene: MapScene, arrow_m: float, labels: _Labels) -> list:
    n, e = scene.rover_ne
    h = scene.rover_heading_deg
    tip = np.array([n, e]) + arrow_m * _unit(h)
    ax.annotate("", xy=(tip[1], tip[0]), xytext=(e, n),
                arrowprops=dict(arrowstyle="-|>,head_width=0.45,head_length=0.8", lw=2.4, color=COLORS["rover"],
                                path_effects=STROKE), gid="rover_heading")
    ax.plot([e], [n], marker="o", markersize=9, color=COLORS["rover"], markeredgecolor="black", linestyle="none",
            gid="rover", zorder=6)
    labels.add(e, n, f"rover at {scene.station}", COLORS["rover"], first=1)
    return [Line2D([], [], marker="o", color=COLORS["rover"], markeredgecolor="black", markersize=8, lw=2,
                   label=f"rover origin and heading ({h:.1f}°),\nthe pose the DEM was built with")]


def _draw_targets(ax, scene: MapScene, labels: _Labels) -> list:
    kinds = set()
    for t in scene.targets:
        if t.ne_m is None:
            continue
        n, e = t.ne_m
        if t.kind == "refused":
            kinds.add("refused_handover" if t.handover_from else "refused")
            ax.plot([e], [n], marker="X", markersize=12, color=COLORS["refused"],
                    markeredgecolor=COLORS["handover"] if t.handover_from else "black", markeredgewidth=1.4,
                    linestyle="none", gid=f"refused:{t.id}", zorder=6)
            labels.add(e, n, f"{t.id}\nrefused: {t.check}" + (f"\n(hand-over from {t.handover_from})" if t.handover_from
                                                                 else ""), COLORS["refused"], priority=1)
            continue
        kinds.add(t.kind)
        c = COLORS[t.kind]
        if t.footprint_ne_m is not None and len(t.footprint_ne_m) >= 3:
            kinds.add(f"footprint_{t.kind}")
            # add_artist, not add_patch: the view limits are set, and a patch's data limits walk its every segment
            ax.add_artist(Polygon(np.asarray(t.footprint_ne_m)[:, ::-1], closed=True, facecolor=c, alpha=0.18,
                                  edgecolor="none"))
            ax.add_artist(Polygon(np.asarray(t.footprint_ne_m)[:, ::-1], closed=True, fill=False, edgecolor=c, lw=1.6,
                                  linestyle="-" if t.kind == "commanded" else "--", gid=f"footprint:{t.id}"))
        ax.plot([e], [n], marker="o" if t.kind == "commanded" else "D", markersize=7, color=c, markeredgecolor="black",
                linestyle="none", gid=f"{t.kind}:{t.id}", zorder=6)
        labels.add(e, n, t.id + (f"\n(hand-over from {t.handover_from})" if t.kind == "handover" else ""), c,
                   priority=2 if t.kind == "commanded" else 1)
    out = []
    if "commanded" in kinds:
        out.append(Line2D([], [], marker="o", color=COLORS["commanded"], markeredgecolor="black", linestyle="none",
                          label="commanded target (same station)"))
    if "footprint_commanded" in kinds:
        out.append(Patch(facecolor=(0, 0.9, 0.46, 0.18), edgecolor=COLORS["commanded"], label="its ROI block on the DEM"))
    if "handover" in kinds:
        out.append(Line2D([], [], marker="D", color=COLORS["handover"], markeredgecolor="black", linestyle="none",
                          label="commanded hand-over target\n(cross-station flow)"))
    if "footprint_handover" in kinds:
        out.append(Patch(facecolor=(1, 0.25, 1, 0.18), edgecolor=COLORS["handover"], linestyle="--",
                         label="its ROI block on the DEM"))
    if "refused" in kinds:
        out.append(Line2D([], [], marker="X", color=COLORS["refused"], markeredgecolor="black", markersize=10,
                          linestyle="none", label="refused target (label: the check)"))
    if "refused_handover" in kinds:
        out.append(Line2D([], [], marker="X", color=COLORS["refused"], markeredgecolor=COLORS["handover"], markersize=10,
                          linestyle="none", label="refused hand-over target"))
    return out


def _draw_drive_spots(ax, scene: MapScene, arrow_m: float, labels: _Labels) -> list:
    targets = {t.id: t for t in scene.targets}
    for d in scene.drive_spots:
        n, e = d.ne_m
        rn, re = scene.rover_ne
        ax.plot([re, e], [rn, n], linestyle="--", color=COLORS["drive"], lw=1.6, path_effects=STROKE,
                gid=f"drive_line:{d.target_id}")
        t = targets.get(d.target_id)
        if t is not None and t.ne_m is not None:
            ax.plot([e, t.ne_m[1]], [n, t.ne_m[0]], linestyle=":", color=COLORS["drive"], lw=1.4)
        tip = np.array([n, e]) + 0.8 * arrow_m * _unit(d.heading_deg)
        ax.annotate("", xy=(tip[1], tip[0]), xytext=(e, n),
                    arrowprops=dict(arrowstyle="-|>,head_width=0.4,head_length=0.7", lw=2.0, color=COLORS["drive"],
                                    path_effects=STROKE))
        ax.plot([e], [n], marker="*", markersize=18, color=COLORS["drive"], markeredgecolor="black", linestyle="none",
                gid=f"drive:{d.target_id}", zorder=6)
        labels.add(e, n, f"drive spot for {d.target_id}\n{d.drive_m:.1f} m drive, then {d.range_m:.1f} m to it",
                   COLORS["drive"], first=1)
    if not scene.drive_spots:
        return []
    return [Line2D([], [], marker="*", markersize=14, color=COLORS["drive"], markeredgecolor="black", linestyle="--",
                   lw=1.4, label="advised drive spot and heading\nof an out-of-range target (dashed: the drive)")]
