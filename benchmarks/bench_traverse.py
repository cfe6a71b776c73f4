"""Traverse accuracy (issue 30): every station's pose against the truth on the simulated traverses.

For each ``sample_data/traverse_*.yaml`` (or the names given): the stations are built (cached in
``sample_data/build_traverse_NAME/``), each station's day is run on its own (``/tmp/bench_traverse/NAME/``, kept:
the stage keys decide reuse), and the traverse is built from the workspaces twice -- the chain of registrations
alone (``loop_closures=False``) and with the loop closures -- (pipeline/app/traverse.py, GTSAM pose graph).
Printed per station: the distance travelled, the position error as % of it and the heading error for the
odometry (telemetry) alone, the chain and the chain with the loop closures, and the NEES of the solved pose
(6 dof); then the NEES over all stations against its chi-square 95 % bounds: summed over the stations (their
errors are correlated along the chain, so this sum spreads wider than its chi-square), with the joint covariance
of all stations (the graph re-solved from the recorded edges: the chi-square test), and of the odometry and the
registration edges, each against its own covariance.

    nice -n 10 .venv/bin/python benchmarks/bench_traverse.py [plains] [dunes] [--build-root DIR]
    nice -n 10 .venv/bin/python benchmarks/bench_traverse.py plains --cost    # the planning cost per station k

``--cost`` (:func:`cost`): the table of issue 30's cost acceptance -- per station k, its cold day in the traverse
(``--previous``, ``--traverse``), the traverse's update with it (graph, loop closures, products), their ratio;
the products of the whole traverse from nothing.
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from itertools import pairwise
from pathlib import Path

import numpy as np
import yaml
from scipy.spatial.transform import Rotation
from scipy.stats import chi2

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from pipeline.app.day import make_request, run_day
from pipeline.app.traverse import build_traverse
from pipeline.geometry.frames import T_site_rover_from_pose, hpr_deg_from_T_site_rover
from pipeline.tools.simulator.traverse import TraverseScenario
from pipeline.tools.simulator.traverse import build_traverse as build_stations

SETTINGS = REPO / "tests" / "data" / "mini_settings.yaml"
OUT = Path(tempfile.gettempdir()) / "bench_traverse"


def _fingerprint(path: Path, rover: Path) -> str:
    import hashlib

    from pipeline.run.codehash import code_key, module_closure

    h = hashlib.sha256(path.read_bytes() + rover.read_bytes())
    h.update(code_key(module_closure("pipeline.tools.simulator.traverse")).encode())
    return h.hexdigest()


def stations(name: str, build_root: Path | None = None) -> tuple[TraverseScenario, Path]:
    """The traverse's station archives, built if missing or stale (in ``build_root``, default sample_data/)."""
    import shutil

    path = REPO / "sample_data" / f"traverse_{name}.yaml"
    raw = yaml.safe_load(path.read_text())
    rover = (REPO / raw["rover_config"]).resolve()
    raw["rover_config"] = str(rover)
    sc = TraverseScenario.model_validate(raw)
    build = (build_root or REPO / "sample_data") / f"build_traverse_{name}"
    fp = _fingerprint(path, rover)
    m = build / "manifest.json"
    if not (m.exists() and json.loads(m.read_text()).get("fingerprint") == fp):
        t0 = time.perf_counter()
        if build.exists():
            shutil.rmtree(build)
        build_stations(sc, build, log=lambda msg: print("  " + msg, flush=True))
        for s in sc.stations:
            shutil.copy(rover, build / s.id / "rover.yaml")
            st = yaml.safe_load((build / s.id / "station.yaml").read_text())
            st["rover_config"] = "rover.yaml"
            (build / s.id / "station.yaml").write_text(yaml.safe_dump(st, sort_keys=False))
        m.write_text(json.dumps({"fingerprint": fp}))
        print(f"  built {len(sc.stations)} stations in {time.perf_counter() - t0:.0f} s", flush=True)
    return sc, build


def _T(p: dict) -> np.ndarray:
    return T_site_rover_from_pose(p["position_ned_m"], p["heading_deg"], p["pitch_deg"], p["roll_deg"])


def _err(T_est: np.ndarray, T_true: np.ndarray) -> np.ndarray:
    """[rotation (rad), translation (m)] with T_true = (exp(d) R_est, t_est + dt): the project's convention."""
    d = Rotation.from_matrix(T_true[:3, :3] @ T_est[:3, :3].T).as_rotvec()
    return np.r_[d, T_true[:3, 3] - T_est[:3, 3]]


def _head(T_est, T_true) -> float:
    return float((hpr_deg_from_T_site_rover(T_est)[1][0] - hpr_deg_from_T_site_rover(T_true)[1][0] + 180) % 360 - 180)


def joint_nees(tr, truth: dict) -> tuple[float, int]:
    """The NEES of all station poses but the first (which defines the site frame) with their joint covariance:
    the graph re-solved from the traverse's recorded edges (GTSAM, pipeline.traverse.graph), chi-square with
    6 (n - 1) dof when the covariances are right (the sum of the stations' own NEES is not: their errors are
    correlated along the chain)."""
    from pipeline.traverse.graph import Between, solve

    ids = [s.id for s in tr.stations]
    first = tr.station(ids[0]).telemetry
    edges = [Between(e.from_station, e.to_station, e.pose.matrix, e.pose.cov) for e in tr.edges]
    sol = solve(ids, first.matrix, first.cov, edges, {s.id: s.pose.matrix for s in tr.stations})
    e = np.concatenate([_err(sol.poses[sid], truth[sid]) for sid in ids[1:]])
    J = sol.joint[6:, 6:]
    return float(e @ np.linalg.solve(J, e)), len(e)


def edge_nees(tr, truth: dict, kind: str) -> tuple[float, int]:
    """The summed NEES of the traverse's edges of ``kind`` (each measured T_from_to against the true relative
    pose, with its own covariance in the from-rover's axes): independent measurements, chi-square with 6 dof
    per edge when their covariances are right."""
    from pipeline.geometry.frames import invert_T

    tot, n = 0.0, 0
    for ed in tr.edges:
        if ed.kind != kind:
            continue
        Zt = invert_T(truth[ed.from_station]) @ truth[ed.to_station]
        d = _err(ed.pose.matrix, Zt)
        tot += float(d @ np.linalg.solve(ed.pose.cov, d))
        n += 6
    return tot, n


def _bounds(total: float, dof: int) -> str:
    lo, hi = chi2.ppf(0.025, dof), chi2.ppf(0.975, dof)
    return f"{total:.1f} over {dof} dof; chi2 95% [{lo:.1f}, {hi:.1f}] {'inside' if lo <= total <= hi else 'OUTSIDE'}"


def bench(name: str, build_root: Path | None = None) -> dict:
    print(f"\n== traverse {name}", flush=True)
    sc, build = stations(name, build_root)
    ids = [s.id for s in sc.stations]
    t0 = time.perf_counter()
    ws = []
    for sid in ids:
        w = OUT / name / sid
        run_day(make_request(build / sid, settings_file=SETTINGS), w)
        ws.append(w)
    t_days = time.perf_counter() - t0
    t0 = time.perf_counter()
    log = lambda m: print("  " + m, flush=True)
    chain = build_traverse(ws, OUT / name / "traverse_chain", loop_closures=False, log=log)
    t_chain = time.perf_counter() - t0
    t0 = time.perf_counter()
    loop = build_traverse(ws, OUT / name / "traverse_loop", loop_closures=True, log=log)
    t_loop = time.perf_counter() - t0
    frame = chain.frames[0].name
    truth = {sid: _T(yaml.safe_load((build / sid / "truth" / "pose.yaml").read_text())) for sid in ids}
    dist, travelled = {ids[0]: 0.0}, 0.0
    for a, b in pairwise(ids):
        travelled += float(np.linalg.norm(truth[b][:2, 3] - truth[a][:2, 3]))
        dist[b] = travelled
    n = len(ids)
    print(f"  days {t_days:.0f} s ({t_days / n:.1f} s per station), traverse (chain) {t_chain:.0f} s "
          f"({t_chain / n:.1f} s per station), with loop closures {t_loop:.0f} s ({t_loop / n:.1f} s per station; "
          f"products included); edges: {sum(e.kind == 'registration' for e in chain.edges)} of {n - 1} drives "
          f"registered, {sum(bool(e.detail.get('loop_closure')) for e in loop.edges)} loop closures "
          f"({', '.join(e.from_station + '-' + e.to_station for e in loop.edges if e.detail.get('loop_closure'))})")
    print(f"  {'station':>7} {'dist_m':>7} | {'odometry %':>10} {'head deg':>9} | {'chain %':>8} {'head deg':>9} "
          f"{'NEES':>6} | {'loop %':>7} {'head deg':>9} {'NEES':>6}")
    nees = {"chain": [], "loop": []}
    rows = []
    for sid in ids:
        T_odo = chain.station(sid).telemetry.matrix
        row = [sid, dist[sid]]
        for T in (T_odo,):
            row += [np.linalg.norm(T[:3, 3] - truth[sid][:3, 3]), _head(T, truth[sid])]
        for key, tr in (("chain", chain), ("loop", loop)):
            T, C = tr.pose_in(sid, frame)
            e = _err(T, truth[sid])
            n = float(e @ np.linalg.solve(C + 1e-12 * np.eye(6), e)) if sid != ids[0] else float("nan")
            if sid != ids[0]:
                nees[key].append(n)
            row += [np.linalg.norm(T[:3, 3] - truth[sid][:3, 3]), _head(T, truth[sid]), n]
        rows.append(row)
        d_m = row[1]

        def pct(x, d_m=d_m):
            return 100 * x / d_m if d_m > 0 else 0.0

        print(f"  {sid:>7} {row[1]:7.1f} | {pct(row[2]):10.2f} {row[3]:+9.3f} | {pct(row[4]):8.3f} {row[5]:+9.3f} "
              f"{row[6]:6.1f} | {pct(row[7]):7.3f} {row[8]:+9.3f} {row[9]:6.1f}")
    for key in ("chain", "loop"):
        k = len(nees[key])
        lo, hi = chi2.ppf(0.025, 6 * k), chi2.ppf(0.975, 6 * k)
        tot = sum(nees[key])
        print(f"  NEES {key}: total {tot:.1f} over {k} stations x 6 dof; chi2 95% [{lo:.1f}, {hi:.1f}] "
              f"{'inside' if lo <= tot <= hi else 'OUTSIDE'}")
    joint = {}
    for key, tr in (("chain", chain), ("loop", loop)):
        joint[key] = joint_nees(tr, truth)
        print(f"  NEES {key}, all stations jointly: {_bounds(*joint[key])}")
    edges = {k: edge_nees(loop, truth, k) for k in ("odometry", "registration")}
    for k, v in edges.items():
        print(f"  NEES of the {k} edges (each with its own covariance): {_bounds(*v)}")
    end = rows[-1]
    print(f"  end of traverse ({end[1]:.1f} m): odometry {100 * end[2] / end[1]:.2f} % {end[3]:+.3f} deg; chain "
          f"{100 * end[4] / end[1]:.3f} % {end[5]:+.3f} deg; with loop closures {100 * end[7] / end[1]:.3f} % "
          f"{end[8]:+.3f} deg")
    goal = 100 * end[7] / end[1] <= 0.3 and abs(end[8]) <= 0.05
    print(f"  goal (end <= 0.3 % and <= 0.05 deg with the loop closures): {'met' if goal else 'NOT met'}; loop "
          f"closure {'smaller' if end[7] < end[4] else 'NOT smaller'} than the chain in position, "
          f"{'smaller' if abs(end[8]) < abs(end[5]) else 'NOT smaller'} in heading; odometry at the end "
          f"{100 * end[2] / end[1]:.2f} % {end[3]:+.2f} deg, at most {max(100 * r[2] / r[1] for r in rows[1:]):.2f} % "
          f"{max(abs(r[3]) for r in rows[1:]):.2f} deg along the traverse")
    return {"rows": rows, "nees": nees, "joint": joint, "edges": edges}


def cost(name: str, build_root: Path | None = None, k_max: int = 10) -> list[dict]:
    """The cost of planning station k of a traverse (issue 30's acceptance), as a traverse is planned: station k's
    cold day (a fresh workspace; ``--previous`` the station before, ``--traverse`` the traverse so far: posed by
    its graph, every earlier target in reach handed over), then the traverse updated with it (``mastaim
    traverse``: graph with loop closures, products).  Per station: both times and the update's share of the day
    (the acceptance: at most 10 %, i.e. planning k costs at most one cold day + 10 %); the products' seconds."""
    import shutil

    from pipeline.traverse.model import Traverse

    print(f"\n== planning cost per station, traverse {name}", flush=True)
    sc, build = stations(name, build_root)
    ids = [s.id for s in sc.stations][:k_max]
    root = OUT / name / "cost"
    if root.exists():
        shutil.rmtree(root)  # cold: every day and every update from nothing
    folder = root / "traverse"
    ws, rows, prev = [], [], None
    for k, sid in enumerate(ids, start=1):
        w = root / sid
        t0 = time.perf_counter()
        run_day(make_request(build / sid, settings_file=SETTINGS, previous=prev,
                             traverse=folder if prev is not None else None), w)
        t_day = time.perf_counter() - t0
        ws.append(w)
        t0 = time.perf_counter()
        build_traverse(ws, folder, loop_closures=True)
        t_tr = time.perf_counter() - t0
        t_prod = json.loads((folder / "products" / "products.json").read_text())["seconds"]
        tr = Traverse.load(folder)
        rows.append({"k": k, "station": sid, "day_s": t_day, "traverse_s": t_tr, "products_s": t_prod,
                     "ratio": t_tr / t_day, "edges": len(tr.edges)})
        r = rows[-1]
        print(f"  k={k:2d} {sid:>3}: day {t_day:6.1f} s, traverse update {t_tr:5.1f} s (products {t_prod:4.1f} s, "
              f"{r['edges']} edges): {100 * r['ratio']:5.1f} % of the day", flush=True)
        prev = w
    t0 = time.perf_counter()
    from pipeline.traverse.products import write_products

    write_products(Traverse.load(folder), root / "products_whole")
    t_whole = time.perf_counter() - t0
    print(f"  {'k':>3} {'station':>7} {'day s':>7} {'update s':>9} {'products s':>11} {'update/day':>11} "
          f"{'planning/day':>13}")
    for r in rows:
        print(f"  {r['k']:3d} {r['station']:>7} {r['day_s']:7.1f} {r['traverse_s']:9.1f} {r['products_s']:11.1f} "
              f"{100 * r['ratio']:10.1f}% {1 + r['ratio']:12.3f}x")
    worst = max(rows, key=lambda r: r["ratio"])
    print(f"  acceptance (planning station k <= one cold day + 10 %, k up to {len(rows)}): "
          f"{'met' if worst['ratio'] <= 0.10 else 'NOT met'} (worst: k={worst['k']}, {100 * worst['ratio']:.1f} %)")
    print(f"  the traverse products of {len(rows)} stations, from nothing: {t_whole:.1f} s "
          f"({'<=' if t_whole <= 60 else 'MORE than'} 60 s)")
    return rows


if __name__ == "__main__":
    args = sys.argv[1:]
    root = None
    if "--build-root" in args:  # the stations built elsewhere than sample_data/ (e.g. beside a run using those)
        i = args.index("--build-root")
        root, args = Path(args[i + 1]).resolve(), args[:i] + args[i + 2:]
    only_cost = "--cost" in args  # only the planning-cost table (per station k: the day, the traverse update)
    args = [a for a in args if a != "--cost"]
    names = args or sorted(p.stem.removeprefix("traverse_") for p in (REPO / "sample_data").glob("traverse_*.yaml"))
    if only_cost:
        for n in names:
            cost(n, root)
        sys.exit(0)
    res = [bench(n, root) for n in names]
    if len(res) > 1:  # the NEES over the scenarios
        for key in ("chain", "loop"):
            print(f"NEES {key} over {', '.join(names)}, all stations jointly: "
                  f"{_bounds(sum(r['joint'][key][0] for r in res), sum(r['joint'][key][1] for r in res))}")
        for k in ("odometry", "registration"):
            print(f"NEES of the {k} edges over {', '.join(names)}: "
                  f"{_bounds(sum(r['edges'][k][0] for r in res), sum(r['edges'][k][1] for r in res))}")
        for key in ("chain", "loop"):
            v = [x for r in res for x in r["nees"][key]]
            lo, hi = chi2.ppf(0.025, 6 * len(v)), chi2.ppf(0.975, 6 * len(v))
            print(f"NEES {key} over {', '.join(names)}: total {sum(v):.1f} over {len(v)} stations x 6 dof; "
                  f"chi2 95% [{lo:.1f}, {hi:.1f}] {'inside' if lo <= sum(v) <= hi else 'OUTSIDE'}")
