"""The traverse's products (issue 30): one DEM/DOM mosaic of every station in one site frame, which station each
cell came from and the pose sigma it carries, the path with every station's 3-sigma horizontal ellipse, and the
targets of the stations' sheets by status (commanded, handed over, refused).

    write_products(traverse, DIR/products)  ->  dem.tif dom.tif sigma_z.tif station.tif pose_sigma.tif
                                                path.png path.geojson products.json

Frames.  A station's DEM lives in the site frame of its telemetry pose ``T_tel`` (:mod:`pipeline.products.terrain`);
its node ``p`` (site NED, height up = -Z) is at ``M p`` in the products' frame ``F`` with
``M = T_F_rover inv(T_tel)``, ``T_F_rover`` the graph's corrected pose moved into ``F`` through the links
(:meth:`~pipeline.traverse.model.Traverse.pose_in`).  The mosaic grid is resampled backwards: for each node
(N, E) of the output grid the station point under it is found by a fixed-point iteration on the height (the
rotation between the two frames is small), heights, sigma_z and DOM bilinear.  Where stations overlap the cell
keeps the station with the smaller sigma_z (the DEM's own, not the pose's).  ``pose_sigma.tif`` holds, per cell,
the 1-sigma of its position from the source station's pose covariance alone (horizontal semi-major axis, vertical;
m): ``dp = dt + d x (p - t)`` for the pose's rotation ``d`` and translation ``dt`` ([rad, m], left perturbation).
GeoTIFFs are COGs in the local CRS of ``F`` (:func:`pipeline.formats.geotiff.write_geotiff`); the GeoJSON's
coordinates are ``[east_m, north_m]`` of ``F`` (its ``crs`` member and every feature's properties name it).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.files.atomic import atomic_write_text
from pipeline.formats.geotiff import GridSpec, write_geotiff
from pipeline.geometry.frames import hpr_deg_from_T_site_rover, invert_T

from .model import Traverse

STATION_NODATA = 255  # station.tif: uint8 index into products.json's stations
HEIGHT_ITERATIONS = 4


# ------------------------------------------------------------------------------------------ conventions
def ellipse_axes(cov_ne: np.ndarray, k: float = 3.0) -> tuple[float, float, float]:
    """The k-sigma ellipse of a horizontal covariance over (north, east) (m^2): semi-major, semi-minor (m) and
    the azimuth of the major axis (deg, clockwise from north, in [0, 180))."""
    c = 0.5 * (np.asarray(cov_ne, float) + np.asarray(cov_ne, float).T)
    w, V = np.linalg.eigh(c)
    w = np.clip(w, 0.0, None)
    major = V[:, 1]  # (north, east) components of the larger eigenvector
    az = float(np.degrees(np.arctan2(major[1], major[0]))) % 180.0
    return k * float(np.sqrt(w[1])), k * float(np.sqrt(w[0])), az


def ellipse_ne(cov_ne: np.ndarray, centre_ne: np.ndarray, k: float = 3.0, n: int = 64) -> np.ndarray:
    """``n+1`` points (north, east; m) of the closed k-sigma ellipse around ``centre_ne``."""
    a, b, az = ellipse_axes(cov_ne, k)
    t = np.linspace(0, 2 * np.pi, n + 1)
    u = np.radians(az)
    major, minor = np.array([np.cos(u), np.sin(u)]), np.array([-np.sin(u), np.cos(u)])
    return np.asarray(centre_ne, float)[None] + np.outer(a * np.cos(t), major) + np.outer(b * np.sin(t), minor)


def point_cov_from_pose(q: np.ndarray, cov6: np.ndarray) -> np.ndarray:
    """(n, 3, 3) covariance (m^2) of points ``p = t + q`` carried by a pose of covariance ``cov6`` ([rot (rad),
    trans (m)], left perturbation): ``dp = dt - skew(q) d``; ``q`` (n, 3) is each point less the pose origin."""
    q = np.atleast_2d(q)
    J = np.zeros((len(q), 3, 6))
    J[:, 0, 1], J[:, 0, 2] = q[:, 2], -q[:, 1]  # -skew(q)
    J[:, 1, 0], J[:, 1, 2] = -q[:, 2], q[:, 0]
    J[:, 2, 0], J[:, 2, 1] = q[:, 1], -q[:, 0]
    J[:, :, 3:] = np.eye(3)
    return (J @ np.asarray(cov6, float)) @ J.transpose(0, 2, 1)  # batched matmul: the einsum's value, 4x faster


# ------------------------------------------------------------------------------------------ the mosaic
@dataclass
class StationRaster:
    """One station's terrain as the mosaic needs it (its DEM grid in the station's telemetry site frame)."""

    id: str
    grid: GridSpec
    dem: np.ndarray  # height up (m), NaN nodata, [i_north, j_east]
    sigma_z: np.ndarray  # m
    dom: np.ndarray  # 0-1
    M: np.ndarray  # 4x4: station site NED -> products frame NED
    T_F_rover: np.ndarray  # the corrected pose in the products' frame
    cov6: np.ndarray  # its covariance


@dataclass
class Mosaic:
    grid: GridSpec
    dem: np.ndarray
    sigma_z: np.ndarray
    dom: np.ndarray
    station: np.ndarray  # uint8 index into the stations, STATION_NODATA where none
    pose_sigma_h_m: np.ndarray
    pose_sigma_z_m: np.ndarray


def _bilinear(arr: np.ndarray, g: GridSpec, n: np.ndarray, e: np.ndarray) -> np.ndarray:
    """``arr`` [i_north, j_east] at site (n, e), bilinear; NaN off the grid or where a node of the stencil is NaN."""
    i = np.nan_to_num((n - g.north0_m) / g.cell_m, nan=-1.0, posinf=-1.0, neginf=-1.0)
    j = np.nan_to_num((e - g.east0_m) / g.cell_m, nan=-1.0, posinf=-1.0, neginf=-1.0)
    ok = (i >= 0) & (j >= 0) & (i <= g.n_north - 1) & (j <= g.n_east - 1)  # the last node itself included
    i0 = np.clip(np.floor(i), 0, g.n_north - 2).astype(np.int64)
    j0 = np.clip(np.floor(j), 0, g.n_east - 2).astype(np.int64)
    out = np.full(n.shape, np.nan)
    a, b, fi, fj = i0[ok], j0[ok], (i - i0)[ok], (j - j0)[ok]
    out[ok] = ((arr[a, b] * (1 - fj) + arr[a, b + 1] * fj) * (1 - fi)
               + (arr[a + 1, b] * (1 - fj) + arr[a + 1, b + 1] * fj) * fi)
    return out


def _footprint(s: StationRaster) -> np.ndarray:
    """The products-frame (north, east) corners of the box around the station's valid DEM nodes."""
    rows, cols = np.nonzero(np.isfinite(s.dem))
    g = s.grid
    n = g.north0_m + g.cell_m * np.array([rows.min(), rows.max()])
    e = g.east0_m + g.cell_m * np.array([cols.min(), cols.max()])
    h = float(np.nanmedian(s.dem))
    c = np.array([[a, b, -h, 1.0] for a in n for b in e])
    return (s.M @ c.T).T[:, :2]


def mosaic_grid(stations: list[StationRaster]) -> GridSpec:
    """The products' grid: the finest station cell, nodes on multiples of it, covering every station."""
    cell = min(s.grid.cell_m for s in stations)
    pts = np.vstack([_footprint(s) for s in stations if np.isfinite(s.dem).any()])
    lo = np.floor(pts.min(0) / cell - 1) * cell
    hi = np.ceil(pts.max(0) / cell + 1) * cell
    n = np.round((hi - lo) / cell).astype(int) + 1
    return GridSpec(float(lo[0]), float(lo[1]), cell, int(n[0]), int(n[1]))


def resample_station(s: StationRaster, g: GridSpec) -> tuple[tuple[slice, slice], dict[str, np.ndarray]] | None:
    """The station's terrain on the products' grid over the window it covers: height up, sigma_z, DOM (NaN where
    it has none).  Backward: the station point under each node (N, E) solves, for its height Z (NED),
    ``inv(M) (N, E, Z)`` lying on the station DEM."""
    if not np.isfinite(s.dem).any():
        return None
    fp = _footprint(s)
    i0, j0 = np.floor((fp.min(0) - [g.north0_m, g.east0_m]) / g.cell_m).astype(int) - 1
    i1, j1 = np.ceil((fp.max(0) - [g.north0_m, g.east0_m]) / g.cell_m).astype(int) + 2
    i0, j0, i1, j1 = max(i0, 0), max(j0, 0), min(i1, g.n_north), min(j1, g.n_east)
    if i0 >= i1 or j0 >= j1:
        return None
    N, E = np.meshgrid(g.north0_m + g.cell_m * np.arange(i0, i1), g.east0_m + g.cell_m * np.arange(j0, j1),
                       indexing="ij")
    Minv = invert_T(s.M)
    A, b = Minv[:3, :3], Minv[:3, 3]
    h0 = float(np.nanmedian(s.dem))
    Z = np.full(N.shape, (s.M @ [0.0, 0.0, -h0, 1.0])[2])
    for _ in range(HEIGHT_ITERATIONS):  # contraction ~ tilt x slope: a few steps reach float precision
        n = A[0, 0] * N + A[0, 1] * E + A[0, 2] * Z + b[0]
        e = A[1, 0] * N + A[1, 1] * E + A[1, 2] * Z + b[1]
        h = _bilinear(s.dem, s.grid, n, e)
        Z = (-h - A[2, 0] * N - A[2, 1] * E - b[2]) / A[2, 2]
    n = A[0, 0] * N + A[0, 1] * E + A[0, 2] * Z + b[0]
    e = A[1, 0] * N + A[1, 1] * E + A[1, 2] * Z + b[1]
    return (slice(i0, i1), slice(j0, j1)), {"dem": -Z, "sigma_z": _bilinear(s.sigma_z, s.grid, n, e),
                                            "dom": _bilinear(s.dom, s.grid, n, e), "Z": Z, "N": N, "E": E}


def build_mosaic(stations: list[StationRaster], g: GridSpec | None = None) -> Mosaic:
    """Every station resampled onto one grid; each cell from the station with the smallest sigma_z there (the
    first listed on a tie)."""
    g = g or mosaic_grid(stations)
    shape = (g.n_north, g.n_east)
    m = Mosaic(g, np.full(shape, np.nan, np.float32), np.full(shape, np.nan, np.float32),
               np.full(shape, np.nan, np.float32), np.full(shape, STATION_NODATA, np.uint8),
               np.full(shape, np.nan, np.float32), np.full(shape, np.nan, np.float32))
    best = np.full(shape, np.inf)
    for k, s in enumerate(stations):
        r = resample_station(s, g)
        if r is None:
            continue
        win, v = r
        sig = np.where(np.isfinite(v["dem"]) & np.isfinite(v["sigma_z"]), v["sigma_z"], np.inf)
        take = sig < best[win]
        if not take.any():
            continue
        best[win][take] = sig[take]
        for name in ("dem", "sigma_z", "dom"):
            getattr(m, name)[win][take] = v[name][take]
        m.station[win][take] = k
        q = np.stack([v["N"][take], v["E"][take], v["Z"][take]], 1) - s.T_F_rover[:3, 3]
        C = point_cov_from_pose(q, s.cov6)
        a, b, c = C[:, 0, 0], C[:, 0, 1], C[:, 1, 1]  # the larger eigenvalue of each 2x2, closed form
        h = 0.5 * (a + c) + np.sqrt((0.5 * (a - c)) ** 2 + b**2)
        m.pose_sigma_h_m[win][take] = np.sqrt(np.clip(h, 0, None))
        m.pose_sigma_z_m[win][take] = np.sqrt(np.clip(C[:, 2, 2], 0, None))
    return m


# ------------------------------------------------------------------------------------------ the stations' sheets
@dataclass
class TargetMark:
    """A target as a station's sheet left it: ``status`` commanded / handed over / refused; ``ne_m`` its (north,
    east) in the products' frame (None when the station had no position for it)."""

    id: str
    station: str
    status: str
    ne_m: tuple[float, float] | None
    up_m: float | None
    check: str | None = None
    reason: str | None = None
    note: str | None = None


def sheet_targets(tr: Traverse, frame: str) -> list[TargetMark]:
    """Every station's commands and refusals.  A command is placed by its rover-frame point through the
    station's corrected pose; a refusal by the station's own pick (made in its telemetry frame), else unplaced."""
    from pipeline.products.artifacts import load_picks, picks_exist, sheet_exists
    from pipeline.products.artifacts import load_sheet as load_ws_sheet

    out: list[TargetMark] = []
    for s in tr.stations:
        ws = Path(s.workspace)
        if not sheet_exists(ws):
            continue
        sheet = load_ws_sheet(ws)
        T, _ = tr.pose_in(s.id, frame)

        def place(p_rover, T=T):
            p = T[:3, :3] @ np.asarray(p_rover, float) + T[:3, 3]
            return (float(p[0]), float(p[1])), float(-p[2])

        for c in sheet.commands:
            ne, up = place(c.target.rover_m)
            out.append(TargetMark(c.target_id, s.id, "handed over" if c.flow == "cross_station" else "commanded",
                                  ne, up, note=c.target.note))
        picks = load_picks(ws) if picks_exist(ws) else None
        T_tel_inv = invert_T(s.telemetry.matrix)
        for r in sheet.refused:
            pk = picks.get(r.target_id) if picks else None
            ne, up = place(T_tel_inv[:3, :3] @ pk.p_site + T_tel_inv[:3, 3]) if pk is not None else (None, None)
            out.append(TargetMark(r.target_id, s.id, "refused", ne, up, check=r.check, reason=r.reason))
    return out


# ------------------------------------------------------------------------------------------ path: GeoJSON and PNG
STATUS_STYLE = {"commanded": ("o", "#00c853"), "handed over": ("D", "#d500f9"), "refused": ("X", "#ff1744")}


def _crs_text(frame: str) -> str:
    return f"local site frame {frame}: x = east (m), y = north (m), heights up (m); no areographic projection"


def path_geojson(tr: Traverse, frame: str, marks: list[TargetMark], k_sigma: float = 3.0) -> dict:
    """The path (LineString), each station (Point) and its k-sigma horizontal ellipse (Polygon), the targets
    (Point, or no geometry where unplaced); coordinates ``[east_m, north_m]`` of ``frame``."""
    crs = _crs_text(frame)
    feats = []
    poses = [(s, *tr.pose_in(s.id, frame)) for s in tr.stations]
    feats.append({"type": "Feature", "geometry": {"type": "LineString",
                                                  "coordinates": [[T[1, 3], T[0, 3]] for _, T, _ in poses]},
                  "properties": {"kind": "path", "stations": [s.id for s, _, _ in poses], "crs": crs}})
    for k, (s, T, C) in enumerate(poses):
        a, b, az = ellipse_axes(C[3:5, 3:5], k_sigma)
        head = hpr_deg_from_T_site_rover(T)[1][0]
        props = {"kind": "station", "id": s.id, "order": k, "frame_of_record": s.frame, "source": s.source,
                 "position_ned_m": [float(x) for x in T[:3, 3]], "heading_deg": float(head),
                 "sigma_heading_deg": float(np.degrees(np.sqrt(C[2, 2]))),
                 f"ellipse_{k_sigma:g}sigma_m": {"semi_major": a, "semi_minor": b, "azimuth_deg": az}, "crs": crs}
        feats.append({"type": "Feature", "geometry": {"type": "Point", "coordinates": [T[1, 3], T[0, 3]]},
                      "properties": props})
        ring = ellipse_ne(C[3:5, 3:5], T[:2, 3], k_sigma)
        feats.append({"type": "Feature", "geometry": {"type": "Polygon", "coordinates": [ring[:, ::-1].tolist()]},
                      "properties": {"kind": f"ellipse_{k_sigma:g}sigma", "station": s.id, "crs": crs}})
    for t in marks:
        geom = None if t.ne_m is None else {"type": "Point", "coordinates": [t.ne_m[1], t.ne_m[0]]}
        props = {"kind": "target", "id": t.id, "station": t.station, "status": t.status, "up_m": t.up_m,
                 "crs": crs}
        props.update({k: v for k, v in (("check", t.check), ("reason", t.reason), ("note", t.note)) if v})
        feats.append({"type": "Feature", "geometry": geom, "properties": props})
    return {"type": "FeatureCollection", "name": f"traverse path in {frame}",
            "crs": {"type": "name", "properties": {"name": crs}}, "features": feats}


def _nice(x: float) -> float:
    p = 10 ** np.floor(np.log10(x))
    return float(min((m * p for m in (1, 2, 5, 10) if m * p <= x), default=p, key=lambda v: x - v))


def path_png(path: Path, tr: Traverse, frame: str, marks: list[TargetMark], mosaic: Mosaic | None,
             k_sigma: float = 3.0) -> Path:
    """The path on the DOM mosaic (grey), north up, axes east/north (m) of ``frame``, scale bar, north arrow,
    each station's k-sigma ellipse (true scale, and magnified where it would be too small to see), the targets
    by status."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.patches import Polygon
    from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar

    poses = [(s, *tr.pose_in(s.id, frame)) for s in tr.stations]
    ne = np.array([T[:2, 3] for _, T, _ in poses])
    pts = [ne] + [np.array([t.ne_m]) for t in marks if t.ne_m is not None]
    if mosaic is not None:
        g = mosaic.grid
        pts.append(np.array([[g.north0_m, g.east0_m], [g.north[-1], g.east[-1]]]))
    allp = np.vstack(pts)
    lo, hi = allp.min(0) - 1.0, allp.max(0) + 1.0
    span = max(hi - lo)
    fig = Figure(figsize=(9, 9 * min(2.0, max(0.5, (hi[0] - lo[0]) / max(hi[1] - lo[1], 1e-9)))), dpi=110)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    if mosaic is not None and np.isfinite(mosaic.dom).any():
        g = mosaic.grid
        step = max(1, int(np.ceil(max(g.n_north, g.n_east) / 1500)))
        d = mosaic.dom[::step, ::step][::-1]
        ax.imshow(np.ma.masked_invalid(d), cmap="gray", vmin=float(np.nanpercentile(d, 1)),
                  vmax=float(np.nanpercentile(d, 99)), interpolation="nearest",
                  extent=(g.east0_m - g.cell_m / 2, g.east[::step][-1] + g.cell_m / 2,
                          g.north0_m - g.cell_m / 2, g.north[::step][-1] + g.cell_m / 2), zorder=0)
        ax.set_facecolor("#cfe8f5")  # nodata: pale blue, never a grey
    ax.plot(ne[:, 1], ne[:, 0], "-", color="#00b8d4", lw=1.6, zorder=2, gid="path")
    biggest = max(ellipse_axes(C[3:5, 3:5], k_sigma)[0] for _, _, C in poses) if poses else 0.0
    mag = 1.0
    if 0 < biggest < 0.02 * span:  # too small to see at the map's scale: drawn magnified as well (stated)
        mag = float(_nice(0.02 * span / biggest))
    for k, (s, T, C) in enumerate(poses):
        ring = ellipse_ne(C[3:5, 3:5], T[:2, 3], k_sigma)
        ax.add_patch(Polygon(ring[:, ::-1], closed=True, fill=False, ec="#ffab00", lw=1.2, zorder=3,
                             gid=f"ellipse:{s.id}"))
        if mag > 1:
            big = ellipse_ne(C[3:5, 3:5] * mag**2, T[:2, 3], k_sigma)
            ax.add_patch(Polygon(big[:, ::-1], closed=True, fill=False, ec="#ffab00", lw=1.0, ls="--", zorder=3,
                                 gid=f"ellipse_x{mag:g}:{s.id}"))
        ax.plot(T[1, 3], T[0, 3], "s", ms=7, mfc="#00e5ff", mec="black", zorder=4, gid=f"station:{s.id}")
        ax.annotate(s.id, (T[1, 3], T[0, 3]), xytext=(6, 6), textcoords="offset points", fontsize=10,
                    weight="bold", color="black", zorder=5)
    for t in marks:
        if t.ne_m is None:
            continue
        m, c = STATUS_STYLE[t.status]
        ax.plot(t.ne_m[1], t.ne_m[0], m, ms=7, mfc=c, mec="black", zorder=4, gid=f"{t.status}:{t.station}:{t.id}")
        ax.annotate(f"{t.id} ({t.station})", (t.ne_m[1], t.ne_m[0]), xytext=(5, -10), textcoords="offset points",
                    fontsize=7, color=c, zorder=5)
    ax.set_xlim(lo[1], hi[1])
    ax.set_ylim(lo[0], hi[0])
    ax.set_aspect("equal")
    ax.set_xlabel(f"east (m), site frame {frame}")
    ax.set_ylabel(f"north (m), site frame {frame}")
    ax.set_title(f"traverse of {len(poses)} stations: path, {k_sigma:g}-sigma ellipses, targets by status")
    scale = _nice(span / 6)
    bar = AnchoredSizeBar(ax.transData, scale, f"{scale:g} m", "lower right", pad=0.5, borderpad=0.6, sep=4,
                          frameon=True, size_vertical=span / 300)
    bar.set_gid("scalebar")
    ax.add_artist(bar)
    ax.annotate("N", xy=(0.05, 0.95), xytext=(0.05, 0.85), xycoords="axes fraction", ha="center", fontsize=12,
                weight="bold", arrowprops={"arrowstyle": "-|>", "color": "black"}, gid="north")
    handles = [Line2D([], [], color="#00b8d4", lw=1.6, label="path (graph poses)"),
               Line2D([], [], marker="s", ls="", mfc="#00e5ff", mec="black", label="station"),
               Line2D([], [], color="#ffab00", lw=1.2, label=f"{k_sigma:g}-sigma horizontal ellipse")]
    if mag > 1:
        handles.append(Line2D([], [], color="#ffab00", lw=1.0, ls="--", label=f"the same, magnified x{mag:g}"))
    handles += [Line2D([], [], marker=m, ls="", mfc=c, mec="black", label=f"target {st}")
                for st, (m, c) in STATUS_STYLE.items()]
    ax.legend(handles=handles, loc="upper right", fontsize=8, framealpha=0.85)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    return path


# ------------------------------------------------------------------------------------------ all of it
def load_stations(tr: Traverse, frame: str) -> list[StationRaster]:
    """Every station with terrain, its DEM and its move into ``frame`` (``M = T_F_rover inv(T_tel)``)."""
    from pipeline.products.terrain import TerrainProducts
    from pipeline.run.workspace import Workspace

    out = []
    for s in tr.stations:
        if Workspace(s.workspace).manifest("dem") is None:
            continue
        tp = TerrainProducts.load(s.workspace)
        T, C = tr.pose_in(s.id, frame)
        out.append(StationRaster(s.id, tp.grid, tp.dem, tp.sigma_z, tp.dom, T @ invert_T(s.telemetry.matrix), T, C))
    return out


def write_products(tr: Traverse, out: str | Path, frame: str | None = None, log=lambda m: None) -> dict:
    """Write the traverse's products into ``out`` (in ``frame``; the traverse's first site frame by default);
    returns the summary written to ``out/products.json`` (files, grid, stations, seconds)."""
    t0 = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    frame = frame or tr.frames[0].name
    tr.frame(frame)
    rasters = load_stations(tr, frame)
    files: dict[str, str] = {}
    mosaic = None
    station_ids = [s.id for s in rasters]
    if rasters:
        mosaic = build_mosaic(rasters)
        g = mosaic.grid
        tags = {"traverse_stations": ",".join(f"{k}={sid}" for k, sid in enumerate(station_ids)),
                "site_frame": frame}
        layers = [("dem.tif", mosaic.dem, "height_up_m", None),
                  ("dom.tif", mosaic.dom, "reflectance_0_1", None),
                  ("sigma_z.tif", mosaic.sigma_z, "expected_sigma_z_m", None),
                  ("station.tif", mosaic.station, "station_index_see_traverse_stations_tag", STATION_NODATA)]
        for name, arr, value, nd in layers:
            files[name] = str(write_geotiff(out / name, arr, g, nodata=nd, frame=frame,
                                            tags={**tags, "value": value}))
        files["pose_sigma.tif"] = str(write_geotiff(
            out / "pose_sigma.tif", np.stack([mosaic.pose_sigma_h_m, mosaic.pose_sigma_z_m]), g, frame=frame,
            tags={**tags, "value": "station_pose_1sigma_m"},
            description=["pose_sigma_horizontal_semi_major_m", "pose_sigma_vertical_m"]))
        log(f"mosaic {g.n_north}x{g.n_east} cells of {g.cell_m} m from {len(rasters)} stations")
    marks = sheet_targets(tr, frame)
    gj = path_geojson(tr, frame, marks)
    files["path.geojson"] = str(atomic_write_text(out / "path.geojson", json.dumps(gj, indent=1) + "\n"))
    files["path.png"] = str(path_png(out / "path.png", tr, frame, marks, mosaic))
    stations = []
    for s in tr.stations:
        C = tr.pose_in(s.id, frame)[1]
        a, b, az = ellipse_axes(C[3:5, 3:5], 3.0)
        stations.append({"id": s.id, "index": station_ids.index(s.id) if s.id in station_ids else None,
                         "sigma_position_m": [float(np.sqrt(C[i, i])) for i in (3, 4, 5)],
                         "sigma_heading_deg": float(np.degrees(np.sqrt(C[2, 2]))),
                         "ellipse_3sigma_m": {"semi_major": a, "semi_minor": b, "azimuth_deg": az}})
    summary = {"frame": frame, "crs": _crs_text(frame), "files": {k: Path(v).name for k, v in files.items()},
               "grid": None if mosaic is None else {"north0_m": mosaic.grid.north0_m, "east0_m": mosaic.grid.east0_m,
                                                    "cell_m": mosaic.grid.cell_m, "n_north": mosaic.grid.n_north,
                                                    "n_east": mosaic.grid.n_east},
               "stations": stations,
               "targets": {st: sum(t.status == st for t in marks) for st in STATUS_STYLE},
               "seconds": round(time.perf_counter() - t0, 2)}
    atomic_write_text(out / "products.json", json.dumps(summary, indent=1) + "\n")
    return summary


if __name__ == "__main__":  # time the products of a built traverse: python -m pipeline.traverse.products DIR [OUT]
    import sys

    _tr = Traverse.load(sys.argv[1])
    _s = write_products(_tr, sys.argv[2] if len(sys.argv) > 2 else Path(sys.argv[1]) / "products", log=print)
    print(f"traverse products of {len(_tr.stations)} stations: {_s['seconds']:.1f} s")
