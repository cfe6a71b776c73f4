"""benchmarks/bench_cost.py: the cost-growth table from day records (ratios against the smallest case of each
axis, pixels for the image size, the aim stage per target), and each day's peak RSS is that child's own."""

import sys

import pytest

from benchmarks import bench_cost as bc

GIB = bc.GIB


def _rec(pairs, size, targets, wall, rss_gib, aim_s):
    stages = {"stereo": wall / 2, "aim": aim_s, "report": wall / 4}
    return bc.DayRecord({"pairs": pairs, "size": size, "targets": targets}, wall, int(rss_gib * GIB),
                        int(rss_gib * GIB * 1.1), stages, commands=targets, refused=0)


RECORDS = [_rec(4, 1024, 10, 20.0, 1.0, 0.05), _rec(8, 1024, 10, 36.0, 1.5, 0.05), _rec(16, 1024, 10, 70.0, 2.5, 0.05),
           _rec(4, 2048, 10, 60.0, 2.0, 0.05), _rec(4, 1024, 100, 24.0, 1.0, 0.32), _rec(4, 1024, 1000, 60.0, 1.2, 3.02)]
BASE = {"pairs": 4, "size": 1024, "targets": 10}


def test_each_axis_is_tabled_against_its_smallest_case_with_the_axis_own_ratio():
    rows = bc.axis_rows(RECORDS, BASE, "pairs")
    assert [x["value"] for x in rows] == [4, 8, 16]
    assert [x["axis_ratio"] for x in rows] == [1.0, 2.0, 4.0]
    assert [round(x["time_ratio"], 3) for x in rows] == [1.0, 1.8, 3.5]
    assert [round(x["rss_ratio"], 3) for x in rows] == [1.0, 1.5, 2.5]
    size = bc.axis_rows(RECORDS, BASE, "size")
    assert [x["value"] for x in size] == [1024, 2048] and size[1]["axis_ratio"] == 4.0  # pixels, not the side
    assert size[1]["time_ratio"] == 3.0
    assert [x["value"] for x in bc.axis_rows(RECORDS, BASE, "targets")] == [10, 100, 1000]


def test_the_aim_stage_per_target_is_amortised_and_marginal():
    aim = bc.aim_per_target(RECORDS, BASE)
    assert aim["amortised_ms"] == pytest.approx({10: 5.0, 100: 3.2, 1000: 3.02})
    assert aim["marginal_ms"] == pytest.approx(1000 * (3.02 - 0.05) / 990)
    text = bc.format_table(RECORDS, BASE)
    assert "navcam pairs (others at size 1024, targets 10):" in text and "marginal 3.00 ms per extra target" in text
    lines = text.splitlines()
    assert sum(ln.split()[0] == "16" for ln in lines) == 1 and sum(ln.split()[0] == "2048" for ln in lines) == 1


def test_a_day_peak_rss_is_its_own_child_not_the_largest_so_far():
    """Measured from a fresh, small process, as bench_cost measures its days: Linux carries the parent's peak
    RSS into a child at exec (its maxrss starts at the forking process's high-water mark), so measured from a
    pytest worker that has grown to a GiB every child would read a GiB."""
    import json
    import subprocess
    from pathlib import Path

    probe = ("import json, sys; from benchmarks import bench_cost as bc\n"
             "big = [sys.executable, '-c', 'import os; b = bytearray(os.urandom(1)) * (300 << 20)']\n"
             "small = [sys.executable, '-c', 'pass']\n"
             "cb, _, rss_big, _ = bc.measured_child(big, sample_s=0.02)\n"
             "cs, _, rss_small, _ = bc.measured_child(small)\n"
             "print(json.dumps([cb, rss_big, cs, rss_small]))\n")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True,
                         cwd=Path(__file__).resolve().parent.parent).stdout
    code, rss_big, code_small, rss_small = json.loads(out.splitlines()[-1])
    assert code == 0 and rss_big >= 300 << 20
    assert code_small == 0 and rss_small < 150 << 20  # after a 300 MiB child: not a running maximum over children


def test_the_peak_is_attributed_to_the_stage_the_runner_says_is_running():
    script = ("import os, sys, time\n"
              "print('stereo: running (never run)', file=sys.stderr, flush=True)\n"
              "b = bytearray(os.urandom(1)) * (300 << 20); time.sleep(2.0); del b\n"
              "print('aim: running (never run)', file=sys.stderr, flush=True); time.sleep(1.5)\n")
    code, _, _, _, by_stage = bc.measured_day([sys.executable, "-c", script], sample_s=0.02)
    assert code == 0 and by_stage["stereo"] >= 300 << 20 and by_stage["aim"] < 150 << 20
