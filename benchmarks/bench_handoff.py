"""Cross-station hand-off on seeded scenarios of two terrain kinds, the second station imaged as advised.

Each case: a terrain (flat and rocky, or sloped, smooth and of high relief),
station A with its panorama and an out-of-range target, a drive of 5-12 m with
an odometry error of 3-12 % and 1-3 deg.  A's daily run refuses the target
(science range) with next-station advice; the advice's navcam pairs are
prescribed for B at the pose B reports on arrival (odometry), the simulator
takes them, and B's daily run computes the displacement and hands the target
over.  Printed per case: traverse, odometry error, pairs used, inliers, the
displacement error (% of the traverse, heading) against its predicted 1-sigma,
the gates, and the closed loop on the truth (is the handed-over target inside
its ROI block?).  Then the NEES of the 6-DoF pose error over the set against its
95 % chi-square bounds, and the telemetry error as the baseline.  A last case
shares no ground between the stations (B takes no look-back pairs): it must be
refused with the reason, and the attempt written.

Builds are cached under sample_data/build_handoff/ (keyed by the case and the
simulator's sources); the terrain stages are reused while fresh.

    nice -n 10 .venv/bin/python benchmarks/bench_handoff.py [case ...] [--build-only] [--stale-builds] [--compare
        [--product-only]]

``--compare``: B's displacement alone, estimated again on the cached cases with the product's settings and
with the baseline (8 000 keypoints, unweighted observations), in one run (``--product-only``: the product's
settings alone); each case's features as the code has them (read from the stations' ``features`` products
where their parameters match, else extracted), printed.

``--stale-builds`` reuses cached stations whose build key no longer matches (the
simulator's sources changed since): to try a pipeline change without re-rendering;
its figures are not acceptance figures (each reuse is printed).
"""

from __future__ import annotations

import hashlib
import json
import shutil
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation
from scipy.stats import chi2

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from pipeline.app.day import make_request, run_day, run_stages  # noqa: E402
from pipeline.geometry.frames import T_site_rover_from_pose, hpr_deg_from_T_site_rover  # noqa: E402
from pipeline.inputs.station import Station  # noqa: E402
from pipeline.products.artifacts import displacement_exists, load_displacement, load_picks  # noqa: E402
from pipeline.products.results import DisplacementResult  # noqa: E402
from pipeline.products.terrain import TerrainProducts  # noqa: E402
from pipeline.rover.model import RoverModel  # noqa: E402
from pipeline.tools.simulator.closed_loop import simulate_sheet  # noqa: E402
from pipeline.tools.simulator.scenario import Builder, PairDef, Scenario  # noqa: E402
from pipeline.tools.simulator.truth import StationTruth  # noqa: E402
from stages.aim.advice import prescribe_pairs  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
CACHE = REPO / "sample_data" / "build_handoff"

TERRAINS = {
    # flat, rocky, crisp texture
    "rocky_flat": {"slope_deg": 1.5, "relief_m": 0.08, "relief_falloff": 2.8, "n_craters": 10,
                   "rock_density_per_m2": 1.0, "detail_contrast": 0.28},
    # sloped, smooth, high relief, soft texture
    "sloped_smooth": {"slope_deg": 7.0, "slope_azimuth_deg": 200.0, "relief_m": 0.3, "relief_falloff": 2.4,
                      "n_craters": 6, "rock_density_per_m2": 0.15, "detail_contrast": 0.2},
}


@dataclass
class Case:
    name: str
    terrain: str
    terrain_seed: int
    seed: int
    target_range_m: float  # the out-of-range target, from A's mast
    target_bearing_deg: float
    stop_m: float  # B stops this far short of it
    odo_frac: float
    odo_deg: float
    heading_deg: float = 30.0
    b_pairs: str = "advice"  # "advice" | "forward" (no look-back: the stations share no ground)
    sun: tuple[float, float] = (120.0, 40.0)

    def scenario(self) -> Scenario:
        tgt = {"id": "far_target", "station": "A", "kind": "soil", "range_m": self.target_range_m,
               "bearing_deg": self.target_bearing_deg, "size_m": 0.3, "allowed_range_m": [1.5, 6.0],
               "note": "out of range from A"}
        near = {"id": "near_rock", "station": "A", "kind": "rock", "range_m": 3.5, "bearing_deg": -35.0, "size_m": 0.3,
                "allowed_range_m": [1.5, 6.0], "note": "in range from A"}
        az, el = self.sun
        return Scenario.model_validate({
            "seed": self.seed, "site_frame": f"site_{self.name}",
            "terrain": {"seed": self.terrain_seed, **TERRAINS[self.terrain]},
            "station_a_ned_m": [-7.0, -5.0], "station_a_heading_deg": self.heading_deg,
            "drive_to_target": "far_target", "drive_stop_m": self.stop_m,
            "odometry_position_error_frac": self.odo_frac, "odometry_heading_error_deg": self.odo_deg,
            "stations": [{"id": "A", "sol": 100, "sun_azimuth_deg": az, "sun_elevation_deg": el},
                         {"id": "B", "sol": 101, "sun_azimuth_deg": az + 6.0, "sun_elevation_deg": el + 3.0}],
            "targets": [near, tgt]})


CASES = [
    Case("flat_5m", "rocky_flat", 11, 4101, 9.5, 4.0, 3.6, 0.03, 1.6),
    Case("flat_8m", "rocky_flat", 12, 4102, 12.0, -6.0, 3.2, 0.08, 2.0, heading_deg=-60.0, sun=(200.0, 35.0)),
    Case("flat_11m", "rocky_flat", 13, 4103, 13.5, 3.0, 2.0, 0.12, 3.0, heading_deg=150.0),
    # the slope rises toward 200 deg: A drives uphill (a near target: far uphill ground is above the pitched-down
    # panorama) or across the slope (looking downhill, the far ground hides behind crests)
    Case("slope_6m", "sloped_smooth", 21, 4201, 10.5, -5.0, 3.8, 0.06, 1.2, heading_deg=200.0, sun=(140.0, 38.0)),
    Case("slope_9m", "sloped_smooth", 22, 4202, 12.5, 6.0, 3.0, 0.10, 2.5, heading_deg=290.0),
    Case("slope_11m", "sloped_smooth", 23, 4203, 13.5, -3.0, 2.2, 0.05, 1.5, heading_deg=110.0, sun=(230.0, 42.0)),
]
NO_SHARED = Case("flat_noshare", "rocky_flat", 14, 4104, 13.0, 0.0, 2.5, 0.06, 1.5, heading_deg=10.0, b_pairs="forward")
FORWARD_ONLY = [PairDef(yaw_deg=0.0, pitch_deg=-28.0), PairDef(yaw_deg=35.0, pitch_deg=-28.0),
                PairDef(yaw_deg=-35.0, pitch_deg=-28.0)]

def _digest(*parts) -> str:
    """A build's key: the case, the simulator's code (the builder's code closure, as the sample's fingerprint)
    and the rover config."""
    from pipeline.run.codehash import code_key, module_closure

    h = hashlib.sha256()
    for p in parts:
        h.update(p if isinstance(p, bytes) else json.dumps(p, sort_keys=True, default=str).encode())
    h.update(code_key(module_closure("pipeline.tools.simulator.scenario")).encode())
    h.update((REPO / "configs" / "rovers" / "zhurong-nominal.yaml").read_bytes())
    return h.hexdigest()[:16]


STALE_OK = False  # --stale-builds: reuse a cached build whose key differs (diagnosis only, never acceptance figures)


def _build(sc: Scenario, out: Path, only: str, key: str) -> dict:
    """Build one station of a scenario into ``out`` unless a build with the same key is there."""
    stamp = out / f".built-{only}.json"
    if stamp.exists() and json.loads(stamp.read_text()).get("key") == key:
        return json.loads(stamp.read_text())["stats"]
    if STALE_OK and stamp.exists():
        print(f"  STALE build reused: {out.name}/{only} (built with key {json.loads(stamp.read_text()).get('key')}, "
              f"the current simulator and case give {key}): not an acceptance figure", file=sys.stderr)
        return json.loads(stamp.read_text())["stats"]
    if (out / only).exists():
        shutil.rmtree(out / only)
    stats = Builder(sc, log=lambda m: None).build(out, only={only})
    stats = {"seconds": stats["seconds"], "telemetry": stats["telemetry"]}
    stamp.write_text(json.dumps({"key": key, "stats": stats}))
    return stats


@dataclass
class CaseRun:
    case: Case
    root: Path
    pairs_b: list
    result: DisplacementResult | None
    sheet_b: dict | None
    refused_b: list
    seconds: dict = field(default_factory=dict)
    refused_a: str | None = None  # A's pick refused the far target (no advice, no B run): why


def run_case(case: Case, cache: Path = CACHE, log=print, build_only: bool = False) -> CaseRun | None:
    """Build (cached) and run A then B with hand-off; the displacement is recomputed when its code changed.

    ``build_only``: stop after B's terrain (no displacement, no hand-off)."""
    root = cache / case.name
    root.mkdir(parents=True, exist_ok=True)
    sc = case.scenario()
    secs = {}
    t0 = time.perf_counter()
    key_a = _digest(sc.model_dump(mode="json"))
    stats = _build(sc, root, "A", key_a)
    secs["build_A"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    run_day(make_request(root / "A"), root / "wsA")
    secs["run_A"] = time.perf_counter() - t0
    model = RoverModel.load("zhurong-nominal")
    st_a = Station.open(root / "A")
    if case.b_pairs == "advice":
        # the advice for the pose B reports on arrival: A's DEM, A's pairs, the target as A picked it
        tel = stats["telemetry"]["B"]
        T_b = T_site_rover_from_pose(tel["position_ned_m"], tel["heading_deg"], tel["pitch_deg"], tel["roll_deg"])
        picked = load_picks(root / "wsA").get("far_target")
        if picked is None:
            why = [r.reason for r in load_picks(root / "wsA").refused if r.target_id == "far_target"]
            return CaseRun(case, root, [], None, None, [], secs, refused_a=why[0] if why else "not picked")
        tgt = picked.p_site
        adv = prescribe_pairs(model, TerrainProducts.load(root / "wsA"), st_a.T_site_rover(),
                              [(p.yaw_deg, p.pitch_deg) for p in st_a.navcam.pairs], T_b, tgt)
        pairs = [PairDef(yaw_deg=a.yaw_deg, pitch_deg=a.pitch_deg) for a in adv]
        purposes = [a.purpose for a in adv]
    else:
        pairs, purposes = FORWARD_ONLY, ["panorama"] * len(FORWARD_ONLY)
    stations = [s.model_copy(update={"pairs": pairs}) if s.id == "B" else s for s in sc.stations]
    sc_b = sc.model_copy(update={"stations": stations})
    t0 = time.perf_counter()
    _build(sc_b, root, "B", _digest(key_a, [p.model_dump() for p in pairs]))
    secs["build_B"] = time.perf_counter() - t0
    if build_only:
        run_stages(make_request(root / "B", until="dem"), root / "wsB")
        return None
    t0 = time.perf_counter()
    rb = run_day(make_request(root / "B", previous=root / "wsA"), root / "wsB")
    secs["run_B"] = time.perf_counter() - t0
    res = load_displacement(root / "wsB") if displacement_exists(root / "wsB") else None
    return CaseRun(case, root, list(zip([(p.yaw_deg, p.pitch_deg) for p in pairs], purposes)), res, rb.sheet,
                   rb.refused, secs)


@dataclass
class Errors:
    traverse_m: float
    odo_pos_m: float
    odo_heading_deg: float
    pos_m: float
    heading_deg: float
    e6: np.ndarray  # [rotation (rad), translation (m)] of the estimate against the truth
    nees: float  # 6-DoF
    nees4: float  # position and heading


def errors(run: CaseRun) -> Errors:
    ta, tb = StationTruth.of(run.root / "A"), StationTruth.of(run.root / "B")
    Tt = tb.T_site_rover
    trav = float(np.linalg.norm(Tt[:2, 3] - ta.T_site_rover[:2, 3]))
    _, ht = hpr_deg_from_T_site_rover(Tt)
    pose = Station.open(run.root / "B").info.rover_pose
    odo_p = float(np.linalg.norm(np.array(pose.position_ned_m) - Tt[:3, 3]))
    odo_h = float((pose.heading_deg - ht[0] + 180) % 360 - 180)
    r = run.result
    if r is None or r.estimate is None:
        return Errors(trav, odo_p, odo_h, np.nan, np.nan, np.full(6, np.nan), np.nan, np.nan)
    T = r.T_site_rover
    e6 = np.r_[Rotation.from_matrix(T[:3, :3] @ Tt[:3, :3].T).as_rotvec(), T[:3, 3] - Tt[:3, 3]]
    k = [2, 3, 4, 5]  # rotation about D (heading), N, E, D
    e4, C4 = e6[k], r.cov[np.ix_(k, k)]
    return Errors(trav, odo_p, odo_h, float(np.linalg.norm(e6[3:])), float((r.estimate.heading_deg - ht[0] + 180) % 360 - 180),
                  e6, float(e6 @ np.linalg.solve(r.cov, e6)), float(e4 @ np.linalg.solve(C4, e4)))


def closed_loop(run: CaseRun) -> list:
    if run.sheet_b is None:
        return []
    return [x for x in simulate_sheet(run.sheet_b, run.root / "B", None, render=False) if x.target_id == "far_target"]


def main(names: list[str] | None = None) -> dict:
    cases = [c for c in CASES + [NO_SHARED] if not names or c.name in names]
    rows, nees = [], []
    hdr = (f"{'case':<13}{'terrain':<14}{'trav m':>7}{'odo %':>7}{'odo deg':>8}{'pairs':>6}{'inl':>6}{'err %':>7}"
           f"{'sig %':>7}{'err deg':>9}{'sig deg':>8}{'x odo':>7}{'NEES':>7}{'loop':>8}  gates")
    lines, refused_a = [], []
    for c in cases:
        t0 = time.perf_counter()
        run = run_case(c)
        if run.refused_a is not None:
            print((hdr + "\n" if not lines else "") + f"{c.name:<13}{c.terrain:<14}A's pick refused the far target: "
                  f"{run.refused_a}", flush=True)
            lines.append("")
            refused_a.append(c.name)
            continue
        e = errors(run)
        r = run.result
        loop = closed_loop(run)
        used = [p for p in (r.pairs if r else []) if p.inliers > 0]
        failed = ",".join(r.failed_gates) if r and r.failed_gates else "all passed"
        sig_p = float(np.linalg.norm(r.sigma_position_m)) if r and r.estimate else np.nan
        sig_h = r.sigma_heading_deg if r and r.estimate else np.nan
        inside = "inside" if loop and all(x.inside_block for x in loop) else ("OUTSIDE" if loop else "-")
        lines.append(f"{c.name:<13}{c.terrain:<14}{e.traverse_m:>7.2f}{100 * e.odo_pos_m / e.traverse_m:>7.1f}"
                     f"{e.odo_heading_deg:>+8.2f}{len(used):>6}{(r.inliers if r else 0):>6}"
                     f"{100 * e.pos_m / e.traverse_m:>7.3f}{100 * sig_p / e.traverse_m:>7.3f}{e.heading_deg:>+9.4f}"
                     f"{sig_h:>8.4f}{e.odo_pos_m / e.pos_m:>7.0f}{e.nees:>7.2f}{inside:>8}  {failed}")
        print(lines[-1] if len(lines) > 1 else hdr + "\n" + lines[-1], flush=True)
        if c.b_pairs == "advice":
            nees.append((e.nees, e.nees4))
        rows.append({"case": c.name, "errors": e, "run": run, "loop": loop, "seconds": time.perf_counter() - t0})
    for k, (name, n_dof) in enumerate((("6-DoF pose", 6), ("position and heading", 4))):
        ok = [x[k] for x in nees if np.isfinite(x[k])]
        if ok:
            dof = n_dof * len(ok)
            lo, hi = chi2.ppf([0.025, 0.975], dof)
            print(f"NEES of the {name} over {len(ok)} cases: sum {sum(ok):.1f} for {dof} dof; 95 % bounds [{lo:.1f}, {hi:.1f}] "
                  f"({'inside' if lo <= sum(ok) <= hi else 'OUTSIDE'}); mean {np.mean(ok):.2f} per case ({n_dof} expected)")
    errs = [(x["errors"].pos_m / x["errors"].traverse_m, abs(x["errors"].heading_deg), x["errors"].odo_pos_m / x["errors"].traverse_m)
            for x in rows if x["run"].case.b_pairs == "advice" and np.isfinite(x["errors"].pos_m)]
    if errs:
        e = np.array(errs)
        print(f"displacement error: position max {100 * e[:, 0].max():.3f} % of the traverse (target <= 0.2 %), heading max "
              f"{e[:, 1].max():.4f} deg (target <= 0.05 deg); baseline, the odometry: {100 * e[:, 2].min():.1f}-"
              f"{100 * e[:, 2].max():.1f} %, {np.median(e[:, 2] / e[:, 0]):.0f}x the displacement error (median)")
    loops = [x["loop"] for x in rows if x["run"].case.b_pairs == "advice"]
    n_in = sum(1 for lp in loops if lp and all(t.inside_block and t.visible for t in lp))
    print(f"closed loop on the truth: the handed-over target inside its ROI block and visible in {n_in} of {len(loops)} "
          f"cases (misses {', '.join(f'{t.miss_px:.0f}' for lp in loops for t in lp)} px from the aim point)")
    if refused_a:
        print(f"no hand-off (A's pick refused the far target, so no advice and no B run): {', '.join(refused_a)}")
    for x in rows:
        r = x["run"].result
        if x["run"].case.b_pairs != "advice":
            print(f"{x['case']}: {'refused' if r and not r.passed else 'NOT refused'}: {r.reason if r else 'no attempt written'}")
            print(f"  attempt written: {(x['run'].root / 'wsB' / 'stages' / 'displacement' / 'displacement.json').exists()}")
    return {"rows": rows, "nees": nees}


#: the displacement as it was before 2026-12-22, the baseline of ``--compare``
BASELINE = {"max_features": 8000, "scale_weighted": False}


def compare(names: list[str] | None = None, settings=({}, BASELINE)) -> list[dict]:
    """B's displacement estimated again on every cached case (its wsA and wsB as the last run left them) with
    each of ``settings`` (overrides of DisplacementSettings; the product's first, the baseline last) in one run:
    position error (% of the traverse), heading error, inliers and seconds per case."""
    from pipeline.inputs.settings import DisplacementSettings
    from pipeline.run.workspace import Workspace
    from stages.displacement.estimate import estimate
    from stages.displacement.features3d import StationFeatures

    cases = [c for c in CASES if (not names or c.name in names) and (CACHE / c.name / "wsB" / "stages" / "dem").exists()]
    model = RoverModel.load("zhurong-nominal")
    out = []
    for over in settings:
        s = DisplacementSettings(**over)
        print(f"settings {over or 'of the product'}:")
        pos, head = [], []
        for c in cases:
            root = CACHE / c.name
            A, B = (StationFeatures(Station.open(root / sid), Workspace(root / f"ws{sid}"), model, s.max_features,
                                    s.feature_downscale, s.sigma_disp_px) for sid in ("A", "B"))
            t0 = time.perf_counter()
            r = estimate(A, B, s, workers=2)
            dt = time.perf_counter() - t0
            e = errors(CaseRun(c, root, [], r, None, []))
            pos.append(100 * e.pos_m / e.traverse_m)
            head.append(abs(e.heading_deg))
            print(f"  {c.name:<12} inliers {r.inliers:>4}  position {pos[-1]:6.3f} %  heading {e.heading_deg:+8.4f} deg  "
                  f"{dt:5.1f} s  {'passed' if r.passed else 'refused: ' + ','.join(r.failed_gates)}  features "
                  f"{getattr(A, 'source', 'extracted')}/{getattr(B, 'source', 'extracted')}", flush=True)
            out.append({"settings": over, "case": c.name, "pos_pct": pos[-1], "heading_deg": e.heading_deg, "s": dt})
        if pos:
            print(f"  max position {max(pos):.3f} % (goal <= 0.2 %), max |heading| {max(head):.4f} deg (goal <= 0.05 deg)")
    return out


if __name__ == "__main__":
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    STALE_OK = "--stale-builds" in sys.argv
    if "--compare" in sys.argv:
        compare(args or None, ({},) if "--product-only" in sys.argv else ({}, BASELINE))
    elif "--build-only" in sys.argv:
        for c in CASES + [NO_SHARED]:
            if not args or c.name in args:
                t = time.perf_counter()
                run_case(c, build_only=True)
                print(f"{c.name} built in {time.perf_counter() - t:.0f} s", flush=True)
    else:
        main(args or None)
