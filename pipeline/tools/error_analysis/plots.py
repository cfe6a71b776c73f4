"""Aiming-error maps for people and for re-plotting (the paper's Figs. 7-8, in the rover frame).

Each map is drawn over rover Y (lateral, right) x Z (forward) in metres, as a
PNG (200 dpi) and an SVG, with the mast's yaw axis marked and the sigma inputs
in the title.  The grid values themselves are written as NPZ and CSV (one row
per cell) so that anyone can re-plot them.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from pipeline.files.atomic import atomic_path, atomic_write_text  # noqa: E402

from .montecarlo import ErrorMaps  # noqa: E402

DPI = 200
WHICH = ("joint", "target", "combined")


def map_title(maps: ErrorMaps, which: str) -> str:
    """Title naming the error sources and their 1-sigma inputs."""
    j = f"mast joints {maps.joint_sigma_deg:g}° 1σ per axis"
    t = f"target location {maps.target_sigma_m:g} m 1σ per axis"
    src = {"joint": f"from {j}", "target": f"from {t}", "combined": f"combined: {j}\n+ {t}"}[which]
    return (f"Aiming error (3σ) {src}\n{maps.samples} Monte Carlo samples per cell, "
            f"ground plane at rover X = {maps.plane_x_m:g} m")


def _figure(maps: ErrorMaps, which: str, title: str | None = None):
    data = getattr(maps, f"{which}_3sigma_deg")
    fig, ax = plt.subplots(figsize=(5.6, 6.6), dpi=DPI, layout="constrained")
    Zg, Yg = np.meshgrid(maps.forward_m, maps.lateral_m)
    label = "aiming error, 3σ (deg)"
    if np.any(np.isfinite(data)) and np.nanmax(data) > np.nanmin(data):
        cs = ax.contourf(Yg, Zg, data, levels=14, cmap="viridis")
        lines = ax.contour(Yg, Zg, data, levels=cs.levels[::2], colors="k", linewidths=0.4)
        ax.clabel(lines, fmt="%.2f°", fontsize=6)
        fig.colorbar(cs, ax=ax, label=label)
    else:
        im = ax.pcolormesh(Yg, Zg, data, cmap="viridis", shading="auto")
        fig.colorbar(im, ax=ax, label=label)
    handles = []
    if np.any(~np.isfinite(data)):
        ax.contourf(Yg, Zg, (~np.isfinite(data)).astype(float), levels=[0.5, 1.5], colors="none", hatches=["xx"])
        from matplotlib.patches import Patch

        handles.append(Patch(facecolor="white", edgecolor="k", hatch="xx",
                             label="no valid command (joint limits, minimum range)"))
    if maps.mast_yz_m is not None:
        my, mz = maps.mast_yz_m
        handles += ax.plot([my], [mz], marker="^", color="red", markersize=9, markeredgecolor="k", linestyle="none",
                           label=f"mast yaw axis (Y {my:+.2f}, Z {mz:+.2f} m)")
        ax.annotate("mast", (my, mz), textcoords="offset points", xytext=(8, -4), fontsize=8, color="red")
        lo = min(maps.forward_m[0], mz) - 0.8  # room for the legend below the mast
        ax.set_ylim(lo, maps.forward_m[-1] + 0.1)
        ax.set_xlim(min(maps.lateral_m[0], my) - 0.1, max(maps.lateral_m[-1], my) + 0.1)
    if handles:
        ax.legend(handles=handles, loc="lower right", fontsize=7, framealpha=0.9)
    ax.set_xlabel("rover Y, right (m)")
    ax.set_ylabel("rover Z, forward (m)")
    ax.set_title(title or map_title(maps, which), fontsize=9)
    ax.set_aspect("equal")
    ax.grid(True, linewidth=0.3, alpha=0.5)
    return fig


def write_map(maps: ErrorMaps, which: str, stem: str | Path, title: str | None = None) -> tuple[Path, Path]:
    """``stem``.png (200 dpi) and ``stem``.svg of one 3-sigma field."""
    stem = Path(stem)
    out = []
    with matplotlib.rc_context({"svg.fonttype": "none"}):  # SVG text stays text: searchable, editable
        fig = _figure(maps, which, title)
        for fmt in ("png", "svg"):
            p = stem.with_suffix(f".{fmt}")
            with atomic_path(p) as tmp:
                fig.savefig(tmp, format=fmt)
            out.append(p)
        plt.close(fig)
    return out[0], out[1]


def write_map_png(maps: ErrorMaps, which: str, path: Path, title: str | None = None) -> Path:
    """The PNG (and its SVG sibling) of one field; returns the PNG path."""
    return write_map(maps, which, Path(path).with_suffix(""), title)[0]


def write_grids(maps: ErrorMaps, out_dir: Path, stem: str = "error_map") -> tuple[Path, Path]:
    """The grid values: ``stem``.npz (arrays, indexed [lateral, forward]) and ``stem``.csv (one row per cell)."""
    out_dir = Path(out_dir)
    npz = out_dir / f"{stem}.npz"
    arrays = {"forward_m": maps.forward_m, "lateral_m": maps.lateral_m,
              **{f"{w}_3sigma_deg": getattr(maps, f"{w}_3sigma_deg") for w in WHICH},
              "joint_sigma_deg": np.float64(maps.joint_sigma_deg), "target_sigma_m": np.float64(maps.target_sigma_m),
              "samples": np.int64(maps.samples), "plane_x_m": np.float64(maps.plane_x_m),
              "aim_px": np.asarray(maps.aim_px if maps.aim_px is not None else (np.nan, np.nan), float),
              "mast_yz_m": np.asarray(maps.mast_yz_m if maps.mast_yz_m is not None else (np.nan, np.nan), float)}
    with atomic_path(npz) as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, **arrays)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    buf.write(f"# mastaim aiming-error grid, 3-sigma in deg; rover frame, ground plane X = {maps.plane_x_m:g} m; "
              f"joint {maps.joint_sigma_deg:g} deg and target {maps.target_sigma_m:g} m 1-sigma per axis; "
              f"{maps.samples} samples per cell; empty = no valid command\n")
    w.writerow(["rover_y_m", "rover_z_m", *[f"{x}_3sigma_deg" for x in WHICH]])
    for i, y in enumerate(maps.lateral_m):
        for j, z in enumerate(maps.forward_m):
            vals = [getattr(maps, f"{x}_3sigma_deg")[i, j] for x in WHICH]
            w.writerow([f"{y:.6g}", f"{z:.6g}", *["" if not np.isfinite(v) else f"{v:.6f}" for v in vals]])
    csvp = atomic_write_text(out_dir / f"{stem}.csv", buf.getvalue())
    return npz, csvp


def read_grid_csv(path: Path) -> dict[str, np.ndarray]:
    """The CSV back as columns (NaN where a cell has no value)."""
    rows = [r for r in csv.reader(Path(path).read_text().splitlines()) if r and not r[0].startswith("#")]
    head, body = rows[0], rows[1:]
    return {h: np.array([float(r[k]) if r[k] else np.nan for r in body]) for k, h in enumerate(head)}


def write_error_maps(maps: ErrorMaps, out_dir: Path) -> dict[str, list[str]]:
    """All figures (PNG + SVG per field) and the grid data of ``maps`` into ``out_dir``."""
    out_dir = Path(out_dir)
    files: dict[str, list[str]] = {"png": [], "svg": []}
    for which in WHICH:
        png, svg = write_map(maps, which, out_dir / f"{which}_error")
        files["png"].append(str(png))
        files["svg"].append(str(svg))
    npz, csvp = write_grids(maps, out_dir)
    files["data"] = [str(npz), str(csvp)]
    return files
