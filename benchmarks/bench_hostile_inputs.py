"""Hostile rover configs through the strict loading path, against the loading pattern it replaced (issue [hardening]).

For each hostile document: seconds, peak Python memory (tracemalloc, MB) and the length of the error line,
for the strict path (``load_rover_config``: parse, validate, tree checks) and for the old pattern measured in the same run
(``yaml.safe_load`` + lax ``RoverConfig.model_validate`` of the same, range-bounded models + the error text), with
their ratios; seconds untraced, memory from a second, traced run.  The old
pattern is run on a *smaller* alias bomb (6 levels instead of 9, 9**6 instead of 9**9 values): the full one
took 95 s, 3 GB and printed a 522 MB line when the issue was filed.

    .venv/bin/python benchmarks/bench_hostile_inputs.py
"""

from __future__ import annotations

import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import yaml  # noqa: E402
from pydantic import ValidationError  # noqa: E402

from pipeline.errors import BadInput  # noqa: E402
from pipeline.rover.config import RoverConfig, load_rover_config  # noqa: E402

NOMINAL = Path(__file__).resolve().parent.parent / "configs" / "rovers" / "zhurong-nominal.yaml"


def bomb(levels: int) -> str:
    lines = ["l0: &l0 [lol, lol, lol, lol, lol, lol, lol, lol, lol]"]
    lines += [f"l{i}: &l{i} [" + ", ".join([f"*l{i - 1}"] * 9) + "]" for i in range(1, levels)]
    return "\n".join(lines + [f"name: [" + ", ".join([f"*l{levels - 1}"] * 9) + "]"]) + "\n"


def docs() -> dict[str, str]:
    base = NOMINAL.read_text()
    return {
        "alias bomb 9 levels": bomb(9),
        "alias bomb 6 levels": bomb(6),
        "nested list 900 deep": "name: " + "[" * 900 + "]" * 900 + "\n",
        "fx_px given twice": base.replace("    fx_px: 4818.0\n", "    fx_px: 4818.0\n    fx_px: 1.0\n", 1),
        "fx_px: true": base.replace("    fx_px: 4818.0\n", "    fx_px: true\n", 1),
        "fx_px: 1e30": base.replace("    fx_px: 4818.0\n", "    fx_px: 1e30\n", 1),
        "valid (zhurong-nominal)": base,
    }


def strict(path: Path) -> tuple[str, str]:
    try:
        load_rover_config(path)
        return "accepted", ""
    except BadInput as exc:
        return "exit 2", str(exc)


def old_pattern(path: Path) -> tuple[str, str]:
    try:
        raw = yaml.safe_load(path.read_text())
        RoverConfig.model_validate(raw)
        return "accepted", ""
    except ValidationError as exc:
        return "exit 2", str(exc)
    except RecursionError as exc:
        return "exit 1 (RecursionError)", str(exc)


def measure(fn, path: Path) -> tuple[str, float, float, int]:
    """(outcome, seconds untraced, peak MB in a second, traced run, message length)."""
    t0 = time.perf_counter()
    outcome, msg = fn(path)
    dt = time.perf_counter() - t0
    tracemalloc.start()
    fn(path)
    peak = tracemalloc.get_traced_memory()[1] / 1e6
    tracemalloc.stop()
    return outcome, dt, peak, len(msg)


def main() -> None:
    tmp = Path(tempfile.mkdtemp(prefix="bench-hostile-"))
    print(f"{'document':<26}{'path':<8}{'outcome':<26}{'seconds':>10}{'peak MB':>10}{'msg chars':>11}")
    for name, text in docs().items():
        p = tmp / "rover.yaml"
        p.write_text(text)
        rows = [("strict", measure(strict, p))]
        if name != "alias bomb 9 levels":
            rows.append(("old", measure(old_pattern, p)))
        for label, (outcome, dt, peak, n) in rows:
            print(f"{name:<26}{label:<8}{outcome:<26}{dt:>10.4f}{peak:>10.2f}{n:>11}")
        if len(rows) == 2:
            (_, (_, t_new, m_new, n_new)), (_, (_, t_old, m_old, n_old)) = rows
            print(f"{'':<26}{'ratio':<8}{'old / strict':<26}{t_old / t_new:>10.1f}{m_old / max(m_new, 1e-6):>10.1f}"
                  f"{n_old / max(n_new, 1):>11.1f}")


if __name__ == "__main__":
    main()
