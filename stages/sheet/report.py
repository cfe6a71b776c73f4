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

from .mscam_view import footprint, mscam_preview, to_dom_px


def _png(path: Path, img: np.ndarray) -> str:
    ok, buf = cv2.imencode(".png", img)
    atomic_write_bytes(path, buf.tobytes())
    return path.name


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
            cv2.polylines(rgb, [np.rint(to_dom_px(terrain, fp)).astype(np.int32)], True, (0, 200, 0), 2)
        x, y = np.rint(to_dom_px(terrain, np.array([site[:2]]))[0]).astype(int)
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
