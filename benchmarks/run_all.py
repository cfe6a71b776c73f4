"""Run every benchmark and print its figures (make bench)."""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

BENCHES = ["bench_solver", "bench_error_map", "bench_terrain", "bench_flows", "bench_day", "bench_simulator",
           "bench_products", "bench_pick_ui", "bench_real_cameras", "bench_report", "bench_calibrate"]

if __name__ == "__main__":
    for name in BENCHES:
        print(f"\n=== {name} ===")
        importlib.import_module(f"benchmarks.{name}").main()
