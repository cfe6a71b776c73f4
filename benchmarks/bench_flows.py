"""Cross-station displacement and the closed loop on the sample stations A -> B.

Prints the displacement error (position as % of the traverse, heading in
degrees) next to what telemetry alone gives (targets: <= 0.2 %, <= 0.05 deg),
and, for every sample target commanded at its station or after hand-off, the
simulated miss (px) on the truth for the production solver and for the naive
rotation-only solver aimed at the same target point, and whether each lands
in the downlinked block.

    .venv/bin/python benchmarks/bench_flows.py
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from pipeline.app.day import make_request, run_day  # noqa: E402
from pipeline.geometry.frames import hpr_deg_from_T_site_rover, invert_T, transform_points  # noqa: E402
from pipeline.inputs.station import Station  # noqa: E402
from pipeline.pointing.naive import naive_angles_rad  # noqa: E402
from pipeline.products.artifacts import load_displacement  # noqa: E402
from pipeline.rover.model import RoverModel  # noqa: E402
from pipeline.tools.simulator.closed_loop import simulate_sheet  # noqa: E402
from pipeline.tools.simulator.sample import ensure_sample  # noqa: E402
from pipeline.tools.simulator.truth import StationTruth  # noqa: E402


def naive_miss(sheet: dict, station_dir: Path, model: RoverModel) -> dict[str, tuple[float, bool]]:
    """Where the naive command for the same target would truly put it (px from the aim point, inside?)."""
    truth = StationTruth.of(station_dir)
    cam = truth.rover.mscam
    out = {}
    for c in sheet["commands"]:
        p_rover = np.array(c["target"]["rover_m"])
        yaw, pitch = np.rad2deg(naive_angles_rad(model, p_rover, c["mscam"]["aim_px"])[0])
        T = truth.T_site_rover @ truth.rover.T_rover(cam.frame, yaw, pitch)
        p_site = np.array(truth.targets[c["target_id"]]["site_ned_m"]) if c["target_id"] in truth.targets else \
            transform_points(truth.T_site_rover, p_rover)
        pc = transform_points(invert_T(T), p_site)
        uv = cam.project(pc[None])[0]
        b = c["mscam"]["block"]
        block = cam.grid.block(b["rows"], b["cols"], b["top_left_window"])
        out[c["target_id"]] = (float(np.hypot(*(uv - c["mscam"]["aim_px"]))), block.contains(*uv))
    return out


def main() -> dict:
    build = ensure_sample(log=lambda m: None)
    model = RoverModel.load("zhurong-nominal")
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        ra = run_day(make_request(build / "A"), Path(tmp) / "A")
        t1 = time.perf_counter()
        rb = run_day(make_request(build / "B", previous=Path(tmp) / "A"), Path(tmp) / "B")
        t2 = time.perf_counter()
        rec = load_displacement(Path(tmp) / "B")
        d = rec.as_dict()
    ta, tb = StationTruth.of(build / "A"), StationTruth.of(build / "B")
    pt, ht = hpr_deg_from_T_site_rover(tb.T_site_rover)
    trav = float(np.linalg.norm(pt[:2] - ta.T_site_rover[:2, 3]))
    pose = Station.open(build / "B").info.rover_pose
    e_tel = float(np.linalg.norm(np.array(pose.position_ned_m) - pt))
    e_bun = float(np.linalg.norm(np.array(d["position_ned_m"]) - pt))
    h_tel = float(pose.heading_deg - ht[0])
    h_bun = float(d["heading_deg"] - ht[0])
    if not rec.passed:
        print(f"displacement A -> B refused: {rec.reason}")
    used = [(p.pair_from, p.pair_to, p.inliers) for p in rec.pairs if p.inliers]
    print(f"displacement A -> B over a {trav:.2f} m traverse ({d['inliers']} inliers of {d['matches']} matches, "
          f"pairs (A, B, inliers) {used}, reprojection RMS {d['rms_px']:.2f} px)")
    print(f"  telemetry : position error {e_tel:.3f} m = {100 * e_tel / trav:.2f} % of the traverse, heading {h_tel:+.3f} deg")
    print(f"  estimated : position error {e_bun:.4f} m = {100 * e_bun / trav:.3f} % (target <= 0.2 %), "
          f"heading {h_bun:+.4f} deg (target <= 0.05 deg)")
    print(f"  predicted 1-sigma: position {np.linalg.norm(d['sigma_position_m']):.4f} m, heading {d['sigma_rotation_deg'][2]:.4f} deg")
    print(f"run times: station A {t1 - t0:.1f} s, station B with hand-off {t2 - t1:.1f} s")
    print(f"{'station':<8}{'target':<13}{'flow':<15}{'range m':>8}{'miss px':>9}{'in block':>9}{'naive miss px':>15}{'naive in':>9}")
    rows = []
    for sid, r in (("A", ra), ("B", rb)):
        sim = {x.target_id: x for x in simulate_sheet(r.sheet, build / sid, None, render=False)}
        nv = naive_miss(r.sheet, build / sid, model)
        for c in r.sheet["commands"]:
            s = sim[c["target_id"]]
            m, ins = nv[c["target_id"]]
            rows.append((sid, c["target_id"], s.miss_px, s.inside_block, m, ins))
            print(f"{sid:<8}{c['target_id']:<13}{c['flow']:<15}{c['range_m']:>8.2f}{s.miss_px:>9.1f}"
                  f"{'yes' if s.inside_block else 'NO':>9}{m:>15.1f}{'yes' if ins else 'NO':>9}")
        for x in r.sheet["refused"]:
            print(f"{sid:<8}{x['target_id']:<13}refused [{x['check']}]")
    return {"position_error_pct": 100 * e_bun / trav, "heading_error_deg": h_bun, "rows": rows}


if __name__ == "__main__":
    main()
