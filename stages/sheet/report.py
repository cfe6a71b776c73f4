"""The run report: Markdown plus PNGs (DOM with targets and ROI footprints, hillshade, MSCam previews).

MSCam previews are rendered from the rebuilt terrain (DEM surface textured
with the DOM), never from truth: they show what the plan expects to see.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np

from pipeline.atomic import atomic_write_bytes, atomic_write_text
from pipeline.rover_model import RoverModel
from pipeline.terrain_products import TerrainProducts


def _png(path: Path, img: np.ndarray) -> str:
    ok, buf = cv2.imencode(".png", img)
    atomic_write_bytes(path, buf.tobytes())
    return path.name


def _to_dom_px(terrain: TerrainProducts, ne: np.ndarray) -> np.ndarray:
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


def mscam_preview(model: RoverModel, terrain: TerrainProducts, T_site_rover: np.ndarray, cmd: dict, step: int = 4):
    """MSCam frame rendered from the DEM + DOM at 1/step resolution, with the window grid and the block."""
    cam = model.mscam
    u, v = np.meshgrid(np.arange(step / 2 - 0.5, cam.width_px, step), np.arange(step / 2 - 0.5, cam.height_px, step))
    T = T_site_rover @ model.T_rover(cam.frame, cmd["mast"]["yaw_deg"], cmd["mast"]["pitch_deg"])
    d = cam.unproject(np.column_stack([u.ravel(), v.ravel()])) @ T[:3, :3].T
    t = terrain.cast(T[:3, 3], d)
    img = np.full(t.shape, 40.0)
    ok = np.isfinite(t)
    P = T[:3, 3] + d[ok] * t[ok, None]
    g = terrain.dom_at(P[:, 0], P[:, 1])
    img[ok] = np.where(np.isfinite(g), g * 255.0, 90.0)
    rgb = cv2.cvtColor(img.reshape(u.shape).clip(0, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)
    w = cam.grid.window_px // step
    for k in range(1, cam.grid.n_cols):
        cv2.line(rgb, (k * w, 0), (k * w, rgb.shape[0]), (90, 90, 90), 1)
    for k in range(1, cam.grid.n_rows):
        cv2.line(rgb, (0, k * w), (rgb.shape[1], k * w), (90, 90, 90), 1)
    u0, u1, v0, v1 = (np.array(cmd["mscam"]["block"]["edges_px"]) + 0.5) / step
    cv2.rectangle(rgb, (int(u0), int(v0)), (int(u1) - 1, int(v1) - 1), (0, 220, 0), 2)
    a = np.array(cmd["mscam"]["aim_px"]) / step
    cv2.drawMarker(rgb, (int(a[0]), int(a[1])), (255, 255, 0), cv2.MARKER_CROSS, 16, 1)
    cv2.putText(rgb, cmd["target_id"], (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 255, 255), 1)
    return rgb


def write_report(out: Path, terrain: TerrainProducts, sheet: dict, model: RoverModel, T_site_rover_dem: np.ndarray,
                 extra: dict | None = None) -> Path:
    """``out/report.md`` with its PNGs; returns the Markdown path.

    Targets are drawn from their rover coordinates through ``T_site_rover_dem``, the pose
    the DEM was built with, whatever site frame the sheet states.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    dom = cv2.imread(str(terrain.source / "dom.png"), cv2.IMREAD_GRAYSCALE)
    rgb = cv2.cvtColor(dom, cv2.COLOR_GRAY2BGR)
    for c in sheet["commands"]:
        fp = footprint(model, terrain, T_site_rover_dem, c)
        site = T_site_rover_dem[:3, :3] @ np.array(c["target"]["rover_m"]) + T_site_rover_dem[:3, 3]
        if fp is not None:
            cv2.polylines(rgb, [np.rint(_to_dom_px(terrain, fp)).astype(np.int32)], True, (0, 200, 0), 2)
        x, y = np.rint(_to_dom_px(terrain, np.array([site[:2]]))[0]).astype(int)
        cv2.circle(rgb, (x, y), 8, (0, 0, 255), 2)
        cv2.putText(rgb, c["target_id"], (x + 10, y - 10), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (0, 255, 255), 2)
    files = {"dom": _png(out / "dom_targets.png", rgb)}
    shutil.copy(terrain.source / "hillshade.png", out / "hillshade.png")
    files["hillshade"] = "hillshade.png"
    previews = {c["target_id"]: _png(out / f"mscam_{c['target_id']}.png", mscam_preview(model, terrain, T_site_rover_dem, c))
                for c in sheet["commands"]}
    lines = [f"# mastaim run report — station {sheet['station']}", "",
             f"Software {sheet['software']['version']} ({str(sheet['software']['git_commit'] or '')[:12]}), rover "
             f"{sheet['rover']['name']}, created {sheet['created_utc']}.", "",
             "## Commands", "",
             "| target | flow | yaw deg | pitch deg | range m | windows | 3σ deg | margin px |",
             "|---|---|---|---|---|---|---|---|"]
    for c in sheet["commands"]:
        e = c["aiming_error"]
        lines.append(f"| {c['target_id']} | {c['flow']} | {c['mast']['yaw_deg']:.4f} | {c['mast']['pitch_deg']:.4f} | "
                     f"{c['range_m']:.2f} | {','.join(map(str, c['mscam']['roi_windows']))} | {e['three_sigma_deg']:.2f} | "
                     f"{min(e['margin_px']):.0f}{' FLAG' if e['flagged'] else ''} |")
    if sheet["refused"]:
        lines += ["", "## Refused (no command)", ""]
        for r in sheet["refused"]:
            lines.append(f"- **{r['target_id']}** [{r['check']}]: {r['reason']}" + (f" — {r['advice']}" if r.get("advice") else ""))
    for k, v in (extra or {}).items():
        lines += ["", f"## {k}", "", v]
    lines += ["", "## Terrain", "", f"![DOM with targets and ROI footprints]({files['dom']})", "",
              f"![hillshade]({files['hillshade']})", "", "## MSCam previews (rendered from the rebuilt terrain)", ""]
    for tid, f in previews.items():
        lines.append(f"![{tid}]({f})")
    md = out / "report.md"
    atomic_write_text(md, "\n".join(lines) + "\n")
    return md
