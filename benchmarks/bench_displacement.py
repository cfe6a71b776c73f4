"""The displacement of sample station B (A -> B), timed and checked against the truth, this code against another tree.

Runs the sample days A then B into ``--ws`` (reused while fresh) with this code, then estimates B's
displacement again ``--rounds`` times in fresh processes, alternating between this code and ``--base``
(another checkout, e.g. ``git worktree add --detach /tmp/speed_base <commit>``; its own code on the
workspaces ``--base-ws``, which its days made), each as the day's displacement stage does it (features of
both stations as that code has them: read from their ``features`` products here, extracted by code that
has none).  Printed: each run's seconds (and the estimate's own split), the medians, the position and
heading error against the truth and whether the two codes' estimates are identical; and the features
stages' time (the extraction now done once per station, in its own day).

    nice -n 10 .venv/bin/python benchmarks/bench_displacement.py [--rounds 3] [--base /tmp/speed_base]
        [--ws /tmp/bench_displacement] [--base-ws /tmp/bench_displacement_base]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

#: run in a fresh process with the tree's code on PYTHONPATH: B's displacement as the stage computes it
ONE = r"""
import json, sys, time
from pathlib import Path
t0 = time.perf_counter()
from pipeline.inputs.settings import Settings
from pipeline.inputs.station import Station
from pipeline.rover.model import RoverModel
from pipeline.run.cpu import workers
from pipeline.run.workspace import Workspace
from stages.displacement.estimate import estimate
from stages.displacement.features3d import StationFeatures
build, ws = Path(sys.argv[1]), Path(sys.argv[2])
s = Settings().displacement
t1 = time.perf_counter()
st = {sid: Station.open(build / sid) for sid in ("A", "B")}
model = RoverModel.load(st["B"].rover_ref())
A, B = (StationFeatures(st[sid], Workspace(ws / sid), model, s.max_features, s.feature_downscale, s.sigma_disp_px)
        for sid in ("A", "B"))
r = estimate(A, B, s, workers=workers("MASTAIM_DISPLACEMENT_WORKERS"))
t2 = time.perf_counter()
d = r.as_dict()
print(json.dumps({"seconds": t2 - t1, "import_s": t1 - t0, "split": d.pop("seconds"), "result": d,
                  "features": [getattr(x, "source", "extracted") for x in (A, B)]}))
"""


def run_days(build: Path, ws: Path, tree: Path) -> dict:
    """The sample days A then B with ``tree``'s code (reused stages while fresh); the stages' seconds."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    for sid, extra in (("A", []), ("B", ["--previous", str(ws / "A")])):
        subprocess.run([sys.executable, "-m", "pipeline.app.cli", "run", str(build / sid), "--out", str(ws / sid), *extra],
                       cwd=tree, env=env, check=False, capture_output=True, text=True)
    secs = {}
    for sid in ("A", "B"):
        for st in ("stereo", "features", "displacement"):
            m = ws / sid / "stages" / st / "manifest.json"
            if m.exists():
                secs[f"{sid}:{st}"] = json.loads(m.read_text()).get("seconds")
    return secs


def once(tree: Path, build: Path, ws: Path) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    r = subprocess.run([sys.executable, "-c", ONE, str(build), str(ws)], cwd=tree, env=env, capture_output=True,
                       text=True, check=True)
    return json.loads(r.stdout.strip().splitlines()[-1])


def errors(build: Path, res: dict) -> tuple[float, float]:
    """Position error (% of the traverse) and heading error (deg) of an estimate against the truth."""
    import numpy as np

    from pipeline.geometry.frames import hpr_deg_from_T_site_rover
    from pipeline.tools.simulator.truth import StationTruth

    ta, tb = StationTruth.of(build / "A"), StationTruth.of(build / "B")
    pt, ht = hpr_deg_from_T_site_rover(tb.T_site_rover)
    trav = float(np.linalg.norm(pt[:2] - ta.T_site_rover[:2, 3]))
    e = float(np.linalg.norm(np.array(res["position_ned_m"]) - pt))
    return 100 * e / trav, float((res["heading_deg"] - ht[0] + 180) % 360 - 180)


def _same(a: dict, b: dict) -> bool:
    """The same attempt: every field equal, the covariance within 1e-12 relative (BLAS threads may round its
    last bits apart)."""
    import numpy as np

    rest = all(a[k] == b.get(k) for k in a if k != "cov6") and set(a) == set(b)
    ca, cb = a.get("cov6"), b.get("cov6")
    return rest and (ca == cb or (ca is not None and cb is not None and np.allclose(ca, cb, rtol=1e-12, atol=0)))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--base", type=Path, default=None, help="another checkout to compare with (its own code)")
    ap.add_argument("--ws", type=Path, default=Path(tempfile.gettempdir()) / "bench_displacement")
    ap.add_argument("--base-ws", type=Path, default=Path(tempfile.gettempdir()) / "bench_displacement_base")
    a = ap.parse_args()
    from pipeline.tools.simulator.sample import ensure_sample

    build = ensure_sample(log=lambda m: None)
    trees = {"this code": (REPO, a.ws)}
    if a.base is not None:
        trees = {"base": (a.base.resolve(), a.base_ws), **trees}
    for name, (tree, ws) in trees.items():
        t0 = time.perf_counter()
        secs = run_days(build, ws, tree)
        print(f"{name}: days in {ws} ({time.perf_counter() - t0:.0f} s; stages' seconds {secs})", flush=True)
    runs: dict[str, list[dict]] = {n: [] for n in trees}
    for k in range(a.rounds):  # alternating: the machine's load falls on both alike
        for name, (tree, ws) in (trees.items() if k % 2 == 0 else reversed(trees.items())):
            r = once(tree, build, ws)
            runs[name].append(r)
            print(f"  round {k + 1} {name:<10} {r['seconds']:6.2f} s  (estimate's split {r['split']}; features "
                  f"{'/'.join(r['features'])})", flush=True)
    print(f"{'code':<11}{'median s':>9}{'min s':>8}{'position err %':>16}{'heading err deg':>17}{'inliers':>9}  passed")
    for name, rs in runs.items():
        pos, head = errors(build, rs[0]["result"])
        t = [r["seconds"] for r in rs]
        print(f"{name:<11}{statistics.median(t):>9.2f}{min(t):>8.2f}{pos:>16.4f}{head:>+17.5f}"
              f"{rs[0]['result']['inliers']:>9}  {rs[0]['result']['passed']}")
    if len(runs) == 2:
        (na, ra), (nb, rb) = runs.items()
        same = all(_same(r["result"], ra[0]["result"]) for r in ra + rb)
        exact = all(r["result"] == ra[0]["result"] for r in ra + rb)
        ratio = statistics.median([r["seconds"] for r in ra]) / statistics.median([r["seconds"] for r in rb])
        print(f"estimates identical between the codes and the rounds: {same} (covariance to the bit: {exact}); "
              f"median {na} / {nb}: {ratio:.1f}x")
    print("goal: displacement of sample B <= 8 s, its accuracy unchanged")


if __name__ == "__main__":
    main()
