"""import-labels: the frame index of real labels, and a station archive where a stereo pair exists."""

import shutil
from pathlib import Path

import numpy as np
import pvl
import pytest
import yaml

from pipeline.cameras.cahvor import cahvor_from_components
from pipeline.formats.pds3 import read_label
from pipeline.inputs.station import Station
from pipeline.rover.model import RoverModel
from pipeline.tools.labels.archive import import_labels
from tests.conftest import SHARED

SOL = SHARED / "real/msl_navcam/sol0026"
STEM = "NLA_399801979EDR_D0030382TRAV00006M"


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("MASTAIM_CACHE", str(tmp_path / "cache"))


def _left(d: Path) -> Path:
    d.mkdir(parents=True, exist_ok=True)
    shutil.copy(SOL / f"{STEM}1.LBL", d)
    shutil.copy(SOL / f"{STEM}_.jpg", d)
    return d / f"{STEM}1.LBL"


def _right_from_left(d: Path, baseline_m: float = 0.424) -> None:
    """A RIGHT-eye label of the same exposure: the left CAHVOR moved along H' by the Navcam baseline (synthetic)."""
    text = (SOL / f"{STEM}1.LBL").read_text(encoding="latin-1")
    rec = read_label(SOL / f"{STEM}1.LBL")
    cam = cahvor_from_components("l", "nav", (256, 256), rec.model.components)
    c = cam.C + baseline_m * cam.Hp
    rs = STEM.replace("NLA_", "NRA_")
    text = (text.replace('FRAME_ID                          = "LEFT"', 'FRAME_ID                          = "RIGHT"')
                .replace('"NAV_LEFT_A"', '"NAV_RIGHT_A"').replace(STEM, rs)
                .replace("(0.941373,0.343536,-1.92462)", f"({c[0]:.6f},{c[1]:.6f},{c[2]:.6f})"))
    (d / f"{rs}1.LBL").write_text(text, encoding="latin-1")
    shutil.copy(SOL / f"{STEM}_.jpg", d / f"{rs}_.jpg")


def test_index_of_real_frames(tmp_path):
    lbl = _left(tmp_path / "labels")
    r = import_labels(tmp_path / "labels", tmp_path / "out")
    assert (r.n_frames, r.n_stations, r.stereo_stations) == (1, 1, [])
    idx = yaml.safe_load(r.index.read_text())
    f = idx["frames"][0]
    assert f["instrument_id"] == "NAV_LEFT_A" and f["station"] == "site0003_drive00382" and f["image"].endswith(".jpg")
    assert f["camera_model"]["kind"] == "CAHVOR" and f["camera_model"]["C"] == [0.941373, 0.343536, -1.92462]
    assert abs(f["mast_deg"]["azimuth_measured_deg"] - np.rad2deg(3.15249)) < 1e-9
    assert f["rover_position_ned_m"] == [-1.90435, 33.2072, 1.32141]
    # the pose is the label's: the camera axis through our T_site_rover changes azimuth (site - rover frame) as the
    # label's own derived azimuths do (INSTRUMENT_AZIMUTH of SITE_ and ROVER_DERIVED_GEOMETRY_PARMS)
    from pipeline.geometry.frames import R_FRD_ROVER, T_site_rover_from_pose

    lab = pvl.load(str(lbl))
    d_az = lab["SITE_DERIVED_GEOMETRY_PARMS"]["INSTRUMENT_AZIMUTH"].value - \
        lab["ROVER_DERIVED_GEOMETRY_PARMS"]["INSTRUMENT_AZIMUTH"].value
    T = T_site_rover_from_pose(f["rover_position_ned_m"], *f["rover_heading_pitch_roll_deg"])
    a_nav = np.array(f["camera_model"]["A"])
    a_site = T[:3, :3] @ R_FRD_ROVER.T @ a_nav
    ours = np.degrees(np.arctan2(a_site[1], a_site[0]) - np.arctan2(a_nav[1], a_nav[0]))
    assert abs(ours - d_az) < 0.05
    assert abs(f["rover_heading_pitch_roll_deg"][0] - d_az) > 0.5  # roll/pitch matter at -28 deg elevation


def test_stereo_pair_becomes_a_station_archive(tmp_path):
    d = tmp_path / "labels"
    _left(d)
    _right_from_left(d)
    r = import_labels(d, tmp_path / "out")
    assert r.stereo_stations == ["site0003_drive00382"]
    root = tmp_path / "out" / "stations" / "site0003_drive00382"
    st = Station.open(root)
    model = RoverModel.load(st.info.rover_config)
    cl, cr = model.camera(st.navcam.camera_left), model.camera(st.navcam.camera_right)
    st.check_image(st.navcam.pairs[0].id, "left", (cl.height_px, cl.width_px))
    assert cl.kind == "pinhole" and "px rms" in model.config.cameras["navcam_left"].note
    p = st.navcam.pairs[0]
    assert abs(p.yaw_deg - np.rad2deg(3.15249)) < 1e-9 and abs(p.pitch_deg - np.rad2deg(1.09883)) < 1e-9
    # the pair's geometry through the tree at the capture angles: the labels' baseline and the left camera's centre
    T_r_l = model.T(cr.frame, cl.frame, p.yaw_deg, p.pitch_deg)
    assert abs(np.linalg.norm(T_r_l[:3, 3]) - 0.424) < 1e-6
    C = model.T("rover_nav", cl.frame, p.yaw_deg, p.pitch_deg)[:3, 3]
    assert np.abs(C - [0.941373, 0.343536, -1.92462]).max() < 1e-6
    # today's terrain stereo stage rectifies it
    from pipeline.stereo.rectify import rectification

    rect = rectification(model, st.navcam.camera_left, st.navcam.camera_right)
    assert abs(rect.baseline_m - 0.424) < 1e-6
    # with the labels' own CAHVOR models the archive loads too
    r2 = import_labels(d, tmp_path / "out2", camera_model="cahvor")
    m2 = RoverModel.load(tmp_path / "out2" / "stations" / r2.stereo_stations[0] / "rover.yaml")
    assert m2.camera("navcam_left").kind == "cahvor"


def test_frames_far_from_the_chain_are_flagged_and_kept_out_of_stations(tmp_path):
    """A frame whose camera model belongs to no mast pose (measured azimuth 2.3 deg off its model, as in a
    slew) is flagged with how far and why, and its pair makes no station archive; the good frames pass."""
    d = tmp_path / "labels"
    _left(d)
    _right_from_left(d)
    slewed = d / "slew"
    slewed.mkdir()
    shutil.copy(SOL / "NLA_399802006EDR_D0030386TRAV00006M1.LBL", slewed)
    shutil.copy(SOL / "NLA_399802006EDR_D0030386TRAV00006M_.jpg", slewed)
    lbl = slewed / "NLA_399802006EDR_D0030386TRAV00006M1.LBL"
    rec = read_label(lbl)
    az = rec.rsm_rad["AZIMUTH-MEASURED"]
    text = lbl.read_text(encoding="latin-1")
    assert text.count(f"({az:g} <rad>,") == 1
    lbl.write_text(text.replace(f"({az:g} <rad>,", f"({az + 0.04:g} <rad>,"), encoding="latin-1")
    r = import_labels(d, tmp_path / "out")
    (c,) = r.flagged
    assert c.product_id == "NLA_399802006EDR_D0030386TRAV00006M1" and c.excluded
    assert 10 < c.reprojection_rms_px < 20 and 2.0 < c.pointing_deg < 2.6  # 0.04 rad = 2.29 deg of azimuth
    assert "no mast pose" in c.reason and "px rms" in c.reason
    idx = yaml.safe_load(r.index.read_text())
    assert [f["product_id"] for f in idx["flagged"]] == [c.product_id]
    good = [f for f in idx["frames"] if f["product_id"] == f"{STEM}1"][0]["chain_check"]
    assert 0 < good["reprojection_rms_px"] < 0.05 and not good["excluded"]
    assert r.stereo_stations == ["site0003_drive00382"] and not r.excluded_pairs  # the good pair still is one
    # the good left frame slewed too: its pair is refused, with the reason
    left = d / f"{STEM}1.LBL"
    t = left.read_text(encoding="latin-1")
    left.write_text(t.replace("(3.15249 <rad>,", "(3.19249 <rad>,"), encoding="latin-1")
    r2 = import_labels(d, tmp_path / "out2")
    assert r2.stereo_stations == [] and len(r2.flagged) == 2
    ((lp, rp, why),) = r2.excluded_pairs
    assert lp == f"{STEM}1" and "no mast pose" in why


# ------------------------------------------------------------- a real pair without labels
PAIR = SHARED / "real/msl_navcam_pair_sol1431"
NLB = PAIR / "NLB_524534514EDR_F0562034NCAM00280M_.jpeg"
NRB = PAIR / "NRB_524534514EDR_F0562034NCAM00280M_.jpeg"
MORE = SHARED / "real/labels_more"


def test_real_unlabelled_pair_becomes_a_station_with_estimated_mast_angles(tmp_path):
    from pipeline.tools.labels.real_pair import import_real_pair

    r = import_real_pair(NLB, NRB, tmp_path / "st", sol=1431, station_id="sol1431")
    st = Station.open(tmp_path / "st")
    model = RoverModel.load(st.rover_ref())
    cl, cr = model.camera("navcam_left"), model.camera("navcam_right")
    assert (cl.width_px, cr.width_px, r.bit_depth) == (1024, 1024, 8)
    st.check_image("000", "left", (cl.height_px, cl.width_px))
    # the full-frame cameras are the config's summed ones upscaled: the same baseline, on the same mast frames
    assert abs(np.linalg.norm(model.T(cr.frame, cl.frame)[:3, 3]) - 0.4232) < 1e-3
    e = r.estimated
    assert e is not None and "mast angles estimated" in st.info.note and "no label" in st.info.note
    assert abs(e.azimuth_deg - 180.0) < 3.0  # MSL's RSM looks forward at azimuth ~180 deg
    p = st.navcam.pairs[0]
    a = model.T_rover(cl.frame, p.yaw_deg, 90.0)[:3, :3] @ cl.axis
    assert abs(np.degrees(np.arctan2(a[1], a[2]))) < 0.01  # the axis along the rover's forward axis
    assert 85.0 < p.pitch_deg < 105.0 and abs(st.info.rover_pose.roll_deg) < 5.0  # near level, at the far field
    assert e.plane_inlier_fraction > 0.3 and 0 < e.plane_rms_m < 0.05


def test_pairs_that_do_not_match_are_refused(tmp_path):
    import cv2

    from pipeline.errors import BadInput
    from pipeline.tools.labels.real_pair import import_real_pair, read_any_image

    small = tmp_path / "small.png"
    cv2.imwrite(str(small), cv2.resize(cv2.imread(str(NRB), cv2.IMREAD_GRAYSCALE), (512, 512)))
    colour = tmp_path / "colour.png"
    g = cv2.imread(str(NRB), cv2.IMREAD_GRAYSCALE)
    cv2.imwrite(str(colour), np.dstack([g, g, np.roll(g, 1, 0)]))
    for right, words in ((small, "right 512x512"), (colour, "colour")):
        with pytest.raises(BadInput) as e:
            import_real_pair(NLB, right, tmp_path / "x")
        assert words in str(e.value) and e.value.exit_code == 2
    # a right frame's label given as the left's
    with pytest.raises(BadInput) as e:
        import_real_pair(NLB, NRB, tmp_path / "y", left_label=MORE / "NRB_701384494RAD_F0933408NCAM00200M1.LBL")
    assert "RIGHT frame" in str(e.value) and "FRAME_ID" in str(e.value)
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()
    # a 16-bit PDS3 product reads as uint16 (MSB_INTEGER, 1024 x 1024, values 36..975 in this RAD product)
    img = read_any_image(MORE / "NRB_701384494RAD_F0933408NCAM00200M1.IMG")
    assert img.dtype == np.uint16 and img.shape == (1024, 1024) and (int(img.min()), int(img.max())) == (36, 975)


def test_estimated_mast_angles_against_the_simulator_truth(mini_build):
    """The estimator on the mini stations' forward pairs (yaw 0, true pose known): the camera axis's elevation above
    the site horizontal within 5 deg, the horizon's tilt within 4 deg (the ground is rough, not level)."""
    from pipeline.geometry.frames import T_site_rover_from_pose
    from pipeline.tools.labels.real_pair import estimate_mast

    for sid in ("A", "B"):
        st = Station.open(mini_build / sid)
        m = RoverModel.load(st.rover_ref())
        nav, rp = st.navcam, st.info.rover_pose
        cl, cr = m.camera(nav.camera_left), m.camera(nav.camera_right)
        (p,) = [p for p in nav.pairs if p.yaw_deg == 0.0]
        e = estimate_mast(m, nav.camera_left, cl, cr, m.T(cr.frame, cl.frame), st.read_image(p.id, "left", raw=True),
                          st.read_image(p.id, "right", raw=True))
        assert abs(e.azimuth_deg) < 1.0  # this rover looks forward at yaw ~0
        true = T_site_rover_from_pose(rp.position_ned_m, rp.heading_deg, rp.pitch_deg, rp.roll_deg) @ \
            m.T_rover(cl.frame, p.yaw_deg, p.pitch_deg)
        est = T_site_rover_from_pose(rp.position_ned_m, rp.heading_deg, 0.0, e.rover_roll_deg) @ \
            m.T_rover(cl.frame, e.azimuth_deg, e.elevation_deg)
        elev = lambda T, v: np.degrees(np.arcsin(-(T[:3, :3] @ v)[2]))  # noqa: E731 - above the site horizontal
        assert abs(elev(true, cl.axis) - elev(est, cl.axis)) < 5.0, sid
        assert abs(elev(true, np.array([1.0, 0, 0])) - elev(est, np.array([1.0, 0, 0]))) < 4.0, sid
