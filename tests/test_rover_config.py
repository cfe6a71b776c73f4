"""The rover-config contract: every bad input is rejected naming the file, the key and the reason."""

import pytest

from pipeline.errors import BadInput
from pipeline.rover.model import RoverModel


def _load_err(path) -> str:
    with pytest.raises(BadInput) as e:
        RoverModel.load(path)
    msg = str(e.value)
    assert str(path) in msg
    assert e.value.exit_code == 2
    return msg


def test_nominal_loads_with_realistic_survey_values(model):
    import numpy as np

    assert model.name == "zhurong-nominal"
    # misalignments of 0.05-0.5 deg, not zero
    for f in ("mast_base", "mast_yaw", "mast_pitch", "mscam"):
        small = [abs(a) for a in model.config.frames[f].rpy_deg if abs(a) < 5]
        assert small and all(0.05 <= a <= 0.5 for a in small if a), f
    # the MSCam is >= 0.1 m off the yaw axis
    T_yaw_cam = model.T("mast_yaw", "mscam_optical")
    assert np.hypot(T_yaw_cam[1, 3], T_yaw_cam[2, 3]) >= 0.1
    cam = model.mscam
    assert (cam.width_px, cam.height_px, cam.fx_px, cam.bit_depth) == (2048, 2048, 4818.0, 10)


def test_unknown_key(write_rover):
    p = write_rover(edit=lambda c: c["frames"]["mscam"].update(colour="red"))
    msg = _load_err(p)
    assert "frames.mscam" in msg and "unknown key 'colour'" in msg


def test_unitless_key(write_rover):
    def edit(c):
        c["frames"]["mscam"]["xyz"] = c["frames"]["mscam"].pop("xyz_m")

    msg = _load_err(write_rover(edit=edit))
    assert "frames.mscam" in msg and "'xyz'" in msg and "xyz_m" in msg


def test_non_unit_axis(write_rover):
    p = write_rover(edit=lambda c: c["frames"]["mast_yaw"]["joint"].update(axis=[1, 1, 0]))
    msg = _load_err(p)
    assert "frames.mast_yaw.joint.axis" in msg and "unit" in msg


def test_zero_axis(write_rover):
    p = write_rover(edit=lambda c: c["frames"]["mast_pitch"]["joint"].update(axis=[0, 0, 0]))
    msg = _load_err(p)
    assert "frames.mast_pitch.joint.axis" in msg and "zero" in msg


def test_missing_parent(write_rover):
    p = write_rover(edit=lambda c: c["frames"]["mscam"].update(parent="mast_head"))
    msg = _load_err(p)
    assert "frames.mscam.parent" in msg and "mast_head" in msg


def test_cycle(write_rover):
    p = write_rover(edit=lambda c: c["frames"]["mast_base"].update(parent="mscam"))
    msg = _load_err(p)
    assert "cycle" in msg and "frames." in msg


def test_inverted_limits(write_rover):
    p = write_rover(edit=lambda c: c["frames"]["mast_pitch"]["joint"].update(limits_deg=[80, -80]))
    msg = _load_err(p)
    assert "frames.mast_pitch.joint.limits_deg" in msg and "lo >= hi" in msg


def test_non_finite_value(write_rover):
    p = write_rover(edit=lambda c: c["frames"]["mscam"].update(xyz_m=[0, float("nan"), 0]))
    assert "frames.mscam.xyz_m" in _load_err(p)


def test_missing_file_and_bad_yaml(tmp_path):
    assert "file not found" in _load_err(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: [unclosed\n")
    assert "not valid YAML" in _load_err(bad)


def test_camera_on_unknown_frame(write_rover):
    p = write_rover(edit=lambda c: c["cameras"]["mscam"].update(frame="nowhere"))
    assert "cameras.mscam.frame" in _load_err(p)
