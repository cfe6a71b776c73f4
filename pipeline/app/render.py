"""Rendering for people: the tables and lines the CLI prints (rich), and progress reporting.

On a terminal, long work shows a progress bar; in a log (stderr not a TTY)
it prints plain lines: stage, what it is doing, seconds so far.
"""

from __future__ import annotations

import contextlib
import sys
import time

from rich.console import Console
from rich.markup import escape
from rich.table import Table

out = Console(width=None if sys.stdout.isatty() else 160)
err = Console(stderr=True, width=None if sys.stderr.isatty() else 160)


def commands_table(sheet: dict) -> Table:
    t = Table(title=f"commands ({sheet['rover']['name']}, station {sheet['station'] or '-'})", show_lines=False)
    for col in ("target", "flow", "yaw_deg", "pitch_deg", "range_m", "windows", "pred px", "3σ deg", "margin px", "iter"):
        t.add_column(col, justify="right" if col not in ("target", "flow", "windows") else "left")
    for c in sheet["commands"]:
        e = c["aiming_error"]
        t.add_row(escape(c["target_id"]), c["flow"], f"{c['mast']['yaw_deg']:.4f}", f"{c['mast']['pitch_deg']:.4f}",
                  f"{c['range_m']:.2f}", ",".join(map(str, c["mscam"]["roi_windows"])),
                  "{:.1f}, {:.1f}".format(*c["mscam"]["predicted_target_px"]), f"{e['three_sigma_deg']:.3f}",
                  f"{min(e['margin_px']):.0f}" + (" [red]FLAG[/]" if e["flagged"] else ""), str(c["solver"]["iterations"]))
    return t


def print_refusals(refused: list[dict], advice: bool = True) -> None:
    for r in refused:
        err.print(f"[yellow]refused[/] {escape(r['target_id'])}: {escape('[' + r['check'] + ']')} {escape(r['reason'])}",
                  highlight=False, soft_wrap=True)
        if advice and r.get("advice"):
            err.print(f"  advice for {escape(r['target_id'])}: {escape(r['advice'])}", highlight=False, soft_wrap=True)


def stages_table(title: str, run_log: dict) -> Table:
    t = Table(title=title)
    for c in ("stage", "status", "seconds", "why"):
        t.add_column(c)
    for s in run_log["stages"]:
        t.add_row(s["stage"], s["status"], f"{s['seconds']:.1f}", escape(s.get("reason", "up to date")))
    return t


def status_table(title: str, states) -> Table:
    t = Table(title=title)
    for c in ("stage", "status", "why"):
        t.add_column(c)
    colour = {"fresh": "green", "stale": "yellow", "missing": "red", "skipped": "blue"}
    for s in states:
        t.add_row(s.name, f"[{colour.get(s.status, 'white')}]{s.status}[/]", escape(s.reason))
    return t


def replay_tables(results: list[dict]) -> list[Table]:
    tables = []
    for r in results:
        t = Table(title=f"replay of {r['archive']} (station {r['station']}) with {r['rover']}: re-ran "
                        f"{', '.join(r['reran']) or 'nothing'} in {r['seconds']:.1f} s")
        for c in ("target", "status", "Δyaw deg", "Δpitch deg", "windows", "Δpred px"):
            t.add_column(c)
        for row in r["rows"]:
            if row["status"] == "commanded":
                t.add_row(escape(row["target_id"]), row["status"], f"{row['d_yaw_deg']:+.6f}", f"{row['d_pitch_deg']:+.6f}",
                          "CHANGED" if row["windows_changed"] else "same", "{:+.2f}, {:+.2f}".format(*row["d_predicted_px"]))
            else:
                t.add_row(escape(row["target_id"]), row["status"], "", "", "", "")
        tables.append(t)
    return tables


@contextlib.contextmanager
def progress():
    """A ``progress_factory(stage) -> update(frac, msg)`` for the runner: a bar on a terminal, lines otherwise."""
    if err.is_terminal:
        from rich.progress import Progress

        with Progress(console=err, transient=True) as prog:
            def factory(stage: str):
                task = prog.add_task(stage, total=1.0)
                return lambda frac, msg="": prog.update(task, completed=frac, description=f"{stage} {msg}".strip())

            yield factory
        return

    def factory(stage: str):
        t0 = time.perf_counter()

        def update(frac: float, msg: str = ""):
            err.print(f"{stage}: {msg or 'working'} ({100 * frac:.0f} %, {time.perf_counter() - t0:.1f} s)",
                      highlight=False, soft_wrap=True)

        return update

    yield factory


def log_line(msg: str) -> None:
    err.print(escape(msg), highlight=False, soft_wrap=True)
