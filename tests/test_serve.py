"""``mastaim serve``: the picking page's HTTP API, in process (FastAPI TestClient) on copies of the mini workspaces.

A click is a Target (dom_px / navcam / site) through the pick and aim stages' own
code: the page's answers equal the day's sheet for the same point, its heights
sit within a band of the synthetic truth, bad requests get a 4xx with the
reason, saves and sheet builds write only inside the workspace and respect its
lock.
"""

from __future__ import annotations

import base64
import functools
import json
import re
import shutil
import socket
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from fastapi.testclient import TestClient
from scipy.interpolate import RegularGridInterpolator
from typer.testing import CliRunner

from pipeline.app.cli import app as cli_app
from pipeline.app.server.api import STATIC, create_app
from pipeline.app.server.session import Session
from pipeline.formats.geotiff import read_geotiff
from pipeline.inputs.settings import PickSettings
from pipeline.products.terrain import TerrainProducts
from pipeline.run.lock import WorkspaceLock
from tests.test_day_pipeline import copy_ws, tree_digest


def client_for(ws: Path) -> TestClient:
    return TestClient(create_app(Session(ws)))


@functools.lru_cache(maxsize=None)
def dem_grid(ws: Path):
    return read_geotiff(ws / "stages" / "dem" / "dem.tif")[1]


def dom_px(ws: Path, n: float, e: float) -> list[float]:
    """(row, col) of site (N, E) on the workspace's DOM (the page's own conversion, written out)."""
    g = dem_grid(ws)
    return [g.n_north - 1 - (n - g.north0_m) / g.cell_m, (e - g.east0_m) / g.cell_m]


def sheet_of(ws: Path) -> dict:
    return json.loads((ws / "sheet.json").read_text())


@pytest.fixture(scope="module")
def ws_a(mini_runs, tmp_path_factory) -> Path:
    """A read-only copy of the mini station A's workspace (tests that write make their own)."""
    return copy_ws(mini_runs["root"] / "A", tmp_path_factory.mktemp("serve") / "A")


@pytest.fixture(scope="module")
def api_a(ws_a) -> TestClient:
    return client_for(ws_a)


@pytest.fixture
def ws_w(mini_runs, tmp_path) -> Path:
    """A writable copy of A inside ``tmp_path/ws``; everything else under tmp_path is watched."""
    (tmp_path / "outside").mkdir()
    (tmp_path / "outside" / "witness.txt").write_text("nothing may change here\n")
    return copy_ws(mini_runs["root"] / "A", tmp_path / "ws")


# ------------------------------------------------------------------------------------------ what the page shows
def test_workspace_images_and_openapi_cover_the_page(api_a, ws_a, mini_runs):
    info = api_a.get("/api/workspace").json()
    g = TerrainProducts.load(ws_a).grid
    assert info["station"] == "A" and info["grid"]["n_north"] == g.n_north and info["grid"]["cell_m"] == g.cell_m
    (n0, e0), (n1, e1) = info["data_extent_ne_m"]
    assert g.north0_m <= n0 < n1 <= g.north[-1] and g.east0_m <= e0 < e1 <= g.east[-1]
    pairs = [p.name[:3] for p in sorted((mini_runs["build"] / "A" / "navcam").glob("*_left.png"))]
    assert [n["pair"] for n in info["navcam"]] == pairs  # every navcam left image of the station
    for n in info["navcam"]:
        full = cv2.imdecode(np.frombuffer(api_a.get(n["url"]).content, np.uint8), cv2.IMREAD_UNCHANGED)
        thumb = cv2.imdecode(np.frombuffer(api_a.get(n["thumb_url"]).content, np.uint8), cv2.IMREAD_UNCHANGED)
        assert full.shape == (n["height_px"], n["width_px"]) and max(thumb.shape) == 256
    for which in ("dom", "hillshade"):
        r = api_a.get(f"/api/images/{which}.png")
        img = cv2.imdecode(np.frombuffer(r.content, np.uint8), cv2.IMREAD_UNCHANGED)
        assert r.headers["content-type"] == "image/png" and img.shape[:2] == (g.n_north, g.n_east)
    spec = api_a.get("/openapi.json").json()
    used = set(re.findall(r"[`\"](/api/[a-z./]+)", (STATIC / "app.js").read_text()))
    documented = {re.sub(r"\{[a-z_]+\}", "", p) for p in spec["paths"]}
    assert used and all(any(u.startswith(d.rstrip("/")) or d.startswith(u) for d in documented) for u in used), \
        (used, documented)
    for path in ("/api/pick", "/api/aim", "/api/preview", "/api/targets", "/api/sheet", "/api/sheet.json"):
        assert path in spec["paths"]
    assert api_a.get("/docs").status_code == 404  # the docs page would load its scripts from a CDN


def test_targets_carry_their_status_reason_and_footprint(api_a, ws_a):
    ts = {t["id"]: t for t in api_a.get("/api/targets").json()}
    sheet = sheet_of(ws_a)
    assert {c["target_id"] for c in sheet["commands"]} == {i for i, t in ts.items() if t["status"] == "commanded"}
    for c in sheet["commands"]:
        t = ts[c["target_id"]]
        assert t["command"]["yaw_deg"] == c["mast"]["yaw_deg"] and t["command"]["roi_windows"] == c["mscam"]["roi_windows"]
        fp = np.array(t["footprint_ne_m"])
        # the ROI block's footprint surrounds the target, decimetres to a metre across at 2-4 m
        assert len(fp) >= 12 and 0 < np.linalg.norm(fp.mean(0) - np.array(t["site_ned_m"][:2])) < 0.2
        assert 0.05 < np.ptp(fp, axis=0).max() < 2.0
    far = ts["soil_far"]
    assert far["status"] == "refused" and far["refusal"]["check"] == "science_range"
    assert far["refusal"]["advice"].startswith("cross-station flow") and far["site_ned_m"] is not None


# ------------------------------------------------------------------------------------------ picking
def test_a_dom_click_is_the_days_pick_of_that_point(api_a, ws_a):
    """Clicking the DOM where a sheet target lies answers the sheet's point, range, flow and command."""
    sheet = sheet_of(ws_a)
    done = 0
    for c in sheet["commands"]:
        if c["target"]["picked_by"] != "site_ned_m":
            continue
        n, e, d = c["target"]["site_ned_m"]
        body = {"id": c["target_id"], "dom_px": dom_px(ws_a, n, e), "range_m": c["allowed_range_m"]}
        o = api_a.post("/api/pick", json=body).json()
        assert o["picked"]["picked_by"] == "dom_px" and o["flow"] == "same_station" and o["refusal"] is None
        assert np.allclose(o["picked"]["site_ned_m"], [n, e, d], atol=1e-6)
        assert abs(o["height_m"] + d) < 1e-6 and o["picked"]["sigma_m"] > 0
        assert abs(o["range_m"] - c["range_m"]) < 1e-6 and o["visibility"]["clear"]
        a = api_a.post("/api/aim", json=body, params={"preview": "false"}).json()
        assert abs(a["command"]["mast"]["yaw_deg"] - c["mast"]["yaw_deg"]) < 1e-6
        assert abs(a["command"]["mast"]["pitch_deg"] - c["mast"]["pitch_deg"]) < 1e-6
        assert a["command"]["mscam"]["roi_windows"] == c["mscam"]["roi_windows"]
        assert a["command"]["aiming_error"]["three_sigma_deg"] == pytest.approx(c["aiming_error"]["three_sigma_deg"])
        done += 1
    assert done >= 2


@pytest.mark.parametrize("station", ["A", "B"])
def test_dom_click_heights_lie_within_a_band_of_the_truth(mini_runs, station):
    """Ground points clicked on the DOM: the shown point against the synthetic terrain (never read by the page),
    moved from the station's DEM frame (its telemetry pose) into the truth's through the station's true pose: at
    B the odometry's error is the displacement's business, not the click's."""
    from pipeline.geometry.frames import T_site_rover_from_pose, transform_points
    from pipeline.inputs.station import Station

    ws = mini_runs["root"] / station
    pose = yaml.safe_load((mini_runs["build"] / station / "truth" / "pose.yaml").read_text())
    T_truth_dem = T_site_rover_from_pose(pose["position_ned_m"], pose["heading_deg"], pose["pitch_deg"],
                                         pose["roll_deg"]) @ np.linalg.inv(Station.open(mini_runs["build"] / station).T_site_rover())
    api = client_for(ws)
    true_dem, tg, _ = read_geotiff(mini_runs["build"] / station / "truth" / "dem.tif")
    ter = TerrainProducts.load(ws)
    rng = np.random.default_rng(3)
    # measured ground the pick can place (its sigma_z under the pick's limit: the mini's far field is not)
    ok = np.isfinite(ter.dem) & (ter.filled == 0) & (ter.sigma_z <= PickSettings().max_sigma_z_m)
    ii, jj = np.nonzero(ok)
    shown = []
    for k in rng.choice(len(ii), 24, replace=False):
        n, e = ter.grid.north[ii[k]], ter.grid.east[jj[k]]
        o = api.post("/api/pick", json={"id": "g", "dom_px": dom_px(ws, n, e)}).json()
        if o["picked"] is not None:
            assert o["height_m"] == pytest.approx(-o["picked"]["site_ned_m"][2])
            shown.append(o["picked"]["site_ned_m"])
    p_truth = transform_points(T_truth_dem, np.array(shown))
    true_h = RegularGridInterpolator((tg.north, tg.east), true_dem)(p_truth[:, :2])  # the true surface, rocks included
    errs = -p_truth[:, 2] - true_h
    errs = np.abs(errs)
    assert len(errs) >= 20
    assert 0 < np.median(errs) < 0.02 and np.percentile(errs, 90) < 0.06, np.round(errs, 3)


def test_a_navcam_click_goes_through_the_disparity(api_a, ws_a, mini_runs):
    st = yaml.safe_load((mini_runs["build"] / "A" / "targets.yaml").read_text())
    nav = next(t for t in st["targets"] if "navcam" in t)
    c = next(c for c in sheet_of(ws_a)["commands"] if c["target_id"] == nav["id"])
    o = api_a.post("/api/pick", json={"id": nav["id"], "navcam": nav["navcam"], "range_m": nav["range_m"]}).json()
    assert o["picked"]["picked_by"] == "navcam"
    assert np.allclose(o["picked"]["site_ned_m"], c["target"]["site_ned_m"], atol=1e-6)
    assert abs(o["range_m"] - c["range_m"]) < 1e-6
    # the point projects back onto the clicked pixel of its own image (through the disparity and the mast chain)
    u, v = o["navcam_px"][nav["navcam"]["pair"]]
    assert 0 < np.hypot(u - nav["navcam"]["u"], v - nav["navcam"]["v"]) < 1.0


def test_out_of_range_is_the_cross_station_flow_with_the_aim_stages_advice(api_a, ws_a):
    ref = next(r for r in sheet_of(ws_a)["refused"] if r["check"] == "science_range")
    t = yaml.safe_load(Path(json.loads((ws_a / "request.json").read_text())["station"], "targets.yaml").read_text())
    tgt = next(x for x in t["targets"] if x["id"] == ref["target_id"])
    o = api_a.post("/api/pick", json={"id": tgt["id"], "site_ned_m": tgt["site_ned_m"], "range_m": tgt["range_m"]}).json()
    assert o["flow"] == "cross_station" and o["refusal"]["check"] == "science_range"
    assert o["advice"]["text"] == ref["advice"]  # the aim stage's suggest_station, same terrain, same answer
    shown = float(re.search(r"is ([0-9.]+) m from the target", ref["reason"]).group(1))
    assert tgt["range_m"][1] < o["range_m"] and abs(o["range_m"] - shown) < 0.006
    a = api_a.post("/api/aim", json={"id": tgt["id"], "site_ned_m": tgt["site_ned_m"], "range_m": tgt["range_m"]}).json()
    assert a["command"] is None and a["preview_png_base64"] is None
    r = api_a.post("/api/preview", json={"id": tgt["id"], "site_ned_m": tgt["site_ned_m"], "range_m": tgt["range_m"]})
    assert r.status_code == 422 and "science_range" in r.json()["detail"]


def test_the_preview_is_the_reports_mscam_view(api_a, ws_a):
    """The page renders the MSCam view with the report stage's code: same command, same picture."""
    c = next(c for c in sheet_of(ws_a)["commands"] if c["target"]["picked_by"] == "site_ned_m")
    n, e, _ = c["target"]["site_ned_m"]
    body = {"id": c["target_id"], "dom_px": dom_px(ws_a, n, e), "range_m": c["allowed_range_m"]}
    a = api_a.post("/api/aim", json=body).json()
    mine = cv2.imdecode(np.frombuffer(base64.b64decode(a["preview_png_base64"]), np.uint8), cv2.IMREAD_COLOR)
    report = cv2.imread(str(ws_a / "stages" / "report" / f"mscam_{c['target_id']}.png"), cv2.IMREAD_COLOR)
    assert mine.shape == report.shape == (512, 512, 3)
    assert np.abs(mine.astype(int) - report.astype(int)).mean() < 0.5
    png = api_a.post("/api/preview", json=body)
    assert png.headers["content-type"] == "image/png" and png.content == base64.b64decode(a["preview_png_base64"])
    g = mine[:, :, 1].astype(int) - mine[:, :, 0]  # the green ROI block is drawn where the command says
    u0, u1, v0, v1 = (np.array(c["mscam"]["block"]["edges_px"]) + 0.5) / 4
    rows = np.nonzero((g > 150).sum(1) > 40)[0]
    assert abs(rows.min() - v0) <= 2 and abs(rows.max() - (v1 - 1)) <= 2


@pytest.mark.parametrize("body,status,needle", [
    ({"id": "x", "dom_px": [1e6, 3.0]}, 400, "outside the DOM"),
    ({"id": "x", "navcam": {"pair": "999", "u": 10, "v": 10}}, 400, "no navcam pair '999'"),
    ({"id": "x", "navcam": {"pair": "000", "u": 10, "v": 5000}}, 400, "outside the 512x512 px"),
    ({"id": "../etc", "dom_px": [10, 10]}, 422, "body.id: String should match pattern"),  # the safe-id type
    ({"id": "x", "dom_px": [10, 10], "site_ned_m": [0, 0, 0]}, 422, "give exactly one of"),
    ({"id": "x", "dom_px": [10, 10], "range_m": [5, 2]}, 422, "needs min < max"),
    ({"id": "x", "dom_px": [10, "a"]}, 422, "dom_px.1"),
    ({"dom_px": [10, 10]}, 422, "id"),
])
def test_bad_requests_get_a_4xx_with_the_reason(api_a, body, status, needle):
    for path in ("/api/pick", "/api/aim", "/api/targets"):
        r = api_a.post(path, json=body)
        assert r.status_code == status, (path, r.text)
        assert needle in r.json()["detail"] and "\n" not in r.json()["detail"]


def test_unknown_things_are_404_and_a_refused_pick_is_an_answer(api_a):
    assert api_a.get("/api/navcam/999/left.png").status_code == 404
    assert api_a.get("/api/images/dem.png").status_code == 404
    assert api_a.delete("/api/targets/no_such").status_code == 404
    assert api_a.post("/api/pick", content=b"not json", headers={"content-type": "application/json"}).status_code == 422
    # a click where the navcams saw nothing: the pick stage refuses it, the page says why (200, no point)
    o = api_a.post("/api/pick", json={"id": "x", "dom_px": [0, 0]}).json()
    assert o["picked"] is None and o["refusal"]["check"] == "pick" and "no data" in o["refusal"]["reason"]


# ------------------------------------------------------------------------------------------ writing
def test_save_then_build_the_sheet_writes_only_inside_the_workspace(ws_w, mini_runs, tmp_path):
    station = mini_runs["build"] / "A"
    before_outside = tree_digest(tmp_path / "outside")
    before_station = tree_digest(station)
    before_ref = tree_digest(mini_runs["root"] / "A")
    api = client_for(ws_w)
    sheet0 = sheet_of(ws_w)
    n, e, _ = next(c for c in sheet0["commands"] if c["target_id"] == "soil_mid")["target"]["site_ned_m"]
    body = {"id": "new_soil", "dom_px": dom_px(ws_w, n + 0.3, e - 0.2), "range_m": [1.5, 6.0], "note": "from the page"}
    r = api.post("/api/targets", json=body)
    assert r.status_code == 201, r.text
    saved = r.json()
    day = yaml.safe_load((ws_w / "day_targets.yaml").read_text())["targets"]
    assert [t["id"] for t in day] == [t.id for t in Session(ws_w).view().ctx.targets] + ["new_soil"] == saved["day_targets"]
    assert day[-1]["dom_px"] == body["dom_px"]  # saved as picked: the day's pick stage resolves it again
    assert api.post("/api/targets", json=body).status_code == 409  # the id is taken
    assert api.post("/api/targets", json=body, params={"replace": "true"}).status_code == 201
    ts = {t["id"]: t for t in api.get("/api/targets").json()}
    assert ts["new_soil"]["status"] == "saved" and ts["new_soil"]["history"][-1]["station"] == "A"
    assert api.get("/api/workspace").json()["sheet_stale"]
    aimed = api.post("/api/aim", json=body, params={"preview": "false"}).json()["command"]

    built = api.post("/api/sheet").json()
    assert "new_soil" in built["commands"]
    assert built["stages"]["stereo"] == built["stages"]["dem"] == "fresh" and built["stages"]["pick"] == "ran"
    sheet = json.loads(api.get("/api/sheet.json").content)
    assert "attachment" in api.get("/api/sheet.json").headers["content-disposition"]
    c = next(c for c in sheet["commands"] if c["target_id"] == "new_soil")
    assert c["mast"] == aimed["mast"] and c["target"]["picked_by"] == "dom_px"
    assert "new_soil" in api.get("/api/sheet.txt").text
    req = json.loads((ws_w / "request.json").read_text())
    assert req["targets"] == str((ws_w / "day_targets.yaml").resolve())
    ts = {t["id"]: t for t in api.get("/api/targets").json()}
    assert ts["new_soil"]["status"] == "commanded" and ts["new_soil"]["footprint_ne_m"]
    assert not api.get("/api/workspace").json()["sheet_stale"]
    assert api.delete("/api/targets/new_soil").json()["day_targets"] == [t["id"] for t in day[:-1]]
    # nothing outside the workspace changed: the archive, the reference workspace, the rest of tmp
    assert tree_digest(station) == before_station and tree_digest(mini_runs["root"] / "A") == before_ref
    assert tree_digest(tmp_path / "outside") == before_outside
    assert sorted(p.name for p in tmp_path.iterdir()) == ["outside", "ws"]


def test_the_workspace_lock_is_respected(ws_w):
    api = client_for(ws_w)
    before = tree_digest(ws_w)
    body = {"id": "locked_out", "dom_px": [300.0, 500.0]}
    with WorkspaceLock(ws_w):  # another writer (a mastaim run, say) holds the workspace
        assert api.get("/api/workspace").json()["locked_by"]["pid"] > 0
        for r in (api.post("/api/targets", json=body), api.post("/api/sheet"), api.delete("/api/targets/rock_near")):
            assert r.status_code == 409 and "locked by another mastaim process" in r.json()["detail"]
        assert api.post("/api/pick", json=body).status_code == 200  # readers take no lock
    assert {k: v for k, v in tree_digest(ws_w).items() if k != ".lock"} == \
        {k: v for k, v in before.items() if k != ".lock"}
    assert api.get("/api/workspace").json()["locked_by"] is None
    assert api.post("/api/targets", json=body).status_code == 201


def test_handed_over_targets_at_the_next_station(mini_runs, tmp_path):
    ws = copy_ws(mini_runs["root"] / "B", tmp_path / "B")
    api = client_for(ws)
    info = api.get("/api/workspace").json()
    assert info["previous_station"] == "A"
    ts = {t["id"]: t for t in api.get("/api/targets").json()}
    sheet = sheet_of(ws)
    for r in sheet["refused"]:
        assert ts[r["target_id"]]["refusal"]["reason"] == r["reason"]
    handed = [t for t in ts.values() if t["handed_over_from"] == "A"]
    assert handed and all(t["status"] in ("handed_over", "refused") for t in handed)
    assert len(ts["soil_far"]["history"]) >= 1  # the catalogue carried its history from A
    r = api.post("/api/targets", json={"id": handed[0]["id"], "dom_px": [400.0, 400.0]})
    assert r.status_code == 409 and "handed over from station A" in r.json()["detail"]


# ------------------------------------------------------------------------------------------ the command
def test_serve_refuses_a_folder_that_is_not_a_workspace_and_a_busy_port(tmp_path, ws_a):
    runner = CliRunner()
    r = runner.invoke(cli_app, ["serve", str(tmp_path)], catch_exceptions=False)
    assert r.exit_code == 2 and "not a mastaim workspace" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        r = runner.invoke(cli_app, ["serve", str(ws_a), "--port", str(s.getsockname()[1])], catch_exceptions=False)
    assert r.exit_code == 2 and "cannot listen on 127.0.0.1" in r.stderr
    terrain_only = tmp_path / "t"
    shutil.copytree(ws_a, terrain_only, ignore=shutil.ignore_patterns(".lock"))
    shutil.rmtree(terrain_only / "stages" / "dem")
    r = runner.invoke(cli_app, ["serve", str(terrain_only)], catch_exceptions=False)
    assert r.exit_code == 2 and "no terrain yet" in r.stderr


def test_loopback_is_the_default_and_other_addresses_are_flagged():
    from pipeline.app.server import is_loopback

    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost") and is_loopback("127.3.0.1")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.0.2.7") and not is_loopback("example.org")
    serve_cmd = next(c for c in cli_app.registered_commands if c.name == "serve" or c.callback.__name__ == "serve")
    import inspect

    assert inspect.signature(serve_cmd.callback).parameters["host"].default == "127.0.0.1"


# ------------------------------------------------------------------------------------------ the traverse
def mini_traverse_folder(mini_runs, dest: Path) -> Path:
    """The mini workspaces A, B (the reference runs, read only: nothing here saves or builds) as a traverse in
    ``dest`` (B's displacement its registration), with its products (path.geojson, the mosaic)."""
    from pipeline.app.traverse import build_traverse

    build_traverse([mini_runs["root"] / s for s in "AB"], dest, loop_closures=False, register_drives=False,
                   products=True)
    return dest


@pytest.fixture(scope="module")
def traverse_ab(mini_runs, tmp_path_factory) -> Path:
    return mini_traverse_folder(mini_runs, tmp_path_factory.mktemp("serve_traverse"))


def test_the_page_shows_the_traverse_and_hands_an_earlier_target_over(traverse_ab, mini_runs):
    """On A: the stations in order, the path from the products' GeoJSON, A drawn where its DEM puts it, no earlier
    targets.  Switched to B: B's workspace, A's targets by status drawn in B's DEM frame; handing soil_far over
    gives mastaim traverse-handoff's own command (same yaw, pitch, chain), written nowhere."""
    from pipeline.app.server.traverse_view import TraverseView
    from pipeline.app.traverse_handoff import handoffs_to
    from pipeline.errors import BadInput
    from pipeline.traverse.model import Traverse

    folder = traverse_ab
    ws_a, ws_b = (mini_runs["root"] / s for s in "AB")
    s = Session(ws_a)
    api = TestClient(create_app(s, TraverseView.of(s.root, folder)))
    assert api.get("/api/workspace").json()["traverse"] == str(folder.resolve())
    t = api.get("/api/traverse").json()
    assert [x["id"] for x in t["stations"]] == ["A", "B"] and t["current"] == "A" and t["targets"] == []
    assert t["path_source"].endswith("products/path.geojson") and len(t["path_ne_m"]) == 2
    tr = Traverse.load(folder)
    for sid, st in zip("AB", t["stations"]):
        (el,) = [e for e in t["ellipses"] if e["station"] == sid]
        ring = np.array(el["ring_ne_m"])
        assert el["k_sigma"] == 3 and np.allclose(ring[:-1].mean(axis=0), st["position_ne_m"], atol=1e-6)
        assert np.isclose(np.linalg.norm(ring - st["position_ne_m"], axis=1).max(), st["ellipse_3sigma_m"][0], rtol=1e-3)
    # A on its own page: where its telemetry (its DEM's pose) puts it
    assert np.allclose(t["stations"][0]["position_ne_m"], tr.station("A").telemetry.matrix[:2, 3], atol=1e-9)
    r = api.post("/api/traverse/station", json={"station": "B"})
    assert r.status_code == 200 and r.json()["station"] == "B" and r.json()["workspace"] == str(ws_b.resolve())
    assert api.get("/api/workspace").json()["station"] == "B"
    t = api.get("/api/traverse").json()
    assert t["current"] == "B" and np.allclose(t["stations"][1]["position_ne_m"], tr.station("B").telemetry.matrix[:2, 3])
    marks = {x["id"]: x for x in t["targets"]}
    a_sheet = sheet_of(ws_a)
    assert set(marks) == {c["target_id"] for c in a_sheet["commands"]} | {r["target_id"] for r in a_sheet["refused"]}
    assert marks["soil_far"]["status"] == "refused" and marks["soil_far"]["check"] == "science_range"
    assert marks["soil_far"]["can_hand_over"] and not marks["rock_near"]["can_hand_over"]
    h = api.post("/api/traverse/handover", json={"target_id": "soil_far"}).json()
    ref = handoffs_to(folder, "B", ["soil_far"], save=False)
    (c,) = ref.commands
    assert h["command"]["mast"] == c.model_dump(mode="json")["mast"] and h["refusal"] is None
    assert h["from_station"] == "A" and h["to_station"] == "B" and h["chain"] == ref.detail["soil_far"]["chain"]
    assert h["chain"].startswith("A -[registration]-> B") and h["position"]["position_from"].startswith("this station's DOM")
    assert h["cli"] == f"mastaim traverse-handoff {folder.resolve()} --to-station B --target soil_far"
    assert not (folder / "handoffs").exists()
    r = api.post("/api/traverse/handover", json={"target_id": "rock_near"})
    assert r.status_code == 400 and r.json()["detail"].startswith("target_id: no earlier out-of-range target 'rock_near'")
    r = api.post("/api/traverse/station", json={"station": "Z"})
    assert r.status_code == 400 and r.json()["detail"] == "station: no station 'Z' in the traverse (stations: A, B)"
    with pytest.raises(BadInput, match=r"^station: no station 'Z' in the traverse \(stations: A, B\)$"):
        TraverseView(folder).info("Z")  # the page's 400 naming station (was an internal ValueError)
    r = api.post("/api/traverse/handover", json={"target": "soil_far"})
    assert r.status_code == 422 and "target_id" in r.json()["detail"]
    spec = api.get("/openapi.json").json()
    for path in ("/api/traverse", "/api/traverse/station", "/api/traverse/handover"):
        assert path in spec["paths"]
    assert {"TraverseInfo", "HandOver", "HandOverRequest"} <= set(spec["components"]["schemas"])


def test_serve_takes_the_traverse_or_the_one_the_day_was_run_with(traverse_ab, ws_a, mini_runs, tmp_path):
    """--traverse DIR must hold the workspace (bad input naming --traverse, exit 2); without it the page shows the
    traverse the day recorded (mastaim run --traverse), and none when there is none."""
    from pipeline.app.server.traverse_view import TraverseView

    r = CliRunner().invoke(cli_app, ["serve", str(ws_a), "--traverse", str(traverse_ab)], catch_exceptions=False)
    assert r.exit_code == 2 and "--traverse" in r.stderr and "holds no station of workspace" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    r = CliRunner().invoke(cli_app, ["serve", str(ws_a), "--traverse", str(tmp_path)], catch_exceptions=False)
    assert r.exit_code == 2 and "no traverse here" in r.stderr
    assert TraverseView.of(ws_a, None) is None
    assert client_for(ws_a).get("/api/traverse").status_code == 404
    ws_b = mini_runs["root"] / "B"
    req = json.loads((ws_b / "request.json").read_text())
    recorded = tmp_path / "B"
    shutil.copytree(ws_b, recorded, ignore=shutil.ignore_patterns(".lock"))
    (recorded / "request.json").write_text(json.dumps({**req, "traverse": str(traverse_ab)}))
    with pytest.raises(Exception, match="holds no station of workspace"):  # the copy is not the traverse's B
        TraverseView.of(recorded, None)
    assert TraverseView.of(ws_b, traverse_ab).station_of(ws_b) == "B"
