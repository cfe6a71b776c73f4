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
    for col in ("target", "flow", "yaw_deg", "pitch_deg", "range_m", "windows", "pred px", "3σ deg", "margin px", "iter",
                "checked"):
        t.add_column(col, justify="right" if col not in ("target", "flow", "windows", "checked") else "left")
    for c in sheet["commands"]:
        e = c["aiming_error"]
        t.add_row(escape(c["target_id"]), c["flow"], f"{c['mast']['yaw_deg']:.4f}", f"{c['mast']['pitch_deg']:.4f}",
                  f"{c['range_m']:.2f}", ",".join(map(str, c["mscam"]["roi_windows"])),
                  "{:.1f}, {:.1f}".format(*c["mscam"]["predicted_target_px"]), f"{e['three_sigma_deg']:.3f}",
                  f"{min(e['margin_px']):.0f}" + (" [red]FLAG[/]" if e["flagged"] else ""), str(c["solver"]["iterations"]),
                  f"[red]UNCHECKED[/] {','.join(c['unchecked'])}" if c["unchecked"] else "all")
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


def calibration_tables(run) -> list[Table]:
    """``mastaim calibrate``: the observations (shift, sigma, residuals), the parameters, the observability."""
    cal = run.config["calibration"]
    rows = {r["id"]: r for r in cal["observations"]}
    t = Table(title=f"observations from the returned frames ({len(run.used)} used, {len(run.refused)} refused)")
    for c in ("station/target", "shift px", "σ px", "peak", "ECC", "residual before px", "after px", "note"):
        t.add_column(c)
    for o in run.observations:
        r, g = rows[f"{o.station}/{o.target_id}"], o.registration
        shift = "{:+.2f}, {:+.2f}".format(*g.shift_px) if g is not None and o.ok else ""
        t.add_row(escape(r["id"]), shift, "{:.2f}".format(r["sigma_px"]) if o.ok else "",
                  f"{g.peak:.2f}" if g is not None and g.peak == g.peak else "",
                  f"{g.ecc:.2f}" if g is not None and g.ecc == g.ecc else "",
                  f"{r['residual_before_px']:.2f}" if o.ok else "", f"{r['residual_after_px']:.2f}" if o.ok else "",
                  escape(r["used"] if o.ok else f"refused [{o.check}]: {o.reason}"))
    p = Table(title=f"survey parameters ({cal['n_observations']} observations; singular values "
                    + ", ".join(f"{s:.3g}" for s in cal["singular_values"]) + " in prior-σ units)")
    for c in ("parameter", "group", "prior", "fitted", "σ", "status"):
        p.add_column(c)
    for x in cal["parameters"]:
        name = f"frames.{x['frame']}." + ("joint.zero_offset_deg" if x["key"] == "zero_offset_deg" else f"{x['key']}[{x['index']}]")
        p.add_row(name, x["group"], f"{x['prior']:.4f}", f"{x['value']:.4f}", f"{x['sigma']:.4f}", "fitted")
    for x in cal["held"]:
        name = f"frames.{x['frame']}." + ("joint.zero_offset_deg" if x["key"] == "zero_offset_deg" else f"{x['key']}[{x['index']}]")
        p.add_row(name, x["group"], "", "", f"(prior {x['prior_sigma']})", escape(x["reason"]))
    r = cal["residuals_px"]
    s = Table(title="residuals of the fit observations (px)")
    for c in ("", "rms", "median", "max"):
        s.add_column(c)
    s.add_row("before", f"{r['fit_before_rms']:.2f}", f"{r['fit_before_median']:.2f}", "")
    s.add_row("after", f"{r['fit_after_rms']:.2f}", f"{r['fit_after_median']:.2f}", f"{r['fit_after_max']:.2f}")
    return [t, p, s]
