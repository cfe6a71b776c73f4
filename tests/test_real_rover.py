"""msl-curiosity: the config contract for another rover, and the fitted config against held-back flight labels."""

from pathlib import Path

import numpy as np
import pytest

from pipeline.errors import BadInput, FrameError
from pipeline.formats.pds3 import read_label
from pipeline.rover.model import RoverModel
from pipeline.tools.labels import fit as lf
from tests.conftest import SHARED

REAL = SHARED / "real/msl_navcam"


@pytest.fixture(scope="module")
def msl():
    return RoverModel.load("msl-curiosity")


def _labels(msl, inst, n=6):
    """A few labels of held-back (validation) sols of one string, from two sols."""
    val = msl.config.provenance["validation_sols"]
    out = []
    for sol in val:
        d = REAL / f"sol{sol:04d}"
        prefix = "NLA" if inst.endswith("A") else "NLB"
        files = sorted(d.glob(f"{prefix}_*.LBL"))[: n // 2]
        out += [read_label(f) for f in files]
        if len({r.sol for r in out}) >= 2 and len(out) >= n:
            break
    return [r for r in out if r.lines == 256]


def test_tree_names_and_frames(msl):
    assert msl.joint_names == ("azimuth", "elevation")
    assert (msl.pan_frame, msl.tilt_frame) == ("rsm_azimuth", "rsm_elevation")
    assert {"navcam_left_a", "navcam_left_b"} <= set(msl.config.cameras) and "rover_nav" in msl.frame_names
    # rover_nav is MSL's ROVER_NAV_FRAME: X forward (= rover Z), Y right, Z down (= -rover X)
    R = msl.T_rover("rover_nav")[:3, :3]
    assert np.allclose(R[:, 0], [0, 0, 1]) and np.allclose(R[:, 1], [0, 1, 0]) and np.allclose(R[:, 2], [-1, 0, 0])
    assert msl.camera("navcam_left_a").kind == "cahvor"
    assert msl.limits_deg("yaw") == msl.limits_deg("azimuth") == (0.0, 360.0)
    with pytest.raises(FrameError):
        msl.mscam  # no MSCam on this rover
    # +azimuth turns clockwise seen from above: forward -> right
    f0 = msl.T("rover_nav", "navcam_left_a", 180.0, 90.0)[:3, 2]
    f1 = msl.T("rover_nav", "navcam_left_a", 270.0, 90.0)[:3, 2]
    assert f0[0] > 0.9 and f1[1] > 0.9


@pytest.mark.parametrize("inst,reproj_px", [("NAV_LEFT_A", 0.05), ("NAV_LEFT_B", 0.05)])
def test_config_reproduces_held_back_labels(msl, inst, reproj_px):
    recs = _labels(msl, inst)
    assert len({r.sol for r in recs}) >= 2 and not set(r.sol for r in recs) & set(msl.config.provenance["fit_sols"])
    a = lf.agreement(msl, recs)
    assert 0 < a.centre_rms_m < 1e-4  # <= 0.1 mm
    assert 0 < a.pointing_rms_deg < 0.002
    assert 0 < a.reprojection_rms_px < reproj_px
    if inst.endswith("B"):  # without the thermal model string B is visibly worse
        assert lf.agreement(msl, recs, thermal=False).reprojection_rms_px > 2 * a.reprojection_rms_px
    # the requested angles are not where the mast went: 0.1-0.5 deg of pointing error
    assert 0.1 < lf.agreement(msl, recs, angles="REQUESTED").pointing_rms_deg < 0.5


def test_jpl_camera_keys_are_checked(write_rover):
    cam = {"model": "cahvor", "frame": "mscam_optical", "width_px": 256, "height_px": 256, "c_m": [0, 0, 0],
           "a": [0, 0, 1], "h_px": [300, 0, 128], "v_px": [0, 300, 128], "o": [0, 0, 1], "r": [0, 0, 0],
           "roi": {"window_px": 256, "block_windows": [1, 1]}}
    p = write_rover(edit=lambda c: c["cameras"].update(mscam=dict(cam)))
    m = RoverModel.load(p)
    assert m.mscam.kind == "cahvor" and np.allclose(m.mscam.project([[0, 0, 5.0]]), [[128, 128]])
    for edit, words in ((lambda c: c.pop("r"), ["needs", "'r'"]), (lambda c: c.update(fx_px=300), ["fx_px", "not keys"]),
                        (lambda c: c.update(a=[0, 0, 2]), ["a has norm", "unit"]),
                        (lambda c: c.update(model="cahvore"), ["needs", "'e'"])):
        bad = dict(cam)
        edit(bad)
        with pytest.raises(BadInput) as e:
            RoverModel.load(write_rover(edit=lambda c, b=bad: c["cameras"].update(mscam=b)))
        assert all(w in str(e.value) for w in words) and "cameras.mscam" in str(e.value)


def test_mast_joint_mapping_is_checked(write_rover):
    with pytest.raises(BadInput) as e:
        RoverModel.load(write_rover(edit=lambda c: c.update(mast={"pan_joint": "azimuth"})))
    assert "mast.pan_joint" in str(e.value) and "azimuth" in str(e.value)

    def rename(c):
        c["frames"]["mast_yaw"]["joint"]["name"] = "pan"
        c["frames"]["mast_pitch"]["joint"]["name"] = "tilt"
        c["mast"] = {"pan_joint": "pan", "tilt_joint": "tilt"}

    m = RoverModel.load(write_rover(edit=rename))
    ref = RoverModel.load(write_rover(name="ref.yaml"))
    assert np.allclose(m.T_rover("mscam_optical", 30, -20), ref.T_rover("mscam_optical", 30, -20))
    q = np.deg2rad([[30.0, -20.0]])
    assert np.allclose(m.mscam_chain.points(np.array([[1.0, 2.0, 5.0]]), q), ref.mscam_chain.points(np.array([[1.0, 2.0, 5.0]]), q))
    assert m.limits_deg("yaw") == ref.limits_deg("yaw")


def test_mast_control_error_file_and_table():
    from pipeline.tools.labels.mast_control import control_errors, load_sigma_deg

    s = load_sigma_deg()
    assert 0.1 < s["azimuth"] < 0.5 and 0.1 < s["elevation"] < 0.5  # measured, against the paper's 0.2 deg
    recs = [read_label(p) for p in sorted((REAL / "sol0026").glob("*.LBL"))[:8]]
    (e,) = control_errors(recs)
    assert e.instrument_id == "NAV_LEFT_A" and e.azimuth.n == 8
    r = recs[0]
    d = np.rad2deg(r.rsm_rad["ELEVATION-MEASURED"] - r.rsm_rad["ELEVATION-REQUESTED"])
    assert abs(e.elevation.max_abs_deg) >= abs(d) - 1e-12 and abs(d) > 0.1


# ------------------------------------------------ right Navcam, full frames, the 4x4 summing convention
RIGHT_B = SHARED / "real/labels_more/NRB_701384494RAD_F0933408NCAM00200M1.LBL"


def test_right_b_model_predicts_its_labelled_pose(msl):
    r = read_label(RIGHT_B)
    assert r.instrument_id == "NAV_RIGHT_B" and r.lines == 1024
    a = lf.agreement(msl, [r])  # the 1024-px label against the config's 256-px camera upscaled(4)
    assert 0 <= a.centre_max_m < 1e-3 and 0 <= a.pointing_max_deg < 0.01 and a.reprojection_max_px < 0.01
    # a stereo pair at any mast angle: the Navcam B baseline (42.4 cm) along the pair's x, fixed on the head
    T = [msl.T("navcam_right_b", "navcam_left_b", az, el) for az, el in ((0.0, 90.0), (166.9, 41.0), (300.0, 120.0))]
    assert all(np.allclose(T[0], t, atol=1e-12) for t in T)
    assert 0.420 < np.linalg.norm(T[0][:3, 3]) < 0.426 and abs(T[0][0, 3]) > 0.99 * np.linalg.norm(T[0][:3, 3])
    # the fit is not an identity: a mount 1 mm off along x would fail the band above
    import yaml

    from pipeline.rover.config import RoverConfig
    from pipeline.rover.model import RoverModel as RM

    d = yaml.safe_load(msl.path.read_text())
    d["frames"]["navcam_right_b"]["xyz_m"][0] += 1e-3
    assert 9e-4 < lf.agreement(RM(RoverConfig.model_validate(d)), [r]).centre_max_m < 1.1e-3


def test_summing_convention_hand_case_and_image():
    """4x4 summing: summed pixel i averages full pixels 4i..4i+3, so x_full = 4 x_summed + 1.5 (pixel centres)."""
    from pipeline.cameras.cahvor import CahvorCamera

    full = CahvorCamera("t", "f", 1024, 1024, np.zeros(3), [0, 0, 1], [1200, 0, 511.5], [0, 1200, 400], [0, 0, 1],
                       [0, 0, 0])
    s = full.scaled(4)
    # H_s = H / 4 + (0.5 / 4 - 0.5) A = (300, 0, 127.875 - 0.375) = (300, 0, 127.5); V_s = (0, 300, 99.625)
    assert np.allclose(s.H, [300, 0, 127.5]) and np.allclose(s.V, [0, 300, 99.625]) and s.width_px == 256
    # P = (0.1, -0.05, 1): full (631.5, 340.0); summed ((631.5 + 0.5) / 4 - 0.5, (340 + 0.5) / 4 - 0.5) = (157.5, 84.625)
    assert np.allclose(full.project([[0.1, -0.05, 1.0]]), [[631.5, 340.0]])
    assert np.allclose(s.project([[0.1, -0.05, 1.0]]), [[157.5, 84.625]])
    up = s.upscaled(4)
    assert np.allclose(up.H, full.H) and np.allclose(up.V, full.V) and up.width_px == 1024
    # and the images: a ramp summed 4x4 (the block mean, as cv2.INTER_AREA does) has, at summed pixel x,
    # the full frame's value at 4 x + 1.5
    import cv2

    ramp = np.tile(np.arange(1024, dtype=np.float32), (1024, 1))
    summed = cv2.resize(ramp, (256, 256), interpolation=cv2.INTER_AREA)
    assert np.allclose(summed[0], 4 * np.arange(256) + 1.5)


def test_flight_labels_of_both_sizes_agree_on_the_convention(msl):
    """The 1024-px left labels scaled 4x4 match the 256-px config to 0.01 px; a corner convention is 0.375 px off."""
    from dataclasses import replace

    names = ["sol0038/NLA_400871510EDR_F0040404NCAM00409M1.LBL", "sol0060/NLA_402815867EDR_F0050104NCAM00451M1.LBL",
             "sol0688/NLB_458573648EDR_F0390426NCAM00385M1.LBL", "sol0987/NLB_485117380EDR_F0480412NCAM00385M1.LBL"]
    for n in names:
        r = read_label(REAL / n)
        cname, frame = lf.STRINGS[r.instrument_id]
        c = lf.label_camera(r).transformed(np.linalg.inv(lf.label_pose(r)), frame)
        cfg = msl.camera(cname, r.ccd_temperature_degc)
        centre = c.scaled(4)
        corner = replace(c, width_px=256, height_px=256, H=c.H / 4, V=c.V / 4)
        assert abs(centre.hc - cfg.hc) < 0.01 and abs(centre.vc - cfg.vc) < 0.01, n
        assert 0.36 < corner.hc - cfg.hc < 0.39 and 0.36 < corner.vc - cfg.vc < 0.39, n
        assert lf.agreement(msl, [r]).reprojection_rms_px < 0.02


@pytest.mark.slow
def test_the_fit_excludes_a_label_that_belongs_to_no_mast_pose():
    """One label per sol and string, one of them with its measured azimuth 10 deg off its camera model (a frame
    taken in a slew): the fit lists it (which, how far, why), refits without it and fits the rest to 0.1 mm (~6 s)."""
    from dataclasses import replace

    recs, seen = [], set()
    for d in sorted(REAL.iterdir()):
        for f in sorted(d.glob("*.LBL"))[:1]:
            r = read_label(f)
            if r.lines == 256 and (r.instrument_id, r.sol) not in seen:
                seen.add((r.instrument_id, r.sol))
                recs.append(r)
    bad = recs[3]
    rad = dict(bad.rsm_rad, **{"AZIMUTH-MEASURED": bad.rsm_rad["AZIMUTH-MEASURED"] + np.radians(10.0)})
    recs[3] = replace(bad, rsm_rad=rad)
    mf = lf.fit_msl(recs)
    (c,) = mf.excluded
    assert c.product_id == bad.product_id and c.excluded and 30 < c.reprojection_rms_px < 80 and 8 < c.pointing_deg < 10.5
    assert "no mast pose" in c.reason and bad.product_id not in {r.product_id for r in mf.fit_labels + mf.validation_labels}
    assert mf.config["provenance"]["excluded_frames"][0]["product_id"] == bad.product_id
    assert 0 < mf.fit.after.position_rms_m < 1e-4 and 0 < mf.fit.validation_after.rotation_rms_deg < 0.002
    # without the exclusion the same labels pull the chain: the fit's rms grows by orders of magnitude
    assert lf.fit_msl(recs, threshold_px=1e9).fit.after.rotation_rms_deg > 20 * mf.fit.after.rotation_rms_deg
