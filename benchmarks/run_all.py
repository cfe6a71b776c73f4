"""Run every benchmark, print its figures, and rewrite the README's timings table (``make bench``).

Each benchmark prints its own figures against a baseline measured in the same run; this script adds the wall
time of each and, where a benchmark returns its headline figures, those, and writes them between the README's
``<!-- timings`` markers with the machine (CPU model, cores) and the date.  ``--no-readme`` only prints;
``--only NAME ...`` runs a subset (the table then keeps the rows of the others).
"""

from __future__ import annotations

import argparse
import importlib
import os
import platform
import re
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

BENCHES = ["bench_solver", "bench_error_map", "bench_terrain", "bench_flows", "bench_day", "bench_simulator",
           "bench_products", "bench_pick_ui", "bench_real_cameras", "bench_real_stereo", "bench_report",
           "bench_calibrate"]
# headline figures a benchmark returns: (key, label, format)
HEADLINES = {
    "bench_day": [("cold_s", "cold sample day (A then B)", "{:.1f} s"),
                  ("same_ratio", "replay, nothing changed / cold", "{:.1%}"),
                  ("recal_ratio", "replay after an MSCam change / cold", "{:.1%}")],
}
START, END = "<!-- timings", "<!-- /timings -->"


def machine() -> str:
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{model}, {os.cpu_count()} cores"


def rows_of(name: str, seconds: float, result, when: str | None = None) -> list[tuple[str, str, str, str]]:
    """Table rows of one benchmark run: (what, figure, when and where it was measured, command)."""
    cmd = f"`.venv/bin/python benchmarks/{name}.py`"
    when = when or f"{datetime.now(timezone.utc):%Y-%m-%d}, {machine()}"
    rows = [(f"`{name}` whole run", f"{seconds:.1f} s", when, cmd)]
    if isinstance(result, dict):
        for key, label, fmt in HEADLINES.get(name, []):
            if isinstance(result.get(key), (int, float)):
                rows.append((label, fmt.format(result[key]), when, cmd))
    return rows


HEADER = ("Written by `make bench` (`--only NAME ...` reruns some benchmarks and keeps the other rows); each row says\n"
          "when and on what it was measured; each benchmark prints its own figures and ratios.\n\n"
          "| what | figure | measured | command |\n|---|---|---|---|\n")


def table(rows: list[tuple[str, str, str, str]]) -> str:
    return HEADER + "".join(f"| {a} | {b} | {c} | {d} |\n" for a, b, c, d in rows)


def old_rows(readme: str) -> dict[str, list[str]]:
    """The README table's rows by benchmark name (kept for the benchmarks not run this time)."""
    out: dict[str, list[str]] = {}
    for line in readme.split(START, 1)[-1].split(END, 1)[0].splitlines():
        m = re.search(r"benchmarks/(bench_\w+)\.py", line)
        if m and line.startswith("| "):
            out.setdefault(m.group(1), []).append(line)
    return out


def write_readme(rows: list[tuple[str, str, str]], ran: list[str], readme_path: Path = REPO / "README.md") -> None:
    text = readme_path.read_text()
    if START not in text or END not in text:
        raise SystemExit(f"{readme_path}: no timings markers ({START} ... {END})")
    kept = [line for name, lines in old_rows(text).items() if name not in ran for line in lines]
    body = table(rows).rstrip("\n") + ("\n" + "\n".join(kept) if kept else "") + "\n"
    pre, rest = text.split(START, 1)
    marker_line, _, _ = rest.partition("\n")
    post = rest.split(END, 1)[1]
    readme_path.write_text(pre + START + marker_line + "\n" + body + END + post)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="*", choices=BENCHES, help="run these benchmarks only")
    ap.add_argument("--no-readme", action="store_true", help="print only; leave README.md as it is")
    a = ap.parse_args(argv)
    names = a.only or BENCHES
    rows = []
    for name in names:
        print(f"\n=== {name} ===", flush=True)
        t0 = time.perf_counter()
        result = importlib.import_module(f"benchmarks.{name}").main()
        rows += rows_of(name, time.perf_counter() - t0, result)
    print("\n" + table(rows))
    if not a.no_readme:
        write_readme(rows, names)
        print("README.md timings table rewritten")


if __name__ == "__main__":
    main()
