"""`mastaim terrain` on a two-pair copy of mini station A: resume, kill safety, bad input (exit 2)."""

import os
import shutil
import signal
import subprocess
import sys

import cv2
import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from pipeline.app.cli import app
from pipeline.app.day import wired_stage_names
from pipeline.formats.geotiff import read_geotiff
from pipeline.inputs.station import Station
from pipeline.products.artifacts import load_rectification
from pipeline.products.terrain import TerrainProducts
from pipeline.rover.model import RoverModel
from pipeline.run.workspace import Workspace

runner = CliRunner()
FAST = {"terrain": {"stereo": {"min_disparity_px": 2, "num_disparities_px": 112},
                     "grid": {"half_extent_m": 8.0, "max_range_m": 8.0}}}


@pytest.fixture(scope="module")
def small_station(mini_build, tmp_path_factory):
    """Mini station A with two pairs only (its rover config beside it)."""
    root = tmp_path_factory.mktemp("st") / "A2"
    src = mini_build / "A"
    (root / "navcam").mkdir(parents=True)
    shutil.copy(src / "station.yaml", root)
    shutil.copy(src / "rover.yaml", root)
    nav = yaml.safe_load((src / "navcam.yaml").read_text())
    nav["pairs"] = [p for p in nav["pairs"] if p["id"] in ("001", "002")]
    (root / "navcam.yaml").write_text(yaml.safe_dump(nav))
    for p in nav["pairs"]:
        for side in ("left", "right"):
            shutil.copy(src / "navcam" / f"{p['id']}_{side}.png", root / "navcam")
    return root


@pytest.fixture
def settings_file(tmp_path):
    def make(extra=None):
        s = yaml.safe_load(yaml.safe_dump(FAST))
        for k, v in (extra or {}).items():
            s["terrain"].setdefault(k, {}).update(v)
        p = tmp_path / f"settings_{len(list(tmp_path.glob('settings_*')))}.yaml"
        p.write_text(yaml.safe_dump(s))
        return p

    return make


def _terrain(station, ws, settings, *extra):
    return runner.invoke(app, ["terrain", str(station), "--out", str(ws), "--settings", str(settings), *extra])


def test_terrain_outputs_and_resume_after_a_grid_change(small_station, tmp_path, settings_file):
    ws = tmp_path / "ws"
    r = _terrain(small_station, ws, settings_file())
    assert r.exit_code == 0, r.output
    for f in ("dem.tif", "dom.tif", "count.tif", "filled.tif", "sigma_z.tif", "hillshade.png", "dom.png"):
        assert (ws / "stages" / "dem" / f).exists()
    assert (ws / "stages" / "cloud" / "cloud.ply").read_bytes()[:3] == b"ply"
    dem, grid, tags = read_geotiff(ws / "stages" / "dem" / "dem.tif")
    assert grid.cell_m == pytest.approx(0.02) and np.isfinite(dem).mean() > 0.08 and tags["frame"] == "site"
    # the navcams' viewpoint rides along (the pick's pixel footprint): the left navcam at zero mast angles and
    # the matched images' focal length
    st = Station.open(small_station)
    model = RoverModel.load(small_station / "rover.yaml")
    head = st.T_site_rover() @ np.r_[model.T_rover(model.camera(st.navcam.camera_left).frame)[:3, 3], 1.0]
    t = TerrainProducts.load(ws)
    f_px = load_rectification(Workspace(ws)).f_px
    assert np.allclose(t.view_head_neu_m, (head[0], head[1], -head[2]), atol=1e-4) and abs(t.view_f_px - f_px) < 1e-3
    stereo_manifest = (ws / "stages" / "stereo" / "manifest.json").read_bytes()
    # change the DOM/DEM cell size: only the dem stage reruns
    r = _terrain(small_station, ws, settings_file({"grid": {"cell_m": 0.04}}))
    assert r.exit_code == 0, r.output
    log = yaml.safe_load((ws / "run_log.json").read_text())
    terrain_stages = wired_stage_names("dem")  # stereo, (features,) cloud, dem: as the day wires them
    assert [(s["stage"], s["status"]) for s in log["stages"]] == [(n, "ran" if n == "dem" else "fresh")
                                                                  for n in terrain_stages]
    assert (ws / "stages" / "stereo" / "manifest.json").read_bytes() == stereo_manifest
    assert read_geotiff(ws / "stages" / "dem" / "dem.tif")[1].cell_m == pytest.approx(0.04)
    r = runner.invoke(app, ["status", str(ws)])
    assert r.exit_code == 0 and r.output.count("fresh") == len(terrain_stages)
    r = _terrain(small_station, ws, settings_file({"grid": {"cell_m": 0.04}}), "--rerun-from", "cloud")
    log = yaml.safe_load((ws / "run_log.json").read_text())
    k = terrain_stages.index("cloud")
    assert [s["status"] for s in log["stages"]] == ["fresh"] * k + ["ran"] * (len(terrain_stages) - k)


def test_kill_mid_stage_then_rerun_equals_clean_run(small_station, tmp_path, settings_file):
    s = settings_file()
    ws = tmp_path / "killed"
    cmd = [sys.executable, "-m", "pipeline.app.cli", "terrain", str(small_station), "--out", str(ws), "--settings", str(s)]
    # deterministic: the stereo stage kills its own process after its first pair
    proc = subprocess.run(cmd, env={**os.environ, "MASTAIM_FAULT": "stereo:1"}, capture_output=True)
    assert proc.returncode == -signal.SIGKILL
    assert list((ws / "stages").glob(".stereo.tmp-*")) and not (ws / "stages" / "stereo" / "manifest.json").exists()
    r = runner.invoke(app, ["status", str(ws)])
    assert "missing" in r.output
    r = _terrain(small_station, ws, s)
    assert r.exit_code == 0, r.output
    clean = tmp_path / "clean"
    assert _terrain(small_station, clean, s).exit_code == 0
    a = read_geotiff(ws / "stages" / "dem" / "dem.tif")[0]
    b = read_geotiff(clean / "stages" / "dem" / "dem.tif")[0]
    assert np.array_equal(a, b, equal_nan=True)
    assert not list((ws / "stages").glob(".*tmp*"))


def _bad_copy(small_station, tmp_path, how):
    bad = tmp_path / f"bad_{how}"
    shutil.copytree(small_station, bad)
    if how == "missing_image":
        (bad / "navcam" / "002_right.png").unlink()
    elif how == "wrong_size":
        img = cv2.imread(str(bad / "navcam" / "001_left.png"), cv2.IMREAD_UNCHANGED)
        cv2.imwrite(str(bad / "navcam" / "001_left.png"), img[:256, :256])
    elif how == "unreadable":
        (bad / "navcam" / "002_left.png").write_bytes(b"\x89PNG\r\n\x1a\n garbage")
    elif how == "pair_absent":
        nav = yaml.safe_load((bad / "navcam.yaml").read_text())
        nav["pairs"].append({"id": "007", "yaw_deg": 10.0, "pitch_deg": -28.0, "exposure_ms": 12.0})
        (bad / "navcam.yaml").write_text(yaml.safe_dump(nav))
    elif how == "nan_telemetry":
        st = (bad / "station.yaml").read_text().replace("heading_deg:", "heading_deg: .nan #", 1)
        (bad / "station.yaml").write_text(st)
    return bad


@pytest.mark.parametrize("how,file,field", [
    ("missing_image", "002_right.png", "pairs[002].right"),
    ("wrong_size", "001_left.png", "pairs[001].left"),
    ("unreadable", "002_left.png", "pairs[002].left"),
    ("pair_absent", "007_left.png", "pairs[007].left"),
    ("nan_telemetry", "station.yaml", "rover_pose.heading_deg"),
])
def test_bad_input_exit_2_and_earlier_artifacts_intact(small_station, tmp_path, settings_file, how, file, field):
    s = settings_file()
    ws = tmp_path / "ws"
    assert _terrain(small_station, ws, s).exit_code == 0
    before = {p: p.read_bytes() for p in (ws / "stages").rglob("manifest.json")}
    dem_before = (ws / "stages" / "dem" / "dem.tif").read_bytes()
    bad = _bad_copy(small_station, tmp_path, how)
    r = _terrain(bad, ws, s)
    assert r.exit_code == 2, r.output
    line = r.stderr.strip().splitlines()[-1]
    assert file in line and field in line
    assert {p: p.read_bytes() for p in (ws / "stages").rglob("manifest.json")} == before
    assert (ws / "stages" / "dem" / "dem.tif").read_bytes() == dem_before
