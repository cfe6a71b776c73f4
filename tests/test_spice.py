"""SPICE: the FK loads under the NAIF rules; a sheet's CK/SCLK/SPK reproduce the rover FK at every command; the
kernel folder travels (relative meta-kernel, leapseconds shipped) and the epochs follow the plan."""

from __future__ import annotations

import copy
import json
import re
import shutil

import numpy as np
import pytest
import spiceypy as sp
from scipy.spatial.transform import Rotation
from typer.testing import CliRunner

from pipeline.errors import BadInput
from pipeline.files.hashing import file_sha256
from pipeline.formats.spice import (
    SpiceNaming,
    fk_kernel,
    furnished,
    furnished_meta,
    meta_kernel_paths,
    rover_spice,
    write_sheet_kernels,
)
from pipeline.inputs.settings import Settings
from pipeline.inputs.station import Station
from pipeline.inputs.targets import Target, load_targets
from pipeline.products.sheet import build_sheet, write_sheet
from pipeline.products.sheet_model import Sheet, SheetInput
from pipeline.rover.model import RoverModel
from stages.aim.plan import plan_targets

CAMERA_FRAMES = ("mscam_optical", "navcam_left_optical", "navcam_right_optical")
DEG_TOL, M_TOL = 1e-9, 1e-9


def _sheet(model, targets, pose=None, current=(0.0, 0.0), station=None):
    T = pose.T_site_rover() if pose is not None else None
    cmds, refused = _dicts(*plan_targets(model, targets, T, Settings(), current))
    pose_d = None if pose is None else {"position_ned_m": list(pose.position_ned_m), "heading_deg": pose.heading_deg,
                                        "pitch_deg": pose.pitch_deg, "roll_deg": pose.roll_deg, "source": "telemetry"}
    return build_sheet(station=station, rover=model, inputs=[{"role": "rover", "path": str(model.path), "sha256": model.sha256}],
                       settings=Settings(), rover_pose=pose_d, current_mast_deg=current, commands=cmds, refused=refused)


def _dicts(cmds, refused):
    """Commands and refusals as their sheet entries."""
    return [c.model_dump(mode="json") for c in cmds], [r.model_dump(mode="json") for r in refused]


@pytest.fixture(scope="module")
def sheet_a(model, mini_build):
    """Station A's coordinate targets from its telemetry pose (the navcam pick needs terrain: refused)."""
    st = Station.open(mini_build / "A")
    tf, _ = load_targets(mini_build / "A" / "targets.yaml")
    s = _sheet(model, list(tf.targets), st.info.rover_pose, station="A")
    assert len(s["commands"]) >= 2
    return s


@pytest.fixture(scope="module")
def sheet_wide(model):
    """Rover-frame targets all around the rover: yaw over most of its range, pitch up and down."""
    az = np.deg2rad([-160, -120, -60, -5, 30, 95, 150])
    ts = [Target(id=f"t{i}", rover_m=(h, r * np.sin(a), r * np.cos(a)), range_m=(1.5, 20.0))
          for i, (a, r, h) in enumerate(zip(az, [3, 5, 8, 2.5, 12, 4, 6], [-0.3, 1.5, -0.3, -0.9, 0.4, 3.5, -0.3]))]
    s = _sheet(model, ts)
    yaws = [c["mast"]["yaw_deg"] for c in s["commands"]]
    pitches = [c["mast"]["pitch_deg"] for c in s["commands"]]
    assert len(s["commands"]) == 7 and max(yaws) - min(yaws) > 250 and min(pitches) < -20 and max(pitches) > 20
    return s


def _angle_deg(M_to_from, R_from_to):
    """Rotation angle between SPICE's pxform(from, to) and the inverse of R_from_to (maps to -> from)."""
    return float(np.rad2deg(Rotation.from_matrix(M_to_from @ R_from_to).magnitude()))


def _worst(model, k, sheet, frames=CAMERA_FRAMES, rs=None):
    """Independent check: pxform/spkpos of the written kernels vs T_rover (and T_site_rover T_rover)."""
    rs = rs or k.rover
    pose = sheet["rover_pose"]
    T_sr = None
    if pose is not None:
        from pipeline.geometry.frames import T_site_rover_from_pose

        T_sr = T_site_rover_from_pose(pose["position_ned_m"], pose["heading_deg"], pose["pitch_deg"], pose["roll_deg"])
    index = json.loads(k.index.read_text())
    worst_a = worst_p = 0.0
    with furnished_meta(k.meta):
        for c, e in zip(sheet["commands"], index["commands"]):
            assert c["target_id"] == e["target_id"]
            y, p = c["mast"]["yaw_deg"], c["mast"]["pitch_deg"]
            for f in frames:
                T = model.T_rover(f, y, p)
                refs = [(rs.name("rover"), rs.body_name, T)]
                if T_sr is not None:
                    refs.append((rs.name("site"), rs.name("site"), T_sr @ T))
                for ref, obs, Tr in refs:
                    worst_a = max(worst_a, _angle_deg(np.array(sp.pxform(ref, rs.name(f), e["et_tdb_s"])), Tr[:3, :3]))
                    pos, _ = sp.spkpos(rs.name(f), e["et_tdb_s"], ref, "NONE", obs)
                    worst_p = max(worst_p, float(np.linalg.norm(np.array(pos) * 1000.0 - Tr[:3, 3])))
    return worst_a, worst_p


def _pool_vars(text: str) -> list[str]:
    body = re.findall(r"\\begindata(.*?)\\begintext", text, re.S)
    return [m.group(1) for b in body for m in re.finditer(r"^\s*([A-Za-z0-9_\-]+)\s*\+?=", b, re.M)]


@pytest.mark.parametrize("rover", ["nominal", "simple"])
def test_fk_loads_and_keeps_the_naif_rules(model, write_rover, tmp_path, rover):
    m = model if rover == "nominal" else RoverModel.load(write_rover())
    text = fk_kernel(m)
    assert max(len(ln) for ln in text.splitlines()) <= 132
    names = _pool_vars(text)
    assert names and max(len(v) for v in names) <= 32
    p = tmp_path / "rover.tf"
    p.write_text(text)
    rs = rover_spice(m)
    with furnished([p]):
        for key, fr in rs.frames.items():
            if key == "site":
                continue
            assert sp.namfrm(fr.name) == fr.frame_id and len(fr.name) <= 26
        assert sp.bodn2c(rs.body_name) == rs.naif_id
        for f in m.frame_names[1:]:
            assert sp.bodn2c(rs.name(f)) == rs.body(f)
        # the TK part of the tree from the FK alone: pitch head -> each camera
        for f in m.config.cameras.values():
            R = m.T("mast_pitch", f.frame)[:3, :3]
            assert _angle_deg(np.array(sp.pxform(rs.name("mast_pitch"), rs.name(f.frame), 0.0)), R) < DEG_TOL
        # the zero frame of each joint holds the misalignment and the zero offset, the CK only the joint angle
        for f in ("mast_yaw", "mast_pitch"):
            parent = m.config.frames[f].parent
            M = np.array(sp.pxform(rs.name(parent), rs.name(f"{f}:zero"), 0.0))
            assert _angle_deg(M, m.T_parent_child(f, 0.0, 0.0)[:3, :3]) < DEG_TOL
            j = m.config.frames[f].joint
            off = _angle_deg(M, m.T_parent_child(f, -j.zero_offset_deg if f == "mast_yaw" else 0.0,
                                                 -j.zero_offset_deg if f == "mast_pitch" else 0.0)[:3, :3])
            assert off == pytest.approx(abs(j.zero_offset_deg), abs=1e-9)


def test_old_style_names_are_rejected_with_the_rule(model):
    with pytest.raises(BadInput, match="at most 26"):
        rover_spice(model, SpiceNaming(prefix="ZHURONG_NOMINAL"))
    with pytest.raises(BadInput, match="used for both"):
        rover_spice(model, SpiceNaming(names={"mscam": "ZR_CAM", "mscam_optical": "ZR_CAM"}))
    with pytest.raises(BadInput, match="negative"):
        rover_spice(model, SpiceNaming(naif_id=12))
    with pytest.raises(BadInput, match="no frame"):
        rover_spice(model, SpiceNaming(names={"nosuch": "X"}))


@pytest.mark.parametrize("which", ["a", "wide"])
def test_sheet_kernels_reproduce_the_fk_at_every_command(model, sheet_a, sheet_wide, tmp_path, which):
    sheet = sheet_a if which == "a" else sheet_wide
    k = write_sheet_kernels(sheet, model, tmp_path)
    a, p = _worst(model, k, sheet)
    assert 0 <= a <= DEG_TOL and 0 <= p <= M_TOL
    assert k.check.max_angle_deg <= DEG_TOL and k.check.max_position_m <= M_TOL
    assert (k.site_fk is not None) == (sheet["rover_pose"] is not None)
    # every text kernel keeps the line rule
    for t in (k.fk, k.sclk, k.meta, *([k.site_fk] if k.site_fk else [])):
        assert max(len(ln) for ln in t.read_text().splitlines()) <= 132


def test_the_pose_comes_from_the_ck_not_from_anywhere_else(model, sheet_wide, tmp_path):
    """Kernels evaluated at another command's epoch, or between commands, do not give this command's pose."""
    k = write_sheet_kernels(sheet_wide, model, tmp_path)
    idx = json.loads(k.index.read_text())["commands"]
    rs = k.rover
    c1 = sheet_wide["commands"][1]
    R1 = model.T_rover("mscam_optical", c1["mast"]["yaw_deg"], c1["mast"]["pitch_deg"])[:3, :3]
    with furnished(k.kernels):
        assert _angle_deg(np.array(sp.pxform(rs.name("rover"), rs.name("mscam_optical"), idx[1]["et_tdb_s"])), R1) < DEG_TOL
        assert _angle_deg(np.array(sp.pxform(rs.name("rover"), rs.name("mscam_optical"), idx[0]["et_tdb_s"])), R1) > 10
        gap = 0.5 * (idx[0]["stop_et_tdb_s"] + idx[1]["start_et_tdb_s"])
        with pytest.raises(sp.utils.exceptions.SpiceyError):
            sp.pxform(rs.name("rover"), rs.name("mscam_optical"), gap)


def test_names_and_ids_are_configurable(model, sheet_a, tmp_path):
    naming = SpiceNaming(prefix="ZR", naif_id=-245, names={"mscam_optical": "ZR_MSC", "site": "ZR_SITE_A"})
    deep = tmp_path / ("a_long_folder_name_" * 6)  # meta-kernel paths beyond the pool's 80-character strings
    k = write_sheet_kernels(sheet_a, model, deep, naming)
    assert len(str(k.fk)) > 160
    assert k.rover.name("mscam_optical") == "ZR_MSC" and k.rover.frames["rover"].frame_id == -245000
    assert "SCLK01_COEFFICIENTS_245" in k.sclk.read_text()
    a, p = _worst(model, k, sheet_a)
    assert a <= DEG_TOL and p <= M_TOL


def test_sheet_for_another_rover_file_is_refused(model, sheet_a, write_rover, tmp_path):
    with pytest.raises(BadInput, match="not the one the sheet was planned with"):
        write_sheet_kernels(sheet_a, RoverModel.load(write_rover()), tmp_path)


def test_cli_writes_the_kernels_of_a_sheet(model, sheet_a, tmp_path):
    from pipeline.app.cli import app

    write_sheet(sheet_a, tmp_path / "sheet.json")
    r = CliRunner().invoke(app, ["spice", str(tmp_path / "sheet.json"), "--out", str(tmp_path / "k"), "--json"])
    assert r.exit_code == 0, r.output
    idx = json.loads(r.stdout)
    assert idx["schema"] == "mastaim.spice_kernels/1" and len(idx["commands"]) == len(sheet_a["commands"])
    assert idx["check"]["max_angle_deg"] <= DEG_TOL and idx["check"]["max_position_m"] <= M_TOL
    assert all((tmp_path / "k" / n).exists() for n in idx["kernels"])
    bad = CliRunner().invoke(app, ["spice", str(tmp_path / "sheet.json"), "--out", str(tmp_path / "k2"), "--name", "x"])
    assert bad.exit_code == 2 and "FRAME=SPICE_NAME" in bad.output


def test_day_sheets_reproduce_the_fk(mini_runs, tmp_path):
    """The daily-run sheets of mini stations A and B (B with the cross-station hand-off, pose from the displacement)."""
    from pipeline.products.sheet import load_sheet

    for sid in ("A", "B"):
        sheet = load_sheet(mini_runs["root"] / sid / "sheet.json")
        model = RoverModel.load(mini_runs["build"] / sid / "rover.yaml")
        k = write_sheet_kernels(sheet, model, tmp_path / sid)
        a, p = _worst(model, k, sheet)
        assert a <= DEG_TOL and p <= M_TOL, (sid, a, p)


# ------------------------------------------------------------------ kernels that travel, epochs of the plan
def _with_station(sheet: Sheet, tmp_path, start_utc: str) -> Sheet:
    """The sheet as if planned from a station.yaml whose start_utc is ``start_utc``."""
    f = tmp_path / "station" / "station.yaml"
    f.parent.mkdir(parents=True, exist_ok=True)
    f.write_text(f"id: A\nstart_utc: '{start_utc}'\n")
    s = copy.deepcopy(sheet)
    s.inputs.append(SheetInput(role="station:station.yaml", path=str(f), sha256=file_sha256(f)))
    return s


def _ck_intervals(ck, frame_id: int) -> list[tuple[float, float]]:
    cov = sp.ckcov(str(ck), frame_id, False, "INTERVAL", 0.0, "TDB")
    return [sp.wnfetd(cov, i) for i in range(sp.wncard(cov))]


def test_a_copied_kernel_folder_loads_and_converts_utc(model, sheet_a, tmp_path, monkeypatch):
    """The meta-kernel names its kernels relative to its folder and loads the shipped LSK: the folder copied
    elsewhere (the original removed) loads with a plain furnsh from the folder, and et2utc works."""
    s = _with_station(sheet_a, tmp_path, "2026-03-01T10:30:00Z")
    k = write_sheet_kernels(s, model, tmp_path / "made")
    assert str(tmp_path) not in k.meta.read_text() and "$KERNELS/naif0012.tls" in k.meta.read_text()
    moved = shutil.copytree(tmp_path / "made", tmp_path / "elsewhere" / "kernels")
    shutil.rmtree(tmp_path / "made")
    monkeypatch.chdir(moved)
    sp.furnsh(k.meta.name)
    try:
        assert sp.et2utc(sp.str2et("2026-03-01T10:30:00"), "ISOC", 0) == "2026-03-01T10:30:00"
        rs = k.rover
        c0 = s["commands"][0]
        R = model.T_rover("mscam_optical", c0["mast"]["yaw_deg"], c0["mast"]["pitch_deg"])[:3, :3]
        M = np.array(sp.pxform(rs.name("rover"), rs.name("mscam_optical"), k.epochs[0].et_s))
        assert _angle_deg(M, R) <= DEG_TOL
    finally:
        sp.kclear()
    monkeypatch.chdir(tmp_path)
    assert [p.parent for p in meta_kernel_paths(moved / k.meta.name)] == [moved] * len(k.kernels)
    assert _worst(model, k.__class__(**{**k.__dict__, "meta": moved / k.meta.name,
                                        "index": moved / k.index.name}), s) <= (DEG_TOL, M_TOL)


def test_the_ck_epochs_are_the_planned_time(model, sheet_a, tmp_path):
    """Command k holds on [plan + 60 k, + 30] s: the plan is the station's start_utc (UTC -> TDB through the
    LSK: 69.184 s in 2026), or the epoch given; a station time that is not UTC falls back to created_utc."""
    s = _with_station(sheet_a, tmp_path, "2026-03-01T10:30:00Z")
    k = write_sheet_kernels(s, model, tmp_path / "k")
    # 2026-03-01T10:30 UTC is 9556 d - 1.5 h of UTC days past J2000 (12:00), TDB - UTC = 37 + 32.184 s (+-1.7 ms)
    et_plan = (9556 * 86400 - 5400) + 69.184
    with furnished([k.lsk]):
        assert abs(sp.str2et("2026-03-01T10:30:00") - et_plan) < 2e-3
    with furnished([k.sclk]):
        iv = _ck_intervals(k.ck, k.rover.frames[k.rover.joint_frames()[0]].frame_id)
    assert len(iv) == len(s["commands"])
    for i, (a, b) in enumerate(iv):
        assert abs(a - (et_plan + 60 * i)) < 2e-3 and abs(b - a - 30.0) < 1e-4, (i, a, b)
    idx = json.loads(k.index.read_text())
    assert idx["timeline"]["epoch_source"] == "station.yaml start_utc"
    assert idx["commands"][1]["utc"] == "2026-03-01T10:31:00.000Z"
    given = write_sheet_kernels(s, model, tmp_path / "g", epoch_utc="2027-01-02T03:04:05Z")
    assert given.epochs[0].utc == "2027-01-02T03:04:05.000Z"
    assert json.loads(given.index.read_text())["timeline"]["epoch_source"] == "given epoch"
    lmst = write_sheet_kernels(_with_station(sheet_a, tmp_path / "l", "sol 41 10:30 LMST"), model, tmp_path / "l")
    assert lmst.epochs[0].utc == s["created_utc"].replace("Z", ".000Z")
    with pytest.raises(BadInput, match="not a UTC time"):
        write_sheet_kernels(s, model, tmp_path / "b", epoch_utc="tomorrow")
