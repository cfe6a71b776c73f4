"""The day as a keyed pipeline: cold run vs replay by keys, on the sample stations A then B.

Prints, in one run on this machine:
- the cold daily run of A and of B (with hand-off), per stage seconds;
- a replay of both archived workspaces with nothing changed (goal: < 5 % of the cold run);
- a replay after an MSCam-only change of the rover config (a boresight update): which stages
  re-ran (goal: only aim, sheet, report) and its time (goal: < 10 % of the cold run).
Each replay runs three times (into new folders); the figure is the median, printed with the range.

    .venv/bin/python benchmarks/bench_day.py [--mini]

``--mini`` runs it on the mini stations of the tests (tests/data/mini_*.yaml) instead.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from pipeline.app.day import make_request, run_day  # noqa: E402
from pipeline.app.replay import replay  # noqa: E402


def stations(mini: bool, tmp: Path):
    if mini:
        from tests.conftest import MINI_SETTINGS, build_mini

        build = build_mini(tmp / "mini_build")
        return build, MINI_SETTINGS, build / "A" / "rover.yaml"
    from pipeline.tools.simulator.sample import ensure_sample

    build = ensure_sample(log=lambda m: None)
    return build, None, Path(__file__).resolve().parent.parent / "configs" / "rovers" / "zhurong-nominal.yaml"


def displacement_workers(build: Path, ws: Path, settings) -> dict:
    """B's displacement estimated again from the cold run's workspaces, its features on 1 then 2 processes."""
    from pipeline.inputs.settings import Settings
    from pipeline.inputs.station import Station
    from pipeline.rover.model import RoverModel
    from pipeline.run.workspace import Workspace
    from stages.displacement.estimate import estimate
    from stages.displacement.features3d import StationFeatures

    s = Settings.load(settings).displacement
    out: dict = {}
    for n in (1, 2):
        A, B = (StationFeatures(st, Workspace(ws / sid), RoverModel.load(st.rover_ref()), s.max_features,
                                s.feature_downscale, s.sigma_disp_px)
                for sid, st in (("A", Station.open(build / "A")), ("B", Station.open(build / "B"))))
        t0 = time.perf_counter()
        out[(n, "r")] = estimate(A, B, s, workers=n)
        out[n] = time.perf_counter() - t0
    out["same"] = bool(np.array_equal(out[(1, "r")].T_site_rover, out[(2, "r")].T_site_rover))
    return out


def timed_replays(archives: list[Path], out: Path, rover: str | None = None, n: int = 3) -> tuple[list[dict], list[float]]:
    """The archives replayed ``n`` times, each into a new folder: the first run's results and every run's seconds
    (one replay is a few seconds, within the host's drift; the median of three is the figure)."""
    first, secs = None, []
    for k in range(n):
        t0 = time.perf_counter()
        res = replay(archives, out / str(k), rover=rover, jobs=1)
        secs.append(time.perf_counter() - t0)
        first = first or res
        assert [r["reran"] for r in res] == [r["reran"] for r in first]  # each replay does the same work
    return first, secs


def _span(secs: list[float], cold: float) -> str:
    return f"{min(secs):.2f}-{max(secs):.2f} s = {100 * min(secs) / cold:.1f}-{100 * max(secs) / cold:.1f} %"


def main(mini: bool = False) -> dict:
    with tempfile.TemporaryDirectory() as td:
        tmp = Path(td)
        build, settings, rover_file = stations(mini, tmp)
        cold = {}
        t0 = time.perf_counter()
        prev = None
        for sid in ("A", "B"):
            t1 = time.perf_counter()
            res = run_day(make_request(build / sid, settings_file=settings, previous=prev), tmp / "ws" / sid)
            cold[sid] = (time.perf_counter() - t1, {s["stage"]: s["seconds"] for s in res.run_log["stages"]})
            prev = tmp / "ws" / sid
        t_cold = time.perf_counter() - t0
        archives = [tmp / "ws" / "A", tmp / "ws" / "B"]
        disp = displacement_workers(build, tmp / "ws", settings)
        same, t_same_all = timed_replays(archives, tmp / "replay_same")
        cfg = yaml.safe_load(rover_file.read_text())
        cfg["frames"]["mscam_optical"]["rpy_deg"][1] += 0.3
        new_cfg = tmp / "recal.yaml"
        new_cfg.write_text(yaml.safe_dump(cfg, sort_keys=False))
        recal, t_recal_all = timed_replays(archives, tmp / "replay_recal", rover=str(new_cfg))
        t_same, t_recal = float(np.median(t_same_all)), float(np.median(t_recal_all))
    print(f"daily run on the {'mini' if mini else 'sample'} stations, cold: {t_cold:.1f} s")
    for sid, (sec, per) in cold.items():
        print(f"  {sid}: {sec:.1f} s  " + ", ".join(f"{k} {v:.1f}" for k, v in per.items()))
    print(f"replay, nothing changed: {t_same:.2f} s = {100 * t_same / t_cold:.1f} % of the cold run (goal < 5 %; "
          f"median of {len(t_same_all)}: {_span(t_same_all, t_cold)}); re-ran: {[r['reran'] for r in same]}")
    print(f"replay, MSCam boresight +0.3 deg: {t_recal:.2f} s = {100 * t_recal / t_cold:.1f} % of the cold run "
          f"(goal < 10 %; median of {len(t_recal_all)}: {_span(t_recal_all, t_cold)}); re-ran: "
          f"{[r['reran'] for r in recal]}")
    print(f"displacement of B alone: features on one process {disp[1]:.1f} s, on two {disp[2]:.1f} s (ratio "
          f"{disp[2] / disp[1]:.2f}); the same estimate: {disp['same']}")
    moved = [abs(r["d_yaw_deg"]) + abs(r["d_pitch_deg"]) for x in recal for r in x["rows"] if r["status"] == "commanded"]
    print(f"  commands moved by {min(moved):.3f}..{max(moved):.3f} deg (|d yaw| + |d pitch|)")
    return {"cold_s": t_cold, "same_ratio": t_same / t_cold, "recal_ratio": t_recal / t_cold}


if __name__ == "__main__":
    main(mini="--mini" in sys.argv)
