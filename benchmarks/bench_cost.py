"""Cost growth of the day: time and peak memory against navcam pairs, image size and targets (issue 31, item 3).

One base station is simulated (pipeline/tools/simulator) and varied along one axis at a time:

- navcam pairs 4, 8, 16 (a ring of 8 yaws at -28 deg pitch, then the same yaws at -50 deg; 4 = the forward fan);
- image size 1024^2 and 2048^2 (the navcams of ``zhurong-nominal`` scaled, same field of view; the disparity
  range and occlusion band scaled with the width, so each size matches the same ground);
- targets 10, 100, 1000 on the one station (picked on the base station's own DEM, tests/targets_gen.dem_targets;
  nested sets: the first 10 of the 100 are the 10).

Each day is a cold ``mastaim run ARCHIVE --out WS`` in a child process; its peak resident size comes from
``os.wait4`` of that child (the kernel's max RSS of the child and of any process it waited for: per day, not a
running maximum over the benchmark) and, sampled every 0.1 s, the summed RSS of the child and its live
descendants (the report's drawing processes, the render pool).  Stage seconds come from the day's
``run_log.json``.  Every ratio is against the smallest case of its axis, measured in the same run (the machine
may be shared: compare ratios, not seconds across runs).  The aim stage per target is printed amortised (aim
seconds / targets) and marginal (the extra seconds per extra target between the smallest and largest target
case); goal <= 5 ms.  The report stage is printed against the targets too (its maps label what fits; it
draws the MSCam previews of the first 20 commands).  The sample's own day (A, then B with the hand-off) is run
the same way for its peak RSS (goal <= 3 GiB).

    .venv/bin/python benchmarks/bench_cost.py [--quick] [--no-sample] [--live-memory] [--rebuild] [--axes AXIS ...] [--keep DIR]

``--live-memory``: the days with ``MASTAIM_KEEP_FREED_MEMORY=0`` (pipeline/run/memory.py): glibc gives freed
blocks back, so the peak RSS is that of the live arrays (by default the CLI keeps up to 2 GiB of freed memory for
reuse, and the peak RSS shows that ceiling more than the day's needs).

``--quick``: the mini scenario's terrain at 256/512 px, 2/4 pairs, 3/30 targets (a smoke test, about a minute).
Builds are cached under ``sample_data/build_cost_*`` (keyed by the scenario and the rover; ``--rebuild`` simulates
them anew): the first run also renders them (a few minutes), a rerun times the days only.
"""

from __future__ import annotations

import argparse
import copy
import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

MASTAIM = [str(REPO / ".venv" / "bin" / "mastaim")] if (REPO / ".venv" / "bin" / "mastaim").exists() else \
    [sys.executable, "-m", "pipeline.app.cli"]
GIB = 1024 ** 3

#: the ring of pair angles (yaw, pitch): the first 4 are the forward fan, 8 a ring at -28 deg, 16 two rings
RING_YAWS = [22.5, -22.5, 67.5, -67.5, 112.5, -112.5, 157.5, -157.5]
PAIR_ANGLES = [(y, -28.0) for y in RING_YAWS] + [(y, -50.0) for y in RING_YAWS]


@dataclass(frozen=True)
class Plan:
    """The cases of one benchmark run: the base case and the values of each axis."""

    name: str
    base_rover: Path
    terrain: dict
    station_a_ned_m: list
    heading_deg: float
    pairs: tuple[int, ...]
    sizes: tuple[int, ...]
    targets: tuple[int, ...]
    grid: dict = field(default_factory=dict)
    target_range_m: tuple[float, float] = (2.5, 6.0)

    @property
    def base(self) -> dict:
        return {"pairs": self.pairs[0], "size": self.sizes[0], "targets": self.targets[0]}

    def cases(self, axes=("pairs", "size", "targets")) -> list[dict]:
        """The base case, then each of ``axes`` varied alone (every case once)."""
        out = [self.base]
        for axis, values in (("pairs", self.pairs), ("size", self.sizes), ("targets", self.targets)):
            if axis not in axes:
                continue
            for v in values[1:]:
                out.append({**self.base, axis: v})
        return out


def _sample_terrain() -> dict:
    return yaml.safe_load((REPO / "sample_data" / "scenario.yaml").read_text())["terrain"]


FULL = Plan("full", REPO / "configs" / "rovers" / "zhurong-nominal.yaml", _sample_terrain(), [-8.0, -4.0], 30.0,
            pairs=(4, 8, 16), sizes=(1024, 2048), targets=(10, 100, 1000))
QUICK = Plan("quick", REPO / "tests" / "data" / "mini_rover.yaml",
             yaml.safe_load((REPO / "tests" / "data" / "mini_scenario.yaml").read_text())["terrain"], [-3.0, -3.0],
             45.0, pairs=(2, 4), sizes=(256, 512), targets=(3, 30), grid={"half_extent_m": 8.0, "max_range_m": 9.0},
             target_range_m=(2.0, 4.0))


# ------------------------------------------------------------------------------------------------ the scenes
def scaled_rover(base: dict, size: int) -> dict:
    """The rover config with both navcams at ``size`` x ``size`` px, the same field of view (f and c scaled)."""
    cfg = copy.deepcopy(base)
    for name in ("navcam_left", "navcam_right"):
        cam = cfg["cameras"][name]
        k = size / cam["width_px"]
        cam.update(width_px=size, height_px=size, fx_px=round(cam["fx_px"] * k, 4), fy_px=round(cam["fy_px"] * k, 4),
                   cx_px=(cam["cx_px"] + 0.5) * k - 0.5, cy_px=(cam["cy_px"] + 0.5) * k - 0.5)
    return cfg


def day_settings(plan: Plan, size: int) -> dict:
    """Settings of a day at ``size`` px: the default disparity range (up to ~2 m at 2048 px) and occlusion band
    scaled with the width."""
    k = size / 2048
    stereo = {"num_disparities_px": max(16, 16 * round(320 * k / 16)), "edge_window_px": max(1, round(3 * k))}
    out = {"terrain": {"stereo": stereo}}
    if plan.grid:
        out["terrain"]["grid"] = dict(plan.grid)
    return out


def scenario(plan: Plan, rover_path: Path, n_pairs: int) -> dict:
    """One station A with ``n_pairs`` pairs (the first of PAIR_ANGLES); the one simulated target only fixes
    where a second station would go (the targets of a case are written per case)."""
    return {"seed": 31, "rover_config": str(rover_path), "site_frame": "site_cost", "terrain": plan.terrain,
            "station_a_ned_m": plan.station_a_ned_m, "station_a_heading_deg": plan.heading_deg,
            "drive_to_target": "soil_far", "drive_stop_m": 3.0,
            "stations": [{"id": "A", "sol": 1, "sun_azimuth_deg": 115.0, "sun_elevation_deg": 42.0,
                          "pairs": [{"yaw_deg": y, "pitch_deg": p} for y, p in PAIR_ANGLES[:n_pairs]]}],
            "targets": [{"id": "soil_far", "station": "A", "kind": "soil", "range_m": 4.0, "bearing_deg": 5.0,
                         "size_m": 0.3, "allowed_range_m": [1.5, 6.0]}]}


def build_scene(plan: Plan, size: int, n_pairs: int, log=print, rebuild: bool = False) -> Path:
    """``sample_data/build_cost_<plan>_<size>/A``: the station with ``n_pairs`` pairs at ``size`` px and its
    rover config (``rover.yaml`` in the archive), cached by the scenario and the rover (not by the simulator's
    code: the scenes are this benchmark's inputs, and a rerun should time days, not renders; ``rebuild``:
    build anew)."""
    from pipeline.tools.simulator.scenario import Builder, Scenario

    dest = REPO / "sample_data" / f"build_cost_{plan.name}_{size}"
    rover = scaled_rover(yaml.safe_load(plan.base_rover.read_text()), size)
    rover_text = yaml.safe_dump(rover, sort_keys=False)
    probe = scenario(plan, Path("rover.yaml"), n_pairs)
    key = hashlib.sha256(json.dumps(probe, sort_keys=True).encode() + rover_text.encode()).hexdigest()
    m = dest / "manifest.json"
    if not rebuild and m.exists() and json.loads(m.read_text()).get("key") == key:
        return dest / "A"
    t0 = time.perf_counter()
    tmp = Path(tempfile.mkdtemp(prefix=f".build_cost_{plan.name}_{size}-", dir=dest.parent))
    (tmp / "rover.yaml").write_text(rover_text)
    Builder(Scenario.model_validate(scenario(plan, tmp / "rover.yaml", n_pairs)), log=lambda m: None).build(tmp)
    shutil.copy(tmp / "rover.yaml", tmp / "A" / "rover.yaml")
    st = yaml.safe_load((tmp / "A" / "station.yaml").read_text())
    st["rover_config"] = "rover.yaml"
    (tmp / "A" / "station.yaml").write_text(yaml.safe_dump(st, sort_keys=False))
    (tmp / "manifest.json").write_text(json.dumps({"key": key}))
    if dest.exists():
        shutil.rmtree(dest)
    os.replace(tmp, dest)
    log(f"built {dest.name}: {n_pairs} pairs at {size} px ({time.perf_counter() - t0:.1f} s)")
    return dest / "A"


def case_archive(scene: Path, n_pairs: int, targets: list[dict], dest: Path) -> Path:
    """A station archive of the scene's first ``n_pairs`` pairs (images hard-linked) and these targets (the case's
    folder, ``dest.parent``, made anew)."""
    if dest.parent.exists():
        shutil.rmtree(dest.parent)
    dest.mkdir(parents=True)
    (dest / "navcam").mkdir()
    nav = yaml.safe_load((scene / "navcam.yaml").read_text())
    nav["pairs"] = nav["pairs"][:n_pairs]
    for p in nav["pairs"]:
        for side in ("left", "right"):
            src = scene / "navcam" / f"{p['id']}_{side}.png"
            try:
                os.link(src, dest / "navcam" / src.name)
            except OSError:
                shutil.copy(src, dest / "navcam" / src.name)
    (dest / "navcam.yaml").write_text(yaml.safe_dump(nav, sort_keys=False))
    for name in ("station.yaml", "rover.yaml"):
        shutil.copy(scene / name, dest / name)
    if targets:
        (dest / "targets.yaml").write_text(yaml.safe_dump({"targets": targets}, sort_keys=False))
    return dest


def pick_targets(archive: Path, ws: Path, n: int, r_range: tuple[float, float]) -> list[dict]:
    """``n`` targets on the measured DEM of ``ws`` (the station's terrain), seeded."""
    from pipeline.geometry.frames import T_site_rover_from_pose
    from pipeline.products.terrain import TerrainProducts
    from pipeline.rover.model import RoverModel
    from tests.targets_gen import dem_targets

    pose = yaml.safe_load((archive / "station.yaml").read_text())["rover_pose"]
    T = T_site_rover_from_pose(pose["position_ned_m"], pose["heading_deg"], pose["pitch_deg"], pose["roll_deg"])
    model = RoverModel.load(str(archive / "rover.yaml"))
    out = dem_targets(TerrainProducts.load(ws), T, model, 2 * n, seed=31, r_min=r_range[0], r_max=r_range[1],
                      prefix="t")[:n]  # a draw with no measured node near it is skipped: draw more, keep n
    if len(out) < n:
        raise RuntimeError(f"only {len(out)} of {n} targets found measured ground in {ws}")
    return [{**t, "id": f"t{k:04d}"} for k, t in enumerate(out)]


# ---------------------------------------------------------------------------------------------- a measured day
@dataclass
class DayRecord:
    """One day run in a child process: wall seconds, peak RSS (the child's own, by wait4; the process tree's,
    sampled), stage seconds from the run log, and the sheet's counts."""

    case: dict
    wall_s: float
    peak_rss_bytes: int
    tree_peak_rss_bytes: int
    stages: dict[str, float]
    commands: int = 0
    refused: int = 0
    exit_code: int = 0
    stage_rss_bytes: dict[str, int] = field(default_factory=dict)  # the child's own RSS, sampled, by stage


def _tree_rss(pid: int) -> int:
    import psutil

    try:
        p = psutil.Process(pid)
        procs = [p] + p.children(recursive=True)
    except psutil.Error:
        return 0
    total = 0
    for q in procs:
        try:
            total += q.memory_info().rss
        except psutil.Error:
            pass
    return total


def measured_child(cmd: list[str], env: dict | None = None, sample_s: float = 0.1) -> tuple[int, float, int, int]:
    """Run ``cmd``; (exit code, wall seconds, peak RSS in bytes of that child by ``os.wait4`` (this child and the
    processes it waited for, never an earlier child), peak summed RSS of the child and its descendants sampled
    every ``sample_s``).  See :func:`measured_day` for the peak per stage."""
    code, wall, rss, tree, _ = measured_day(cmd, env, sample_s)
    return code, wall, rss, tree


def measured_day(cmd: list[str], env: dict | None = None, sample_s: float = 0.1):
    """:func:`measured_child`'s figures and, per stage (from the runner's ``STAGE: running`` lines on stderr),
    the largest RSS of the child process itself sampled while that stage ran."""
    import re

    import psutil

    t0 = time.perf_counter()
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env)
    peak, stage, by_stage = [0], ["start"], {}
    done = threading.Event()

    def sample():
        try:
            me = psutil.Process(p.pid)
        except psutil.Error:
            return
        while not done.is_set():
            peak[0] = max(peak[0], _tree_rss(p.pid))
            try:
                own = me.memory_info().rss
            except psutil.Error:
                own = 0
            by_stage[stage[0]] = max(by_stage.get(stage[0], 0), own)
            done.wait(sample_s)

    th = threading.Thread(target=sample, daemon=True)
    th.start()
    tail, buf = b"", b""
    while chunk := os.read(p.stderr.fileno(), 65536):
        buf += chunk
        *lines, buf = re.split(rb"[\r\n]", buf)
        for line in lines:
            m = re.match(rb"\s*(\w+): running", line)
            if m:
                stage[0] = m.group(1).decode()
        tail = (tail + chunk)[-4000:]
    _, status, usage = os.wait4(p.pid, 0)
    wall = time.perf_counter() - t0
    done.set()
    th.join()
    p.returncode = os.waitstatus_to_exitcode(status)
    p.stderr.close()
    if p.returncode not in (0, 3):
        sys.stderr.write(tail.decode(errors="replace"))
    return p.returncode, wall, usage.ru_maxrss * 1024, peak[0], by_stage


def run_day(case: dict, archive: Path, ws: Path, settings: Path | None, previous: Path | None = None,
            env: dict | None = None) -> DayRecord:
    cmd = MASTAIM + ["run", str(archive), "--out", str(ws)]
    if settings is not None:
        cmd += ["--settings", str(settings)]
    if previous is not None:
        cmd += ["--previous", str(previous)]
    code, wall, rss, tree, by_stage = measured_day(cmd, env)
    if code not in (0, 3):
        raise RuntimeError(f"{' '.join(cmd)} exited {code}")
    log = json.loads((ws / "run_log.json").read_text())
    sheet = json.loads((ws / "sheet.json").read_text())
    return DayRecord(case, wall, rss, tree, {s["stage"]: float(s["seconds"]) for s in log["stages"]},
                     len(sheet.get("commands", [])), len(sheet.get("refused", [])), code, by_stage)


# ------------------------------------------------------------------------------------------------- the table
def axis_rows(records: list[DayRecord], base: dict, axis: str) -> list[dict]:
    """The records varying ``axis`` (the others at the base values), smallest first, with ratios against the
    smallest: time, peak RSS, and the axis' own ratio (pixels for the image size)."""
    rows = sorted((r for r in records if all(r.case[k] == base[k] for k in base if k != axis)),
                  key=lambda r: r.case[axis])
    if not rows:
        return []
    r0 = rows[0]
    scale = (lambda v: v * v) if axis == "size" else (lambda v: v)
    return [{"record": r, "value": r.case[axis], "axis_ratio": scale(r.case[axis]) / scale(r0.case[axis]),
             "time_ratio": r.wall_s / r0.wall_s, "stages_ratio": sum(r.stages.values()) / sum(r0.stages.values()),
             "rss_ratio": r.peak_rss_bytes / r0.peak_rss_bytes,
             "tree_rss_ratio": r.tree_peak_rss_bytes / r0.tree_peak_rss_bytes} for r in rows]


def aim_per_target(records: list[DayRecord], base: dict) -> dict:
    """Aim stage seconds per target: amortised (aim s / targets) for each target case, and marginal between the
    smallest and largest target case ((aim_max - aim_min) / (n_max - n_min))."""
    rows = axis_rows(records, base, "targets")
    out = {"amortised_ms": {x["value"]: 1000 * x["record"].stages.get("aim", float("nan")) / x["value"] for x in rows}}
    if len(rows) >= 2:
        a, b = rows[0], rows[-1]
        out["marginal_ms"] = 1000 * (b["record"].stages["aim"] - a["record"].stages["aim"]) / (b["value"] - a["value"])
    return out


AXIS_LABEL = {"pairs": ("navcam pairs", "pairs x"), "size": ("image size (px)", "pixels x"),
              "targets": ("targets", "targets x")}
STAGES = ("stereo", "cloud", "dem", "features", "pick", "aim", "sheet", "report")


def case_name(case: dict) -> str:
    return " ".join(f"{k} {v}" for k, v in case.items())


def format_table(records: list[DayRecord], base: dict) -> str:
    lines = []
    for axis in ("pairs", "size", "targets"):
        rows = axis_rows(records, base, axis)
        if len(rows) < 2:
            continue
        title, ax = AXIS_LABEL[axis]
        lines.append(f"{title} (others at {', '.join(f'{k} {v}' for k, v in base.items() if k != axis)}):")
        lines.append(f"  {'value':>6} {'day s':>7} {'time x':>7} {ax:>9} {'stages s':>8} {'x':>5} {'peak RSS':>9} "
                     f"{'RSS x':>6} {'tree RSS':>9} {'cmds':>5} {'ref':>4}  per stage s")
        for x in rows:
            r = x["record"]
            st = " ".join(f"{k} {r.stages[k]:.2f}" for k in STAGES if k in r.stages)
            lines.append(f"  {x['value']:>6} {r.wall_s:>7.1f} {x['time_ratio']:>7.2f} {x['axis_ratio']:>9.2f} "
                         f"{sum(r.stages.values()):>8.1f} {x['stages_ratio']:>5.2f} "
                         f"{r.peak_rss_bytes / GIB:>7.2f} G {x['rss_ratio']:>6.2f} {r.tree_peak_rss_bytes / GIB:>7.2f} G "
                         f"{r.commands:>5} {r.refused:>4}  {st}")
    staged = [r for r in records if r.stage_rss_bytes]
    if staged:
        lines.append("the day process's own RSS while each stage ran (sampled every 0.1 s; freed memory is kept for "
                     "reuse, so it only grows), GiB:")
        for r in staged:
            lines.append(f"  {case_name(r.case):>16}: " + " ".join(f"{k} {v / GIB:.2f}" for k, v in
                                                                   r.stage_rss_bytes.items()))
    rows = axis_rows(records, base, "targets")
    if rows:  # the report stage against the targets (its maps label what fits; MSCam previews of the first 20)
        r0 = rows[0]["record"].stages.get("report", float("nan"))
        lines.append("report stage against the targets (goal: growing no faster than them): " + ", ".join(
            f"{x['value']} targets {x['record'].stages.get('report', float('nan')):.1f} s "
            f"(x{x['record'].stages.get('report', float('nan')) / r0:.2f}; {x['record'].commands} commands)"
            for x in rows))
    aim = aim_per_target(records, base)
    if aim["amortised_ms"]:
        am = ", ".join(f"{n} targets {v:.2f}" for n, v in aim["amortised_ms"].items())
        mg = f"; marginal {aim['marginal_ms']:.2f} ms per extra target" if "marginal_ms" in aim else ""
        lines.append(f"aim stage per target (goal <= 5 ms): amortised {am} ms{mg}")
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------------- main
def main(quick: bool = False, sample: bool = True, keep: Path | None = None, live_memory: bool = False,
         rebuild: bool = False, axes=("pairs", "size", "targets"), log=print) -> dict:
    plan = QUICK if quick else FULL
    # the days as the CLI runs them (glibc keeps freed memory for reuse: pipeline/run/memory.py, so the RSS is what
    # the machine gives the day, up to ~2 GiB of it freed and kept), or with freed memory returned (the live peak)
    env = {**os.environ, "MASTAIM_KEEP_FREED_MEMORY": "0"} if live_memory else None
    tmp_ctx = tempfile.TemporaryDirectory(prefix="bench_cost-") if keep is None else None
    tmp = Path(tmp_ctx.name) if tmp_ctx else keep
    tmp.mkdir(parents=True, exist_ok=True)
    try:
        scenes = {size: build_scene(plan, size, max(plan.pairs) if size == plan.sizes[0] else plan.pairs[0], log,
                                    rebuild) for size in plan.sizes}
        settings = {}
        for size in plan.sizes:
            settings[size] = tmp / f"settings_{size}.yaml"
            settings[size].write_text(yaml.safe_dump(day_settings(plan, size)))
        b = plan.base
        # the targets: picked on the base station's terrain (its own day's DEM, not timed)
        pre_arch = case_archive(scenes[b["size"]], b["pairs"], [], tmp / "pre" / "A")
        subprocess.run(MASTAIM + ["terrain", str(pre_arch), "--out", str(tmp / "pre" / "ws"), "--settings",
                                  str(settings[b["size"]])], check=True, stdout=subprocess.DEVNULL,
                       stderr=subprocess.DEVNULL)
        all_targets = pick_targets(pre_arch, tmp / "pre" / "ws", max(plan.targets), plan.target_range_m)
        records = []
        for case in plan.cases(axes):
            name = f"p{case['pairs']}_s{case['size']}_t{case['targets']}"
            arch = case_archive(scenes[case["size"]], case["pairs"], all_targets[:case["targets"]], tmp / name / "A")
            rec = run_day(case, arch, tmp / name / "ws", settings[case["size"]], env=env)
            log(f"  day {name}: {rec.wall_s:.1f} s, peak RSS {rec.peak_rss_bytes / GIB:.2f} GiB "
                f"(tree {rec.tree_peak_rss_bytes / GIB:.2f}), {rec.commands} commands, {rec.refused} refused")
            records.append(rec)
        sample_days = []
        if sample:
            from pipeline.tools.simulator.sample import ensure_sample

            build = ensure_sample(log=lambda m: None)
            prev = None
            for sid in ("A", "B"):
                rec = run_day({"sample": sid}, build / sid, tmp / "sample" / sid, None, previous=prev, env=env)
                prev = tmp / "sample" / sid
                sample_days.append(rec)
    finally:
        if tmp_ctx:
            tmp_ctx.cleanup()
    print(f"cost growth ({plan.name} plan; one cold `mastaim run` per case in a child process; ratios against the "
          f"smallest case of the axis, same run; memory: "
          f"{'freed memory returned (MASTAIM_KEEP_FREED_MEMORY=0): the live peak' if live_memory else 'as the CLI runs (freed memory kept for reuse, up to 2 GiB of it)'})")
    print(format_table(records, b))
    for r in sample_days:
        print(f"sample day {r.case['sample']}: {r.wall_s:.1f} s, peak RSS {r.peak_rss_bytes / GIB:.2f} GiB (goal <= 3), "
              f"process tree {r.tree_peak_rss_bytes / GIB:.2f} GiB; "
              + " ".join(f"{k} {v:.1f}" for k, v in r.stages.items()))
        print("  its process's RSS while each stage ran, GiB: "
              + " ".join(f"{k} {v / GIB:.2f}" for k, v in r.stage_rss_bytes.items()))
    aim = aim_per_target(records, b)
    return {"records": records, "sample": sample_days, "aim_marginal_ms": aim.get("marginal_ms"),
            "sample_peak_rss_gib": max((r.peak_rss_bytes / GIB for r in sample_days), default=None)}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="tiny scenes: a smoke test")
    ap.add_argument("--no-sample", action="store_true", help="skip the sample's own day (A then B)")
    ap.add_argument("--keep", type=Path, help="work in this folder and keep it (default: a temporary one)")
    ap.add_argument("--live-memory", action="store_true", help="run the days with MASTAIM_KEEP_FREED_MEMORY=0: "
                    "the RSS follows the live arrays (the default keeps freed memory, as the CLI does)")
    ap.add_argument("--rebuild", action="store_true", help="simulate the scenes anew (they are cached by scenario "
                    "and rover, not by the simulator's code)")
    ap.add_argument("--axes", nargs="+", choices=["pairs", "size", "targets"], default=["pairs", "size", "targets"],
                    help="vary only these (the base case always runs)")
    a = ap.parse_args()
    main(a.quick, not a.no_sample, a.keep, a.live_memory, a.rebuild, tuple(a.axes))
