"""Simulator: render time per 2048x2048 image, sample generation time, A-B SIFT matches.

Builds the sample stations from ``sample_data/scenario.yaml`` into a temporary
folder three ways, timed, all on two workers (``MASTAIM_RENDER_WORKERS=2``): as
``mastaim sample`` does (a process per station), jointly in this process (one render
pool of two workers for both stations: the baseline), and as ``mastaim sample`` with
the kept freed memory off (``MASTAIM_KEEP_FREED_MEMORY=0``); the two ``mastaim
sample`` builds each in a fresh process; the three must be the same bytes.  Then it extracts SIFT (pipeline.formats.features, the
pycolmap adapter) on every left navcam image of A and B, matches every A-B
pair (ratio 0.8, mutual) and verifies with a RANSAC fundamental matrix
(1.5 px).  Prints verified matches per overlapping pair and in total.

    .venv/bin/python benchmarks/bench_simulator.py
"""

from __future__ import annotations

import filecmp
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from pipeline.formats.features import extract, match, verify_fundamental  # noqa: E402
from pipeline.inputs.station import Station  # noqa: E402
from pipeline.tools.simulator.sample import SCENARIO, _build_stations  # noqa: E402
from pipeline.tools.simulator.scenario import Builder, Scenario  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
BUILD = ("import json, sys; from pathlib import Path; from pipeline.tools.simulator.scenario import Builder, Scenario; "
         "from pipeline.tools.simulator.sample import _build_stations; "
         "s = _build_stations(Path(sys.argv[1]), Path(sys.argv[2]), lambda m: None, Builder, Scenario); "
         "print(json.dumps(s['render_s']))")


def _build_process(out: Path, keep_memory: bool) -> tuple[float, list[float]]:
    """The sample built as ``mastaim sample`` does, in a fresh process (both variants pay the same start-up):
    (seconds, render seconds per image)."""
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    env.pop("MASTAIM_KEEP_FREED_MEMORY", None)
    if not keep_memory:
        env["MASTAIM_KEEP_FREED_MEMORY"] = "0"
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-c", BUILD, str(out), str(SCENARIO)], check=True, cwd=REPO, env=env,
                       capture_output=True, text=True)
    return time.perf_counter() - t0, json.loads(r.stdout.strip().splitlines()[-1])


def _same_tree(a: Path, b: Path) -> bool:
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    return files == sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file()) and \
        all(filecmp.cmp(a / f, b / f, shallow=False) for f in files)

MIN_OVERLAP_INLIERS = 30  # a pair with fewer verified matches is taken as not overlapping


def main() -> dict:
    with tempfile.TemporaryDirectory() as root:
        tmp, joint, plain = (Path(root) / k for k in ("sample", "joint", "plain"))
        for d in (tmp, joint, plain):
            d.mkdir()
        # both cores for every variant, whatever else runs: the same code path in all three
        os.environ["MASTAIM_RENDER_WORKERS"] = "2"
        total, render = _build_process(tmp, keep_memory=True)  # one process per station
        t0 = time.perf_counter()
        Builder(Scenario.load(SCENARIO), log=lambda m: None).build(joint)  # one pool of two for both
        t_joint = time.perf_counter() - t0
        t_plain, _ = _build_process(plain, keep_memory=False)
        render = np.array(render)
        same = _same_tree(tmp, joint) and _same_tree(tmp, plain)
        print(f"sample generation (2 stations, {render.size} navcam images 2048x2048): {total:.1f} s (target < 180 s)")
        print(f"  baseline, one render pool for both stations: {t_joint:.1f} s (ratio {total / t_joint:.2f}); "
              f"kept freed memory off: {t_plain:.1f} s (ratio {total / t_plain:.2f}); the same bytes: {same}")
        assert same, "the three builds differ"
        print(f"render per 2048x2048 image: median {np.median(render):.2f} s, max {render.max():.2f} s")
        feats = {}
        t1 = time.perf_counter()
        for sid in ("A", "B"):
            st = Station.open(tmp / sid)
            for p in st.navcam.pairs:
                feats[(sid, p.id)] = extract(st.read_image(p.id, "left"))
        t_ex = (time.perf_counter() - t1) / len(feats)
        rows = []
        for (sa, pa), fa in feats.items():
            if sa != "A":
                continue
            for (sb, pb), fb in feats.items():
                if sb != "B":
                    continue
                m = match(fa, fb)
                _, inl = verify_fundamental(fa.xy[m[:, 0]], fb.xy[m[:, 1]]) if len(m) >= 8 else (None, np.zeros(0, bool))
                rows.append((pa, pb, len(m), int(inl.sum())))
        over = [r for r in rows if r[3] >= MIN_OVERLAP_INLIERS]
        print(f"SIFT: {np.mean([len(f) for f in feats.values()]):.0f} features per image, {t_ex:.2f} s per image")
        for pa, pb, nm, ni in sorted(over, key=lambda r: -r[3]):
            print(f"  A/{pa} x B/{pb}: {nm} putative, {ni} verified")
        tot = sum(r[3] for r in over)
        best = max(r[3] for r in rows)
        print(f"verified A-B SIFT matches over overlapping pairs: {tot} (best pair {best}; target >= 500)")
        return {"generation_s": total, "joint_s": t_joint, "plain_memory_s": t_plain,
                "render_s_median": float(np.median(render)), "verified_total": tot,
                "verified_best_pair": best}


if __name__ == "__main__":
    main()
