"""``mastaim serve`` in a real browser: Debian's headless Chromium (/usr/bin/chromium) driven by Playwright.

The server is the real command on a free loopback port; the page clicks a
visible ground point on the DOM, the panel must show the range the day's sheet
has for that point and, after "Aim", its mast command and the predicted MSCam
view; the page fetches nothing but the server.  The screenshot is kept at
``out/test-artifacts/serve_pick.png`` (ignored by git).  ``make setup`` installs
Chromium (.ci/ensure-system-deps); in CI a missing browser is a failure, not a skip.
"""

from __future__ import annotations

import base64
import contextlib
import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.conftest import REPO, SHARED
from tests.test_day_pipeline import copy_ws

CHROMIUM = Path("/usr/bin/chromium")
# the flags this machine needs: no sandbox as root, no GPU, and no background connections to the closed network
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync"]
ARTIFACTS = REPO / "out" / "test-artifacts"


@contextlib.contextmanager
def _open_page(url: str, requests: list[str] | None = None):
    """Chromium on the page at ``url``, ready (``window.mastaim.ready``): (page, the page's script errors); the
    requests it makes are appended to ``requests`` when given."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), headless=True, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 900})
            if requests is not None:
                page.on("request", lambda r: requests.append(r.url))
            errors: list[str] = []
            page.on("pageerror", lambda exc: errors.append(str(exc)))
            page.goto(url)
            page.wait_for_function("window.mastaim && window.mastaim.ready", timeout=20000)
            yield page, errors
        finally:
            browser.close()


def _browser_or_skip():
    why = None
    if importlib.util.find_spec("playwright") is None:
        why = "the Python package playwright is not installed (pip install -r requirements.lock)"
    if why is None and not (CHROMIUM.is_file() and os.access(CHROMIUM, os.X_OK)):
        why = f"{CHROMIUM} is missing (Debian package chromium; make setup installs it)"
    if why is not None:
        if os.environ.get("CI"):
            pytest.fail(f"browser test cannot run in CI: {why}")
        pytest.skip(why)


@pytest.fixture
def server(mini_runs, tmp_path):
    """``mastaim serve`` on a copy of the mini station A, port 0 (a free one, printed), loopback."""
    yield from _serve(copy_ws(mini_runs["root"] / "A", tmp_path / "A"))


def _serve(ws: Path, *more: str):
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen([sys.executable, "-m", "pipeline.app.cli", "serve", str(ws), "--port", "0", *more], cwd=REPO,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    url, lines, t0 = None, [], time.monotonic()
    try:
        while url is None and time.monotonic() - t0 < 90:
            line = proc.stdout.readline()
            if not line:
                break
            lines.append(line)
            m = re.search(r"serving on (http://127\.0\.0\.1:\d+/)", line)
            url = m.group(1) if m else None
        assert url, "the server did not start:\n" + "".join(lines)
        yield url, ws
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def test_click_a_ground_point_on_the_dom_and_aim_it(server):
    _browser_or_skip()

    url, ws = server
    sheet = json.loads((ws / "sheet.json").read_text())
    # a visible ground point: a soil target the day commanded from here
    c = next(c for c in sheet["commands"] if c["target_id"] == "soil_mid")
    n, e, _ = c["target"]["site_ned_m"]
    requests: list[str] = []
    with _open_page(url, requests) as (page, errors):
        lefts = len(list(Path(json.loads((ws / "request.json").read_text())["station"], "navcam").glob("*_left.png")))
        assert page.locator("#strip figure").count() == lefts and page.locator("#tabs button").count() == 2 + lefts
        assert page.locator("#targets li[data-status=commanded]").count() == len(sheet["commands"])
        # zoom in on the point (wheel over it), so a click lands within a few centimetres
        xy = page.evaluate(f"window.mastaim.siteToPage({n}, {e})")
        k0 = page.evaluate("window.mastaim.viewer.k")
        page.mouse.move(xy["x"], xy["y"])
        page.mouse.wheel(0, -600)
        page.wait_for_function(f"window.mastaim.viewer.k > {k0} * 1.5")
        xy = page.evaluate(f"window.mastaim.siteToPage({n}, {e})")
        page.mouse.click(xy["x"], xy["y"])
        page.wait_for_selector("[data-testid=range]")
        shown = float(page.text_content("[data-testid=range]"))
        assert 0 <= abs(shown - c["range_m"]) < 0.02, (shown, c["range_m"])
        assert page.text_content("[data-testid=flow]") == "same-station"
        assert "DOM row" in page.text_content("[data-testid=pick-out]")
        assert page.text_content("[data-testid=visibility]").startswith("clear")
        page.click("[data-testid=aim]")
        page.wait_for_selector("[data-testid=command]")
        yaw, pitch = map(float, re.findall(r"-?\d+\.\d+", page.text_content("[data-testid=command]")))
        assert abs(yaw - c["mast"]["yaw_deg"]) < 0.05 and abs(pitch - c["mast"]["pitch_deg"]) < 0.05
        assert page.text_content("[data-testid=windows]").startswith(", ".join(map(str, c["mscam"]["roi_windows"])))
        page.wait_for_function("document.querySelector('#preview').naturalWidth === 512")
        page.click(f"#targets li[data-id={c['target_id']}]")  # select it: its ROI footprint is drawn
        page.evaluate("document.querySelector('aside').scrollTop = 0")
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        shot = ARTIFACTS / "serve_pick.png"
        page.screenshot(path=str(shot))
        assert not errors, errors
    assert shot.stat().st_size > 50_000
    shutil.copy(shot, ws.parent / shot.name)  # beside the test's workspace too
    foreign = [u for u in requests if not (u.startswith(url) or u.startswith("data:"))]
    assert requests and not foreign, foreign  # nothing fetched from the network


REAL_PAIR = SHARED / "real" / "msl_navcam_pair_sol1431"
REAL_LEFT = REAL_PAIR / "NLB_524534514EDR_F0562034NCAM00280M_.jpeg"


@pytest.fixture
def real_server(tmp_path):
    """The real sol-1431 Navcam pair imported (mastaim import-pair's code: no label, angles estimated), its terrain
    (stereo, cloud, dem: all the page needs), and ``mastaim serve`` on it."""
    if not REAL_LEFT.is_file():
        pytest.skip(f"the real Navcam pair is not there: {REAL_PAIR} (../shared/real beside the repository)")
    _browser_or_skip()
    from pipeline.app.day import make_request, run_stages
    from pipeline.tools.labels.real_pair import import_real_pair

    import_real_pair(REAL_LEFT, REAL_PAIR / REAL_LEFT.name.replace("NLB_", "NRB_"), tmp_path / "st", sol=1431,
                     station_id="sol1431")
    run_stages(make_request(tmp_path / "st", until="dem"), tmp_path / "ws")
    yield from _serve(tmp_path / "ws")


def test_the_page_opens_on_the_real_station_with_its_navcam_images_as_tabs(real_server):
    """A real station (no MSCam, no targets): the page opens, the navcam tab shows the real left image pixel for
    pixel (the sol-1431 JPEG as decoded), its mast angles are marked estimated."""
    import cv2
    import numpy as np

    url, _ = real_server
    real = cv2.imread(str(REAL_LEFT), cv2.IMREAD_GRAYSCALE)
    with _open_page(url) as (page, errors):
        assert page.locator("#tabs button").all_text_contents() == ["DOM", "Hillshade", "navcam 000"]
        assert page.locator("#strip figure").count() == 1
        assert "(est.)" in page.text_content("#strip figure figcaption")
        assert page.text_content("[data-testid=estimated]") == "angles estimated"
        assert "navcam pair 000 yaw_deg/pitch_deg" in page.get_attribute("[data-testid=estimated]", "title")
        page.click("#tabs button[data-key='navcam:000']")
        page.wait_for_function("window.mastaim.viewer.scene && window.mastaim.viewer.scene.kind === 'navcam'")
        # the image the tab shows, read back from the browser's decoded copy (grey: R = G = B)
        shown = page.evaluate("""() => {
            const img = window.mastaim.viewer.scene.img, c = document.createElement('canvas');
            c.width = img.naturalWidth; c.height = img.naturalHeight;
            const g = c.getContext('2d'); g.drawImage(img, 0, 0);
            const d = g.getImageData(0, 0, c.width, c.height).data, out = new Uint8Array(c.width * c.height);
            for (let i = 0; i < out.length; i++) out[i] = d[4 * i];
            let s = "";
            for (let i = 0; i < out.length; i += 0x8000) s += String.fromCharCode.apply(null, out.subarray(i, i + 0x8000));
            return {w: c.width, h: c.height, b64: btoa(s)};
        }""")
        assert (shown["w"], shown["h"]) == (1024, 1024)
        px = np.frombuffer(base64.b64decode(shown["b64"]), np.uint8).reshape(1024, 1024)
        assert np.array_equal(px, real), np.abs(px.astype(int) - real).max()
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(ARTIFACTS / "serve_real_navcam.png"))
        assert not errors, errors


@pytest.fixture
def traverse_server(mini_runs, tmp_path):
    """The mini stations A, B as a traverse with its products, ``mastaim serve A --traverse DIR`` (the reference
    workspaces, read only: the test neither saves nor builds)."""
    from tests.test_serve import mini_traverse_folder

    _browser_or_skip()
    folder = mini_traverse_folder(mini_runs, tmp_path / "traverse")
    for served in _serve(mini_runs["root"] / "A", "--traverse", str(folder)):
        yield (*served, folder)


def test_the_traverse_switcher_path_and_a_hand_over_from_the_earlier_station(traverse_server, mini_runs):
    """The page on A shows the traverse's station switcher and the path (drawn on the DOM: the path's colour
    under it); switching to B opens B's workspace; A's targets are listed with their status; "Hand over" on
    A's soil_far shows mastaim traverse-handoff's command (its yaw, pitch and chain), on rock_near the refusal's
    reason."""

    from pipeline.app.traverse_handoff import handoffs_to

    url, _, folder = traverse_server
    ref = handoffs_to(folder, "B", ["soil_far"], save=False)
    (cmd,) = ref.commands
    a_sheet = json.loads((mini_runs["root"] / "A" / "sheet.json").read_text())
    with _open_page(url) as (page, errors):
        assert page.locator("#traverse-panel").is_visible()
        assert page.locator("#stations button").all_text_contents() == ["A", "B"]
        assert page.get_attribute("#stations button.on", "data-station") == "A"
        page.click("#stations button[data-station=B]")  # switch: the page reloads on B's workspace
        page.wait_for_function("window.mastaim && window.mastaim.ready && window.mastaim.traverse "
                               "&& window.mastaim.traverse.current === 'B'", timeout=20000)
        assert page.text_content("#ws-title").startswith("station B")
        assert page.get_attribute("#stations button.on", "data-station") == "B"
        # the path is drawn: the path's orange on the canvas somewhere between the two stations
        drawn = page.evaluate("""() => {
            const T = window.mastaim.traverse, v = window.mastaim.viewer, g = v.c.getContext('2d');
            const dpr = window.devicePixelRatio || 1, [a, b] = T.path_ne_m;
            let hits = 0;
            for (let t = 0.05; t < 0.96; t += 0.05) {
                const n = a[0] + t * (b[0] - a[0]), e = a[1] + t * (b[1] - a[1]);
                const [x, y] = v.toScreen(e, -n);
                if (x < 2 || y < 2 || x > v.c.clientWidth - 3 || y > v.c.clientHeight - 3) continue;
                const d = g.getImageData(Math.round(x * dpr) - 1, Math.round(y * dpr) - 1, 3, 3).data;
                for (let i = 0; i < d.length; i += 4)
                    if (d[i] > 200 && d[i + 1] > 130 && d[i + 1] < 200 && d[i + 2] < 90) { hits++; break; }
            }
            return hits;
        }""")
        assert drawn >= 3, drawn
        earlier = {li.get_attribute("data-id"): li.get_attribute("data-status")
                   for li in page.locator("#earlier li").all()}
        assert earlier == {**{c["target_id"]: "commanded" for c in a_sheet["commands"]},
                           **{r["target_id"]: "refused" for r in a_sheet["refused"]}}
        page.click("#earlier li[data-id=soil_far] [data-testid=handover]")
        page.wait_for_selector("[data-testid=handover-command]", timeout=30000)
        yaw, pitch = map(float, re.findall(r"-?\d+\.\d+", page.text_content("[data-testid=handover-command]")))
        assert abs(yaw - cmd.mast.yaw_deg) < 1e-4 and abs(pitch - cmd.mast.pitch_deg) < 1e-4, (yaw, pitch, cmd.mast)
        assert page.text_content("[data-testid=handover-chain]") == ref.detail["soil_far"]["chain"]
        assert "--to-station B --target soil_far" in page.text_content("[data-testid=handover-cli]")
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(ARTIFACTS / "serve_traverse.png"))
        page.click("#earlier li[data-id=rock_near] [data-testid=handover]")
        page.wait_for_selector("[data-testid=handover-refusal]")
        assert "no earlier out-of-range target 'rock_near'" in page.text_content("[data-testid=handover-refusal]")
        assert not errors, errors
    assert not (folder / "handoffs").exists()  # the page shows the hand-off; the verb writes it
