"""The picking page on the sample workspace (station A, 1601 x 1601 DEM, 2048-px navcams): how fast it answers.

``mastaim serve`` runs as the real command on a free loopback port.  Measured:

- first paint of the DOM view: headless Chromium (Debian's, through Playwright),
  a fresh browser context (empty cache) per load, from navigation start to the
  DOM drawn on the canvas; baseline: fetching what it needs (the workspace
  description and the DOM PNG) with a plain HTTP client;
- pick round trip: the page's own fetch of POST /api/pick for DOM clicks over
  the terrain (and a real mouse click until the panel shows the answer);
  baselines: the same pick in process (no HTTP) and the command line it
  replaces (``mastaim pick WS --dom-px``, one process per pick);
- aim + preview: the page's fetch of POST /api/aim with the predicted MSCam
  view; baseline in process.

Goals (issue #16): first paint < 2 s, pick < 300 ms, aim + preview < 1.5 s.

    .venv/bin/python benchmarks/bench_pick_ui.py
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from pipeline.app.server.session import Session  # noqa: E402
from pipeline.inputs.targets import Target  # noqa: E402

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync"]
WS = REPO / "out" / "bench_pick_ui" / "A"


def sample_workspace() -> Path:
    """Station A of the sample, its day run into out/bench_pick_ui/A (fresh stages are reused on later runs)."""
    from pipeline.app.day import make_request, run_day
    from pipeline.tools.simulator.sample import ensure_sample

    build = ensure_sample(log=lambda m: print(f"  sample: {m}"))
    t0 = time.perf_counter()
    run_day(make_request(build / "A"), WS)
    print(f"sample workspace {WS} ready ({time.perf_counter() - t0:.1f} s; fresh stages reused)")
    return WS


def start_server(ws: Path):
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen([sys.executable, "-m", "pipeline.app.cli", "serve", str(ws), "--port", "0"], cwd=REPO,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    t0 = time.perf_counter()
    for line in proc.stdout:
        m = re.search(r"serving on (http://127\.0\.0\.1:\d+/)", line)
        if m:
            return proc, m.group(1), time.perf_counter() - t0
    proc.wait()
    raise SystemExit("the server did not start")


def ms(x) -> str:
    return f"{1e3 * x:7.1f} ms"


FETCH = """async ([path, body]) => {
  const t = performance.now();
  const r = await fetch(path, {method: "POST", headers: {"Content-Type": "application/json"}, body: JSON.stringify(body)});
  const o = await r.json();
  return [performance.now() - t, r.status, o.flow || (o.refusal && ("refused:" + o.refusal.check)), !!o.preview_png_base64];
}"""


def main() -> dict:
    import urllib.request

    from playwright.sync_api import sync_playwright

    if not Path(CHROMIUM).exists():
        raise SystemExit(f"{CHROMIUM} is missing (make setup installs it): the page is measured in the browser")
    ws = sample_workspace()
    proc, url, t_start = start_server(ws)
    res = {}
    try:
        print(f"server: {url} (started, workspace validated and warmed up, in {t_start:.1f} s)")
        info = json.loads(urllib.request.urlopen(url + "api/workspace").read())
        g = info["grid"]
        print(f"station {info['station']}: DEM/DOM {g['n_north']} x {g['n_east']} cells of {g['cell_m']} m, "
              f"{len(info['navcam'])} navcam pairs {info['navcam'][0]['width_px']} px")
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
            try:
                # ------------------------------------------------------------ first paint
                fp = []
                for _ in range(5):
                    ctx = browser.new_context(viewport={"width": 1400, "height": 900})  # empty cache each time
                    page = ctx.new_page()
                    page.goto(url)
                    page.wait_for_function("window.mastaim && window.mastaim.firstPaintMs !== null", timeout=30000)
                    fp.append(page.evaluate("window.mastaim.firstPaintMs") / 1e3)
                    ctx.close()
                base = []
                for _ in range(5):
                    t0 = time.perf_counter()
                    for path in ("", "api/workspace", info["dom_url"].lstrip("/")):
                        urllib.request.urlopen(url + path).read()
                    base.append(time.perf_counter() - t0)
                res["first_paint_s"] = float(np.median(fp))
                print(f"first paint of the DOM view : median {ms(np.median(fp))}  max {ms(max(fp))}  (goal < 2 s) "
                      f"{'PASS' if max(fp) < 2 else 'FAIL'}")
                print(f"  baseline, page + workspace + DOM PNG over HTTP, no browser: {ms(np.median(base))}  "
                      f"(first paint / baseline {np.median(fp) / np.median(base):.1f}x)")
                page = browser.new_page(viewport={"width": 1400, "height": 900})
                page.goto(url)
                page.wait_for_function("window.mastaim && window.mastaim.ready", timeout=30000)
                # ------------------------------------------------------------ pick round trip
                session = Session(ws)
                ter = session.view().terrain
                ok = np.isfinite(ter.dem) & (ter.filled == 0)
                ii, jj = np.nonzero(ok)
                rng = np.random.default_rng(7)
                pts = [(float(g["n_north"] - 1 - ii[k]), float(jj[k])) for k in rng.choice(len(ii), 40, replace=False)]
                http_s, local_s, flows = [], [], {}
                for k, (r, c) in enumerate(pts):
                    body = {"id": f"bench_{k}", "dom_px": [r, c], "range_m": [1.5, 6.0]}
                    dt, status, flow, _ = page.evaluate(FETCH, ["/api/pick", body])
                    assert status == 200, (status, body)
                    http_s.append(dt / 1e3)
                    flows[flow] = flows.get(flow, 0) + 1
                    t0 = time.perf_counter()
                    session.evaluate(Target.model_validate(body))
                    local_s.append(time.perf_counter() - t0)
                res["pick_s"] = float(np.median(http_s))
                print(f"pick round trip ({len(pts)} DOM clicks: {flows}):")
                print(f"  page fetch POST /api/pick : median {ms(np.median(http_s))}  p90 {ms(np.percentile(http_s, 90))}  "
                      f"(goal < 300 ms) {'PASS' if np.percentile(http_s, 90) < 0.3 else 'FAIL'}")
                print(f"  baseline in process       : median {ms(np.median(local_s))}  (page / in process "
                      f"{np.median(http_s) / np.median(local_s):.2f}x)")
                # a real click on the DOM view, until the panel shows the range
                n, e = ter.dom_px_to_ne(*pts[1])
                clicks = []
                for _ in range(5):
                    page.evaluate("document.querySelector('#pick-out').innerHTML = ''")
                    xy = page.evaluate(f"window.mastaim.siteToPage({n}, {e})")
                    t0 = time.perf_counter()
                    page.mouse.click(xy["x"], xy["y"])
                    page.wait_for_function("document.querySelector('#pick-out').textContent.includes('flow') || "
                                           "document.querySelector('#pick-out').textContent.includes('no command')")
                    clicks.append(time.perf_counter() - t0)
                print(f"  click to panel (mouse)    : median {ms(np.median(clicks))}")
                r, c = pts[0]
                t0 = time.perf_counter()
                cli = subprocess.run([sys.executable, "-m", "pipeline.app.cli", "pick", str(ws), "--dom-px", str(r), str(c),
                                      "--id", "bench_cli"], cwd=REPO, env={**os.environ, "PYTHONPATH": str(REPO)},
                                     capture_output=True, text=True)
                t_cli = time.perf_counter() - t0
                print(f"  baseline mastaim pick CLI : {ms(t_cli)} per pick (exit {cli.returncode}; a page click is "
                      f"{t_cli / np.median(http_s):.0f}x faster)")
                # ------------------------------------------------------------ aim + preview
                sheet = json.loads(urllib.request.urlopen(url + "api/sheet.json").read())
                bodies = [{"id": cm["target_id"], "site_ned_m": cm["target"]["site_ned_m"],
                           "range_m": cm["allowed_range_m"]} for cm in sheet["commands"]]
                aim_s, aim_local = [], []
                for _ in range(3):
                    for b in bodies:
                        dt, status, flow, has_preview = page.evaluate(FETCH, ["/api/aim", b])
                        assert status == 200 and has_preview, (status, flow, b)
                        aim_s.append(dt / 1e3)
                        t0 = time.perf_counter()
                        session.aim(Target.model_validate(b))
                        aim_local.append(time.perf_counter() - t0)
                res["aim_preview_s"] = float(np.median(aim_s))
                print(f"aim + preview ({len(bodies)} commanded targets x 3, 512 x 512 view from the DEM + DOM):")
                print(f"  page fetch POST /api/aim  : median {ms(np.median(aim_s))}  p90 {ms(np.percentile(aim_s, 90))}  "
                      f"(goal < 1.5 s) {'PASS' if np.percentile(aim_s, 90) < 1.5 else 'FAIL'}")
                print(f"  baseline in process       : median {ms(np.median(aim_local))}  (page / in process "
                      f"{np.median(aim_s) / np.median(aim_local):.2f}x)")
            finally:
                browser.close()
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    return res


if __name__ == "__main__":
    main()
