"""Hand-off across a traverse (issue 30 items 4, 5): targets catalogued 2, 3 and 5 stations back, handed to station
k through the best connection (pipeline/traverse/handoff.py), re-identified on k's DOM (stages/aim/reidentify.py),
judged on the simulator's truth, the miss split where it comes from.

For each ``sample_data/traverse_*.yaml`` (or the names given): the stations' days and the traverse (with loop
closures) as bench_traverse builds them (the days in ``OUT/NAME/``, kept: the stage keys decide reuse).  Then,
for every back in (2, 3, 5) and every station pair (i, k = i + back), a target is placed on the true terrain: in
i's far field (``FAR_M`` from i's rover), 2-4.5 m from k, seen by one of i's navcam pairs (the truth's
projection, not occluded) and measured on both stations' DEMs.  It is picked as a scientist picks it on i's
products: where i's stereo puts the navcam pixel the truth projects it to, that DOM position, its DEM height
(``pick`` with ``site_ned_m``).  Handed to k with re-identification and without it (the catalogue position
moved through the chain), each command is run on k's truth: the miss (px) of the true point from the aim point
and whether it lands inside its 2x3 block; beside them the floor: the true point in k's rover frame commanded with
k's planning rover (the miss its rover model leaves).  The split: the commanded point's horizontal and height
errors (k's DEM frame) and the miss with only one of them; k's DEM and k's own stereo points' heights at the true
spot against the truth; and where k's own DOM shows the target (found as the scientist's pick finds it on i's),
commanded with its DEM height: the best a re-identification on k's products can do.  The scenario's own early targets (catalogued at A) are handed to
every later station in reach too.

    nice -n 10 .venv/bin/python benchmarks/bench_traverse_handoff.py [plains] [dunes] [--max-per-back N]

(the days and traverses in $BENCH_TRAVERSE_HANDOFF_OUT, default the system temp dir's bench_traverse_handoff/)
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from benchmarks.bench_traverse import SETTINGS, stations
from pipeline.app.day import make_request, run_day
from pipeline.app.traverse import build_traverse
from pipeline.app.traverse_handoff import built_station, handoff_target
from pipeline.errors import TargetRefused
from pipeline.geometry.frames import invert_T, transform_points
from pipeline.inputs.station import Station
from pipeline.inputs.targets import Target
from pipeline.products.artifacts import load_picks
from pipeline.products.results import Command
from pipeline.products.terrain import TerrainProducts
from pipeline.rover.model import RoverModel
from pipeline.run.workspace import Workspace
from pipeline.tools.simulator.closed_loop import truth_scene
from pipeline.tools.simulator.truth import StationTruth
from pipeline.traverse.model import Traverse
from stages.aim.plan import plan_command
from stages.aim.reidentify import ReidSettings, reidentify
from stages.pick.picking import pick
from stages.pick.stereo_height import SEARCH_BAND_M, stereo_points_near

OUT = Path(os.environ.get("BENCH_TRAVERSE_HANDOFF_OUT") or Path(tempfile.gettempdir()) / "bench_traverse_handoff")
BACKS = (2, 3, 5)
FAR_M = (6.0, 11.5)  # i's far field
NEAR_M = (2.0, 5.0)  # from k
#: the days' settings: the mini stations' (512-px navcams) with a DEM out to 12.5 m, so that a station's far field
#: reaches ground a station two or more drives on (8 m each) stands near
GRID = {"half_extent_m": 13.0, "max_range_m": 12.5}
MISS_GOAL_PX = 12.0


def settings_file() -> Path:
    import yaml

    raw = yaml.safe_load(SETTINGS.read_text())
    raw.setdefault("terrain", {}).setdefault("grid", {}).update(GRID)
    out = OUT / "settings.yaml"
    out.parent.mkdir(parents=True, exist_ok=True)
    text = yaml.safe_dump(raw, sort_keys=False)
    if not out.exists() or out.read_text() != text:
        out.write_text(text)
    return out


def traverse(name: str):
    sc, build = stations(name)
    ws = []
    for s in sc.stations:
        w = OUT / name / s.id
        run_day(make_request(build / s.id, settings_file=settings_file()), w)
        ws.append(w)
    folder = OUT / name / "traverse"  # built again: the days' products may have changed
    build_traverse(ws, folder, loop_closures=True, products=False, log=lambda m: print("  " + m, flush=True))
    return sc, build, Traverse.load(folder)


def on_truth(cmd: Command, truth: StationTruth, p_true: np.ndarray) -> tuple[float, bool]:
    """(miss of the true point from the aim point in px, inside the block) of a command on the station's truth."""
    m = truth.rover
    cam = m.mscam
    T = truth.T_site_rover @ m.T_rover(cam.frame, cmd.mast.yaw_deg, cmd.mast.pitch_deg)
    pc = transform_points(invert_T(T), p_true)
    if pc[2] <= 0:
        return float("inf"), False
    uv = cam.project(pc[None])[0]
    b = cmd.mscam.block
    block = cam.grid.block(b.rows, b.cols, b.top_left_window)
    aim = cmd.mscam.aim_px
    return float(np.hypot(uv[0] - aim[0], uv[1] - aim[1])), bool(block.contains(*uv))


def _measured(terrain: TerrainProducts, p: np.ndarray) -> bool:
    at = terrain.surface_at(p[0], p[1])
    return bool(at.measured_weight > 0.5 and np.isfinite(terrain.dom_at(p[0], p[1])[0]))


# k's stereo points at a spot: the height its own points give there, beside its DEM's (does the DEM's fit bias it?)
def spot_points(ws, station: Station, model: RoverModel, n: float, e: float, height_m: float,
                radius_m: float, band_m: float = SEARCH_BAND_M) -> np.ndarray:
    """Stereo points (DEM frame NED, (M, 3) m) within ``radius_m`` horizontally of (n, e) and ``band_m`` of
    ``height_m`` up: the pick's own search (``stages.pick.stereo_height.stereo_points_near``)."""
    P, _ = stereo_points_near(ws, station, model, n, e, height_m, radius_m)
    return P[np.abs(-P[:, 2] - height_m) <= band_m]


def spot_height(ws, station: Station, model: RoverModel, n: float, e: float, height_m: float,
                radius_m: float = 0.04, min_points: int = 12) -> float:
    """The median height up (m) of the station's stereo points within ``radius_m`` of (n, e) (searched around
    ``height_m``, the DEM's); NaN with fewer than ``min_points``."""
    P = spot_points(ws, station, model, n, e, height_m, radius_m)
    return float(np.median(-P[:, 2])) if len(P) >= min_points else float("nan")


def place(build: Path, tr: Traverse, i: str, k: str, terrains: dict, scenes: dict):
    """True target points for the pair (i, k) and the navcam pixel of i that sees each, the farthest from i
    first."""
    ti, tk = StationTruth.of(build / i), StationTruth.of(build / k)
    Ti, Tk = ti.T_site_rover, tk.T_site_rover
    st_i = Station.open(build / i)
    tel = {s: Station.open(build / s).T_site_rover() for s in (i, k)}
    terr = ti.terrain
    cands = []
    head_k = np.arctan2(Tk[1, 2], Tk[0, 2])  # the rover's Z is forward
    for d in np.arange(NEAR_M[0], NEAR_M[1] + 1e-9, 0.5):
        for b in np.deg2rad(np.arange(0, 360, 10)):
            if abs((b - head_k + np.pi) % (2 * np.pi) - np.pi) > np.deg2rad(150):  # the mast's yaw reaches it
                continue
            n, e = Tk[0, 3] + d * np.cos(b), Tk[1, 3] + d * np.sin(b)
            di = float(np.hypot(n - Ti[0, 3], e - Ti[1, 3]))
            if FAR_M[0] <= di <= FAR_M[1]:
                cands.append((-di, n, e))
    cam_name = st_i.navcam.camera_left
    model = ti.rover
    cam = model.camera(cam_name)
    scene = scenes.setdefault(i, truth_scene(ti))
    for _, n, e in sorted(cands):
        h = float(terr.height_at(np.array([n]), np.array([e]))[0])
        p = np.array([n, e, -h])
        if not all(_measured(terrains[s], transform_points(tel[s] @ invert_T(T), p))
                   for s, T in ((i, Ti), (k, Tk))):
            continue
        for pair, (yaw, pitch) in ti.mast.items():
            T_cam = Ti @ model.T_rover(cam.frame, yaw, pitch)
            pc = transform_points(invert_T(T_cam), p)
            if pc[2] <= 0.5:
                continue
            u, v = cam.project(pc[None])[0]
            if not (20 <= u <= cam.width_px - 20 and 20 <= v <= cam.height_px - 20):
                continue
            o = T_cam[:3, 3]
            dv = p - o
            dist = float(np.linalg.norm(dv))
            t_hit, _, _ = scene.cast(o[None], (dv / dist)[None].astype(np.float32))
            if t_hit[0] < dist - 0.03:
                continue
            yield p, pair, float(u), float(v)
            break


def truth_terrain(build: Path, sid: str) -> TerrainProducts:
    """The simulator's true albedo and heights as terrain products (the ground as it is)."""
    from pipeline.formats.geotiff import read_geotiff

    alb, g, _ = read_geotiff(build / sid / "truth" / "albedo.tif")
    dem, _, _ = read_geotiff(build / sid / "truth" / "dem.tif")
    z = np.zeros(alb.shape, np.float32)
    return TerrainProducts(g, dem.astype(np.float32), z, np.zeros(alb.shape, np.uint8), alb.astype(np.float32), Path("."))


def scientist_pick(build: Path, ws: Path, sid: str, tid: str, p_true: np.ndarray, terrain: TerrainProducts,
                   truth: TerrainProducts):
    """The target as a scientist picks it on station ``sid``'s products: where its DOM shows the target (the true
    ground's look around it found on the DOM, as the eye finds it: NCC of the true albedo over 1.2 m), that DOM
    position with the DEM height there (the pick stage's ``site_ned_m`` pick).  None when the DOM does not show
    it unambiguously."""
    st = Station.open(build / sid)
    T = st.T_site_rover() @ invert_T(StationTruth.of(build / sid).T_site_rover)  # the truth's frame -> the DEM's
    rng = float(np.linalg.norm(p_true - StationTruth.of(build / sid).T_site_rover[:3, 3]))
    seen = reidentify(truth, p_true, terrain, T, np.eye(2) * 0.15**2, ReidSettings(min_score=0.4), range_from_m=rng)
    if not seen.found:
        return None, seen.reason
    n, e = (float(x) for x in seen.ne_m)
    h = float(terrain.height_at(n, e)[0])
    if not np.isfinite(h):
        return None, "no DEM height there"
    model = RoverModel.load(st.rover_ref())
    t = Target(id=tid, site_ned_m=(n, e, -h), range_m=(1.5, 7.0))
    try:
        return pick(t, st, Workspace(ws), model, terrain, force=True), None  # the far field: thin, as picked
    except TargetRefused as exc:
        return None, exc.reason


def bench(name: str, max_per_back: int) -> list[dict]:
    print(f"\n== traverse {name}", flush=True)
    _sc, build, tr = traverse(name)
    ids = [s.id for s in tr.stations]
    terrains = {s: TerrainProducts.load(tr.station(s).workspace) for s in ids}
    scenes: dict = {}
    truths: dict = {}
    cases = []
    for back in BACKS:
        n = 0
        for a in range(len(ids) - back):
            if n >= max_per_back:
                break
            i, k = ids[a], ids[a + back]
            tid, why = f"far_{i}{k}", None
            for tries, (p, _, _, _) in enumerate(place(build, tr, i, k, terrains, scenes)):
                if tries >= 6:
                    break
                pt, why = scientist_pick(build, Path(tr.station(i).workspace), i, tid, p, terrains[i],
                                         truths.setdefault(i, truth_terrain(build, i)))
                if pt is not None:
                    cases.append((back, i, k, tid, pt, p))
                    n += 1
                    break
            else:
                if why:
                    print(f"  {tid}: not picked on {i}'s DOM ({why})")
        if n == 0:
            print(f"  {back} back: no station pair with ground both see in reach (i's far field {FAR_M} m, "
                  f"{NEAR_M} m from k)")
    # the scenario's own early targets, handed to each later station in reach (as catalogued)
    truth_a = StationTruth.of(build / ids[0]).targets
    for pt in load_picks(tr.station(ids[0]).workspace).picked:
        lo, hi = pt.range_m
        for k in ids[2:]:
            Tk = StationTruth.of(build / k).T_site_rover
            p = np.array(truth_a[pt.id]["site_ned_m"])
            if lo + 0.5 <= np.hypot(*(p[:2] - Tk[:2, 3])) <= hi - 0.3 and np.hypot(*(p[:2] - StationTruth.of(
                    build / ids[0]).T_site_rover[:2, 3])) > hi:
                cases.append((ids.index(k), ids[0], k, pt.id, pt, p))
    built = {}
    rows = []
    print("  columns: pick cm = the scientist's pick on i's products from the truth (horizontal); err/sig cm = the "
          "commanded point's error and sigma (k's DEM frame); floor px = the true point commanded; h cm, up cm = the "
          "commanded point's horizontal and height error, h px / up px = the miss with only that error (the other "
          "true); dzDEM / dzSt = k's DEM / k's own stereo points' height at the true spot less the truth (cm); kv cm = "
          "the re-identified point from where k's DOM shows the target (found as the scientist finds it on i's), kv px "
          "= the miss commanding that k-view point (the best a re-identification on k's products can do)")
    print(f"  {'target':<10}{'back':>5} {'from':>4}{'to':>3} {'d_i m':>6}{'d_k m':>6} | {'pick cm':>8} {'connection':<31}| "
          f"{'reid':>5}{'moved cm':>9}{'err cm':>7}{'sig cm':>7}{'miss px':>8}{'in':>4} | {'catalogue':>9}{'miss px':>8}{'in':>4} | "
          f"{'floor px':>8} | {'h cm':>5}{'up cm':>6}{'h px':>7}{'up px':>7} | {'dzDEM':>6}{'dzSt':>6} | {'kv cm':>6}{'kv px':>7}")
    for back, i, k, tid, pt, p_true in cases:
        t0 = time.perf_counter()
        truth = StationTruth.of(build / k)
        b = built.setdefault(k, built_station(Path(tr.station(k).workspace)))
        res = {}
        T_dem_true = Station.open(build / i).T_site_rover() @ invert_T(StationTruth.of(build / i).T_site_rover)
        for key, reid in (("reid", ReidSettings()), ("catalogue", None)):
            d = handoff_target(tr, pt, i, k, built=b, reid=reid)
            if isinstance(d.decision, Command):
                miss, inside = on_truth(d.decision, truth, p_true)
            else:
                miss, inside = float("nan"), False
            res[key] = (d, miss, inside)
        d, miss, inside = res["reid"]
        _, miss_c, inside_c = res["catalogue"]
        # the floor: the true point in k's rover frame, commanded with k's planning rover (its model's error)
        p_rover = transform_points(invert_T(truth.T_site_rover), p_true)
        floor = plan_command(b.model, Target(id=tid, rover_m=tuple(float(x) for x in p_rover), range_m=(1.0, 15.0)),
                             b.T_site_rover, b.settings, b.current_mast_deg)
        miss_x = on_truth(floor, truth, p_true)[0]
        Ti, Tk = StationTruth.of(build / i).T_site_rover, truth.T_site_rover
        found = d.position.get("reidentified", {}) if isinstance(d.decision, Command) else {}
        used = isinstance(d.decision, Command) and "re-identified" in d.position.get("position_from", "")
        moved = 100 * np.hypot(*found["offset_m"]) if used and "offset_m" in found else float("nan")
        conn = f"{d.connection.kind}: {'-'.join(d.connection.chain)}"
        T_tel_k = Station.open(build / k).T_site_rover()
        e_h = e_z = miss_h = miss_z = float("nan")
        # k's heights at the true spot (its DEM frame): its DEM's and its stereo points' (spot_height), less the truth
        q_true = transform_points(T_tel_k @ invert_T(Tk), p_true)
        h_dem = float(b.terrain().height_at(q_true[0], q_true[1])[0])
        sh = spot_height(b.ws, b.station, b.model, q_true[0], q_true[1], h_dem) if np.isfinite(h_dem) else np.nan
        dz_dem, dz_st = 100 * (h_dem + q_true[2]), 100 * (sh + q_true[2])
        # where k's own products show the target (the true ground's look found on k's DOM, as the scientist's pick
        # finds it on i's), k's DEM height there: the best a re-identification on k's products can do; its miss
        pk_view, _ = scientist_pick(build, Path(tr.station(k).workspace), k, tid, p_true, b.terrain(),
                                    truths.setdefault(k, truth_terrain(build, k)))
        miss_v = e_v = float("nan")
        if pk_view is not None:
            r_view = transform_points(invert_T(T_tel_k), pk_view.p_site)
            cv = plan_command(b.model, Target(id=tid, rover_m=tuple(float(x) for x in r_view),
                                              range_m=(1.0, 15.0)), b.T_site_rover, b.settings, b.current_mast_deg)
            miss_v = on_truth(cv, truth, p_true)[0]
            if isinstance(d.decision, Command):  # the re-identified point from k's own view of the target (cm)
                e_v = 100 * float(np.hypot(*(transform_points(T_tel_k, np.array(d.decision.target.rover_m))[:2]
                                             - pk_view.p_site[:2])))
        if isinstance(d.decision, Command):  # the commanded point against the truth, in k's DEM frame (cm)
            q_cmd = transform_points(T_tel_k, np.array(d.decision.target.rover_m))
            e_cmd = 100 * float(np.linalg.norm(q_cmd - q_true))
            e_h, e_z = 100 * float(np.hypot(*(q_cmd[:2] - q_true[:2]))), 100 * float(q_true[2] - q_cmd[2])
            s_cmd = 100 * d.decision.target.sigma_m
            # the split: the commanded point with only its horizontal error, then with only its height error
            def miss_of(q):
                r = transform_points(invert_T(T_tel_k), q)
                c = plan_command(b.model, Target(id=tid, rover_m=tuple(float(x) for x in r), range_m=(1.0, 15.0)),
                                 b.T_site_rover, b.settings, b.current_mast_deg)
                return on_truth(c, truth, p_true)[0]
            miss_h = miss_of(np.array([q_cmd[0], q_cmd[1], q_true[2]]))
            miss_z = miss_of(np.array([q_true[0], q_true[1], q_cmd[2]]))
        else:
            e_cmd = s_cmd = float("nan")
        e_pick = 100 * float(np.linalg.norm(pt.p_site[:2] - transform_points(T_dem_true, p_true)[:2]))
        ok_c = "cmd" if isinstance(res["catalogue"][0].decision, Command) else res["catalogue"][0].decision.check
        print(f"  {tid:<10}{back:>5} {i:>4}{k:>3} {np.linalg.norm(p_true[:2] - Ti[:2, 3]):6.1f}"
              f"{np.linalg.norm(p_true[:2] - Tk[:2, 3]):6.1f} | {e_pick:8.1f} {conn:<32}| {'yes' if used else 'no':>5}{moved:9.1f}{e_cmd:7.1f}{s_cmd:7.1f}"
              f"{miss:8.1f}{'yes' if inside else 'NO':>4} | {ok_c:>9}{miss_c:8.1f}{'yes' if inside_c else 'NO':>4}"
              f" | {miss_x:8.1f} | {e_h:5.1f}{e_z:6.1f}{miss_h:7.1f}{miss_z:7.1f} | {dz_dem:6.1f}{dz_st:6.1f} | {e_v:6.1f}{miss_v:7.1f}  ({time.perf_counter() - t0:.1f} s)",
              flush=True)
        if not isinstance(d.decision, Command):
            print(f"      refused: {d.decision.check}: {d.decision.reason[:200]} ... {d.decision.reason[-200:]}")
        elif not used:
            print(f"      {d.position.get('reidentification', '')}")
        rows.append({"scenario": name, "target": tid, "back": back, "from": i, "to": k, "reid_used": used,
                     "commanded": isinstance(d.decision, Command), "miss": miss, "inside": inside,
                     "miss_catalogue": miss_c, "inside_catalogue": inside_c, "miss_exact": miss_x, "miss_kview": miss_v,
                     "far_pick": tid.startswith("far_")})
    return rows


def summary(rows: list[dict]) -> None:
    print("\n== summary")
    for back in BACKS:
        r = [x for x in rows if x["back"] == back]
        if r:
            print(f"  {back} back: {sum(x['commanded'] and x['inside'] for x in r)} of {len(r)} commanded inside "
                  f"their 2x3 block on the truth, {sum(not x['commanded'] for x in r)} refused (with "
                  f"re-identification; {sum(x['reid_used'] for x in r)} re-identified); the catalogue position alone: "
                  f"{sum(x['inside_catalogue'] for x in r)} of {len(r)} inside")
    far = [x for x in rows if x["far_pick"]]
    if far:
        m = np.array([x["miss"] for x in far])
        mc = np.array([x["miss_catalogue"] for x in far])
        def st(v):  # max, median over the commanded ones (NaN: refused)
            v = v[np.isfinite(v)]
            return (f"max {v.max():.1f} px, median {np.median(v):.1f} px over {v.size} commanded" if v.size
                    else "none commanded")

        print(f"  far-field picks ({len(far)}): miss after re-identification {st(m)} (goal <= {MISS_GOAL_PX:g}, "
              f"{int(np.sum(m <= MISS_GOAL_PX))} of {len(far)} within it); catalogue position: {st(mc)}; "
              f"{sum(x['reid_used'] for x in far)} of {len(far)} re-identified; "
              f"the floor (the true point in k's rover frame, k's planning rover): {st(np.array([x['miss_exact'] for x in far]))}; "
              f"k's own view of the target commanded: {st(np.array([x['miss_kview'] for x in far]))}")
    other = [x for x in rows if not x["far_pick"]]
    for x in other:
        print(f"  {x['scenario']} {x['target']} ({x['back']} back, {x['from']} -> {x['to']}): "
              f"{'commanded' if x['commanded'] else 'refused'}, miss {x['miss']:.1f} px "
              f"{'inside' if x['inside'] else 'outside'}")


if __name__ == "__main__":
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    mpb = 3
    if "--max-per-back" in sys.argv:
        mpb = int(sys.argv[sys.argv.index("--max-per-back") + 1])
        args = [a for a in args if a != str(mpb)]
    names = args or sorted(p.stem.removeprefix("traverse_") for p in (REPO / "sample_data").glob("traverse_*.yaml"))
    t0 = time.perf_counter()
    rows = []
    for n in names:
        rows += bench(n, mpb)
    summary(rows)
    print(f"  {time.perf_counter() - t0:.0f} s (a shared machine)")
