"""Calibration refinement from returned MSCam frames (issue 15), on the sample stations A then B.

In one run on this machine:
- the daily runs of A and B with the nominal config, and their returned frames (the simulator
  renders the downlinked windows at the true rover: the frames are inputs, like downlinked images);
- the observations (registration of the predicted DEM + DOM view against each frame), with the
  registration error against the truth (where the DEM point seen at the predicted pixel truly lands);
- 3-fold cross-validation over the commands: fit on two thirds, re-plan the held-back third with
  the calibrated config, and run it on the truth.  Per held-back command, before (nominal) and
  after (calibrated): the closed-loop miss of the true target (px from the aim pixel), the shift
  its new returned frame shows against the plan's predicted view (the registration: the pointing
  error relative to the terrain the plan sees, what a calibration can correct; the rest of the
  miss is the target's own pick error on the DEM), and whether a 1x1 block (one 256-px window)
  holds the true target and is accepted by the 3-sigma check; the misses split by target kind (soil, rock)
  beside the plan's own target height error (truth - plan, mm: on rocks the stereo DEM sits below the top);
- the fitted survey parameters (all commands) beside the simulator's true values, and beside the
  values the same fit finds on exact synthetic observations of the true rover (the target of the fit);
- a replay of both workspaces with the calibrated config (which stages re-ran, what changed).

Baseline in the same run: the nominal config (before).  ``--mini`` runs it on the mini stations, whose
few targets are joined by ``--extra N`` (default 10 there, 0 on the sample) picked on each station's
rebuilt terrain.

    .venv/bin/python benchmarks/bench_calibrate.py [--mini] [--fit GROUPS] [--extra N] [--settings FILE]
    .venv/bin/python benchmarks/bench_calibrate.py --build-time   # the sample's build cost, 21 vs 7 targets

``--settings FILE`` runs the days and the re-plans with that settings file instead of the scene's own (with
``--mini`` it replaces the mini's settings, 512-px stereo included: start from tests/data/mini_settings.yaml).
"""

from __future__ import annotations

import hashlib
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from pipeline.app.day import make_request, run_day  # noqa: E402
from pipeline.app.replay import replay  # noqa: E402
from pipeline.errors import TargetRefused  # noqa: E402
from pipeline.geometry.frames import invert_T, transform_points  # noqa: E402
from pipeline.inputs.settings import Settings  # noqa: E402
from pipeline.inputs.targets import Target  # noqa: E402
from pipeline.rover.fitting import PixelObservation, fit, param_values  # noqa: E402
from pipeline.rover.model import RoverModel  # noqa: E402
from pipeline.tools.calibrate.calibrate import DEFAULT_GROUPS, GROUPS, calibrate, parse_groups, write_config  # noqa: E402
from pipeline.tools.calibrate.observations import PlannedWorkspace, register_command, window_mask  # noqa: E402
from pipeline.tools.simulator.closed_loop import downlinked_frame, simulate_sheet  # noqa: E402
from pipeline.tools.simulator.scene import Scene  # noqa: E402
from pipeline.tools.simulator.truth import StationTruth  # noqa: E402
from stages.aim.plan import plan_command  # noqa: E402
from tests.targets_gen import dem_targets  # noqa: E402


def stations(mini: bool, tmp: Path):
    if mini:
        from tests.conftest import MINI_SETTINGS, build_mini

        return build_mini(tmp / "mini_build"), MINI_SETTINGS
    from pipeline.tools.simulator.sample import ensure_sample

    return ensure_sample(log=lambda m: None), None


def true_target(truth: StationTruth, cmd: dict) -> np.ndarray:
    """The true target (truth/targets.yaml) in the true site frame; for a target picked on the DEM with no truth
    entry, the true ground at the horizontal place its rover-frame point names."""
    if cmd["target_id"] in truth.targets:
        return np.array(truth.targets[cmd["target_id"]]["site_ned_m"], float)
    p = transform_points(truth.T_site_rover, np.array(cmd["target"]["rover_m"], float))
    return np.array([p[0], p[1], -float(truth.terrain.height_at(p[:1], p[1:2])[0])])


def true_px(truth: StationTruth, cmd: dict, new: dict) -> np.ndarray:
    """Where the true target lands in the true MSCam at ``new``'s angles (the closed loop)."""
    p_site = true_target(truth, cmd)
    cam = truth.rover.mscam
    T = truth.T_site_rover @ truth.rover.T_rover(cam.frame, new["mast"]["yaw_deg"], new["mast"]["pitch_deg"])
    return cam.project(transform_points(invert_T(T), p_site)[None])[0]


class Sim:
    """The truth of a station for the benchmark: its scene (built once) and the returned frame of any command."""

    def __init__(self, station_dir: Path):
        self.truth = StationTruth.of(station_dir)
        self.scene = Scene(self.truth.terrain)

    def frame(self, cmd: dict, seed: int) -> tuple[np.ndarray, np.ndarray]:
        cam = self.truth.rover.mscam
        b = cmd["mscam"]["block"]
        block = cam.grid.block(b["rows"], b["cols"], b["top_left_window"])
        T = self.truth.T_site_rover @ self.truth.rover.T_rover(cam.frame, cmd["mast"]["yaw_deg"], cmd["mast"]["pitch_deg"])
        return downlinked_frame(self.scene, cam, T, self.truth.lighting, block, seed), window_mask(cam.grid, block.windows)


def evaluate(model: RoverModel, cmd: dict, pw: PlannedWorkspace, sim: Sim, settings: Settings) -> dict:
    """Re-plan a command's target with ``model``: the true miss, the residual shift its returned frame shows
    against the plan's predicted view (registration: the terrain-relative pointing error), and a 1x1 window."""
    t = Target(id=cmd["target_id"], rover_m=tuple(cmd["target"]["rover_m"]), range_m=tuple(cmd["allowed_range_m"]),
               sigma_m=cmd["target"]["sigma_m"])
    c = plan_command(model, t, None, settings, (0.0, 0.0)).model_dump(mode="json")
    out = {"miss_px": float(np.hypot(*(true_px(sim.truth, cmd, c) - np.array(c["mscam"]["aim_px"])))),
           "kind": sim.truth.targets.get(cmd["target_id"], {}).get("kind", "dem"),
           # the plan's own target error, truth - plan, up (mm; NED's down reversed): the plan's point (rover
           # frame) placed with the true pose
           "dz_mm": float(1000 * (transform_points(sim.truth.T_site_rover, np.array(cmd["target"]["rover_m"], float))[2]
                                  - true_target(sim.truth, cmd)[2]))}
    img, got = sim.frame(c, seed=int(hashlib.sha256(cmd["target_id"].encode()).hexdigest()[:8], 16))
    reg, _, _ = register_command(model, pw.terrain, pw.T_site_rover_dem, c, img, got)
    out["shift_px"] = float(np.hypot(*reg.shift_px)) if reg.ok else float("nan")
    # one 256-px window: accepted by the 3-sigma check? does it hold the true target?
    grid = model.mscam.grid
    try:
        c1 = plan_command(model, t, None, settings, (0.0, 0.0), block_override=grid.block(1, 1)).model_dump(mode="json")
        b1 = c1["mscam"]["block"]
        out.update(win_accepted=True, win_inside=grid.block(b1["rows"], b1["cols"], b1["top_left_window"]).contains(
            *true_px(sim.truth, cmd, c1)), win_3sigma_px=max(c1["aiming_error"]["three_sigma_px"]))
    except TargetRefused as exc:
        # refused: would the true target still have been inside the window (|offset| < 128 px from the aim pixel)?
        d = np.abs(true_px(sim.truth, cmd, c) - np.array(c["mscam"]["aim_px"]))
        out.update(win_accepted=False, win_inside=bool(np.all(d < grid.window_px / 2)), win_3sigma_px=float("nan"),
                   win_reason=exc.check)
    return out


def truth_equivalent(base: RoverModel, truth_model: RoverModel, params, obs_like: list[PixelObservation]) -> dict:
    """The values the fitted parameters (``params``: those the real fit fitted; the ones it held stay held)
    take when fitted to exact observations of the true rover at the same command angles and points
    (anchored the same way): the fit's target, for the comparison with truth.  (Given the whole group, exact
    observations would also fit what the frames cannot see -- the MSCam's roll about its axis went to
    94.5 deg against 90.09 true -- and drag the others with it.)"""
    exact = []
    for o in obs_like:
        T = truth_model.T_rover(o.point_frame, o.point_yaw_deg, o.point_pitch_deg) if o.point_frame != "rover" else np.eye(4)
        X = T[:3, :3] @ np.array(o.point_m) + T[:3, 3]
        cam = truth_model.mscam
        Tc = truth_model.T(cam.frame, "rover", o.yaw_deg, o.pitch_deg)
        uv = cam.project((Tc[:3, :3] @ X + Tc[:3, 3])[None])[0]
        exact.append(PixelObservation(o.camera, o.yaw_deg, o.pitch_deg, o.point_m, tuple(uv), 0.05, o.id,
                                      o.point_frame, o.point_yaw_deg, o.point_pitch_deg))
    r = fit(base, list(params), exact, loss="linear")
    return {p.name: float(v) for p, v in zip(r.params, r.values)}


def _stats(a) -> str:
    a = np.asarray([x for x in a if np.isfinite(x)])
    return f"median {np.median(a):5.2f}  max {a.max():5.2f}  rms {np.sqrt(np.mean(a * a)):5.2f}" if a.size else "-"


def _signed(a) -> str:
    a = np.asarray([x for x in a if np.isfinite(x)])
    return f"median {np.median(a):+.1f}, from {a.min():+.1f} to {a.max():+.1f}" if a.size else "-"


def main(mini: bool = False, groups=DEFAULT_GROUPS, folds: int = 3, extra: int = 0, settings_path: Path | None = None) -> dict:
    with tempfile.TemporaryDirectory() as td:
        tmp = Path(td)
        build, settings_file = stations(mini, tmp)
        settings_file = settings_path or settings_file  # --settings FILE: the daily runs and the re-plans with it
        settings = Settings.load(settings_file)
        t0 = time.perf_counter()
        prev, ws = None, {}
        for k, sid in enumerate(("A", "B")):
            w = tmp / "ws" / sid
            run_day(make_request(build / sid, settings_file=settings_file, previous=prev), w)
            if extra:  # more targets, picked on the station's rebuilt terrain (measured DEM cells)
                pw = PlannedWorkspace.open(w)
                own = yaml.safe_load((build / sid / "targets.yaml").read_text())["targets"]
                more = dem_targets(pw.terrain, pw.T_site_rover_dem, pw.model, extra, seed=11 + k, prefix=f"dem{sid}")
                tf = tmp / f"targets_{sid}.yaml"
                tf.write_text(yaml.safe_dump({"targets": own + more}, sort_keys=False))
                run_day(make_request(build / sid, settings_file=settings_file, previous=prev, targets=tf), w)
            prev = ws[sid] = w
        t_days = time.perf_counter() - t0
        t0 = time.perf_counter()
        frames = {}
        for sid in ws:
            pw = PlannedWorkspace.open(ws[sid])
            simulate_sheet(pw.sheet, build / sid, None, render=False, frames_dir=tmp / "frames" / sid)
            frames[sid] = tmp / "frames" / sid
        t_frames = time.perf_counter() - t0
        t0 = time.perf_counter()
        full = calibrate([ws["A"], ws["B"]], [frames["A"], frames["B"]], groups)
        t_cal = time.perf_counter() - t0
        pws = {sid: PlannedWorkspace.open(ws[sid]) for sid in ws}
        base = full.base
        print(f"{'mini' if mini else 'sample'} stations (+{extra} targets picked on each DEM); daily runs {t_days:.0f} s, returned frames "
              f"{t_frames:.0f} s, observations + fit {t_cal:.1f} s; fitted groups: {', '.join(groups)}")
        # ------------------------------------------------------------------ observations
        sims = {sid: Sim(build / sid) for sid in ws}
        print(f"\nobservations: {len(full.used)} of {len(full.observations)} frames registered")
        print(f"{'station/target':<20}{'range m':>8}{'scale':>6}{'measured shift px':>20}{'σ px':>7}{'peak':>6}{'ECC':>6}"
              f"{'true target offset px':>24}  gate")
        for o in full.observations:
            cmd = next(c for c in pws[o.station].sheet["commands"] if c["target_id"] == o.target_id)
            tt = true_px(sims[o.station].truth, cmd, cmd) - np.array(o.predicted_px)
            r = o.registration
            ms = "{:+7.2f} {:+7.2f}".format(*r.shift_px) if o.ok else "-"
            print(f"{o.station + '/' + o.target_id:<20}{o.range_m:>8.2f}{r.scale if r else 0:>6}{ms:>20}"
                  f"{(f'{max(r.sigma_px):.2f}' if o.ok else '-'):>7}{(f'{r.peak:.2f}' if r and r.peak == r.peak else '-'):>6}"
                  f"{(f'{r.ecc:.2f}' if r and r.ecc == r.ecc else '-'):>6}{'{:+8.2f} {:+8.2f}'.format(*tt):>24}  "
                  f"{'ok' if o.ok else o.check}")
        # ------------------------------------------------------------------ cross-validation
        used = [o for o in full.used]
        ids = [o.observation.id for o in used]
        cmds = {f"{sid}/{c['target_id']}": (sid, c) for sid in ws for c in pws[sid].sheet["commands"]}
        rows = []
        for k in range(folds):
            held = [i for j, i in enumerate(ids) if j % folds == k]
            if not held:
                continue
            run = calibrate([ws["A"], ws["B"]], [frames["A"], frames["B"]], groups, exclude=held,
                            collected=full)  # the frames registered once, fitted per fold
            cfg = tmp / f"fold{k}.yaml"
            write_config(run.config, cfg)
            after = RoverModel.load(cfg)
            for i in held:
                sid, c = cmds[i]
                b = evaluate(base, c, pws[sid], sims[sid], settings)
                a = evaluate(after, c, pws[sid], sims[sid], settings)
                rows.append((i, c["range_m"], b, a))
        # commands without an observation are held back from every fold (they never entered a fit)
        for i, (sid, c) in cmds.items():
            if i not in ids:
                b = evaluate(base, c, pws[sid], sims[sid], settings)
                run_cfg = tmp / "all.yaml"
                if not run_cfg.exists():
                    write_config(full.config, run_cfg)
                a = evaluate(RoverModel.load(run_cfg), c, pws[sid], sims[sid], settings)
                rows.append((i + " (no obs)", c["range_m"], b, a))
        print(f"\nheld-back commands ({folds}-fold cross-validation: each command re-planned with a config fitted "
              "without it), before = nominal, after = calibrated")
        print(f"{'station/target':<26}{'range m':>8}{'target dz mm':>13}{'miss px before':>15}{'after':>8}"
              f"{'frame shift px before':>23}{'after':>8}{'1x1 before':>13}{'1x1 after':>13}")

        def win(d):
            return ("in" if d["win_inside"] else "OUT") + (f" {d['win_3sigma_px']:.0f}" if d["win_accepted"] else
                                                           f" [{d.get('win_reason')}]")
        for i, rng, b, a in rows:
            print(f"{i:<26}{rng:>8.2f}{b['dz_mm']:>+13.1f}{b['miss_px']:>15.2f}{a['miss_px']:>8.2f}{b['shift_px']:>23.2f}"
                  f"{a['shift_px']:>8.2f}{win(b):>13}{win(a):>13}")
        mb, ma = [r[2]["miss_px"] for r in rows], [r[3]["miss_px"] for r in rows]
        pb, pa = [r[2]["shift_px"] for r in rows], [r[3]["shift_px"] for r in rows]
        print(f"closed-loop miss of the true target  before: {_stats(mb)}")
        print(f"                                     after : {_stats(ma)}   (goal: median <= 3, max <= 8 px)")
        for kind in sorted({r[2]["kind"] for r in rows}):
            k = [r for r in rows if r[2]["kind"] == kind]
            print(f"  {kind + ' targets (' + str(len(k)) + ')':<35}before: {_stats([r[2]['miss_px'] for r in k])}\n"
                  f"  {'':<35}after : {_stats([r[3]['miss_px'] for r in k])}   (the plan's target height error, "
                  f"truth - plan: {_signed([r[2]['dz_mm'] for r in k])} mm)")
        print(f"frame shift against the prediction   before: {_stats(pb)}")
        print(f"  (registration, terrain-relative)   after : {_stats(pa)}   ratio after/before (median) "
              f"{np.nanmedian(pa) / np.nanmedian(pb):.2f}")
        n = len(rows)
        for tag, j in (("before", 2), ("after", 3)):
            ins = sum(r[j]["win_inside"] for r in rows)
            acc = sum(r[j]["win_accepted"] for r in rows)
            print(f"1x1 window {tag:<6}: true target inside {ins}/{n} = {100 * ins / n:.0f} % (goal 100 %); accepted by "
                  f"the 3-sigma check {acc}/{n}")
        # ------------------------------------------------------------------ parameters beside truth
        eq = truth_equivalent(base, sims["A"].truth.rover, full.fit.params, [o.observation for o in used])
        print(f"\nfitted survey parameters (all {len(used)} observations) beside the simulator's truth "
              "(truth/rover_true.yaml) and the truth-equivalent (the same fit on exact observations of the true rover)")
        print(f"{'parameter':<44}{'nominal':>9}{'fitted':>9}{'σ':>8}{'truth':>9}{'truth-eq':>9}{'(fit-eq)/σ':>11}")
        tm = sims["A"].truth.rover
        for p, v, s, x0 in zip(full.fit.params, full.fit.values, full.fit.sigma, full.fit.prior):
            tv = param_values(tm.config, [p])[0]
            e = eq.get(p.name, float("nan"))
            print(f"{p.name:<44}{x0:>9.4f}{v:>9.4f}{s:>8.4f}{tv:>9.4f}{e:>9.4f}{(v - e) / s:>11.2f}")
        for p in full.fit.held:
            tv = param_values(tm.config, [p])[0]
            x0 = param_values(base.config, [p])[0]
            print(f"{p.name:<44}{x0:>9.4f}{'held':>9}{'':>8}{tv:>9.4f}   (unobservable from these frames)")
        if tuple(groups) != GROUPS:
            every = calibrate([ws["A"], ws["B"]], [frames["A"], frames["B"]], GROUPS, collected=full)
            print(f"\nobservability of every survey group ({len(every.fit.params) + len(every.fit.held)} parameters, "
                  f"singular values " + ", ".join(f"{x:.3g}" for x in every.fit.singular_values) + " in prior-σ units):")
            for p, v, sg, x0 in zip(every.fit.params, every.fit.values, every.fit.sigma, every.fit.prior):
                print(f"  {p.name:<44} fitted {v - x0:+.4f} ± {sg:.4f} deg (prior σ {p.prior_sigma})")
            for p in every.fit.held:
                print(f"  {p.name:<44} held: unobservable")
        # ------------------------------------------------------------------ replay
        cfg = tmp / "calibrated.yaml"
        if not cfg.exists():
            write_config(full.config, cfg)
        t0 = time.perf_counter()
        rep = replay([ws["A"], ws["B"]], tmp / "replay", rover=str(cfg), jobs=1)
        t_rep = time.perf_counter() - t0
        print(f"\nreplay of A and B with the calibrated config: {t_rep:.1f} s; re-ran "
              + "; ".join(f"{r['station']}: {', '.join(r['reran'])}" for r in rep))
        for r in rep:
            for row in r["rows"]:
                if row["status"] == "commanded":
                    print(f"  {r['station']}/{row['target_id']:<14} Δyaw {row['d_yaw_deg']:+.4f}  Δpitch {row['d_pitch_deg']:+.4f} deg"
                          f"  windows {'CHANGED' if row['windows_changed'] else 'same'}")
                else:
                    print(f"  {r['station']}/{row['target_id']:<14} {row['status']}")
    return {"miss_before": mb, "miss_after": ma, "shift_before": pb, "shift_after": pa}


def build_time(reps: int = 2) -> dict:
    """The sample build's cost with all its targets against the seven it had before this issue: terrain layout +
    scene, and one navcam image (a build renders 22; the targets add rocks and patches, not images)."""
    from pipeline.tools.simulator.render import Lighting, render_image
    from pipeline.tools.simulator.sample import SCENARIO
    from pipeline.tools.simulator.scenario import Builder, Scenario

    full = Scenario.load(SCENARIO)
    variants = {"7 targets": full.model_copy(update={"targets": full.targets[:7]}), f"{len(full.targets)} targets": full}
    out = {}
    for _ in range(reps):
        for name, sc in variants.items():
            t0 = time.perf_counter()
            b = Builder(sc, log=lambda m: None)
            terrain, st, _ = b.layout()
            scene = Scene(terrain)
            t1 = time.perf_counter()
            cam = b.true_model.camera("navcam_left")
            render_image(scene, cam, st["A"]["T"] @ b.true_model.T_rover(cam.frame, 0.0, -28.0), Lighting.from_az_el(115, 42), 1)
            t2 = time.perf_counter()
            lay, img = out.get(name, (np.inf, np.inf))
            out[name] = (min(lay, t1 - t0), min(img, t2 - t1))
    (l0, i0), (l1, i1) = out.values()
    e0, e1 = l0 + 22 * i0, l1 + 22 * i1
    for name, (lay, img) in out.items():
        print(f"sample build, {name}: layout + scene {lay:.1f} s, one navcam image {img:.1f} s -> "
              f"estimate {lay + 22 * img:.0f} s")
    print(f"build time ratio {e1 / e0:.3f} (goal <= 1.10)")
    return {"ratio": e1 / e0}


if __name__ == "__main__":
    if "--build-time" in sys.argv:
        build_time()
        raise SystemExit(0)
    g = DEFAULT_GROUPS
    if "--fit" in sys.argv:
        g = parse_groups(sys.argv[sys.argv.index("--fit") + 1])
    n_extra = int(sys.argv[sys.argv.index("--extra") + 1]) if "--extra" in sys.argv else (10 if "--mini" in sys.argv else 0)
    sf = Path(sys.argv[sys.argv.index("--settings") + 1]) if "--settings" in sys.argv else None
    main(mini="--mini" in sys.argv, groups=g, extra=n_extra, settings_path=sf)
