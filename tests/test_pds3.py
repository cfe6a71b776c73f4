"""PDS3 labels: what is read from a real MSL Navcam label, the cache, and exit-2 errors for bad labels."""

from pathlib import Path

import numpy as np
import pytest

from pipeline.errors import BadInput
from pipeline.formats.pds3 import parse_label, read_label
from tests.conftest import SHARED

REAL = SHARED / "real/msl_navcam"
LBL = REAL / "sol0026" / "NLA_399801979EDR_D0030382TRAV00006M1.LBL"


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("MASTAIM_CACHE", str(tmp_path / "cache"))
    return tmp_path / "cache"


def test_real_label_fields(cache):
    r = read_label(LBL)
    assert (r.instrument_id, r.frame_id, r.sol, r.string) == ("NAV_LEFT_A", "LEFT", 26, "A")
    assert (r.instrument_host, r.mast_device) == ("MSL", "RSM")
    assert r.model.kind == "CAHVOR" and r.model.reference_frame == "ROVER_NAV_FRAME"
    assert r.model.components["C"] == (0.941373, 0.343536, -1.92462)
    assert r.model.components["R"] == (0.000274, -0.004951, 0.021485)
    assert r.rsm_rad["AZIMUTH-MEASURED"] == 3.15249 and r.rsm_rad["ELEVATION-REQUESTED"] == 1.1031
    assert abs(r.angle_deg("ELEVATION-MEASURED") - np.rad2deg(1.09883)) < 1e-12
    assert r.motion_counter == (3, 382, 2, 0, 0, 0, 4, 0, 0, 0) and r.motion_counter_names[:2] == ("SITE", "DRIVE")
    assert r.rover_pose.frame == "ROVER_NAV_FRAME" and r.rover_pose.reference_frame == "SITE_FRAME"
    assert r.rover_pose.offset_m == (-1.90435, 33.2072, 1.32141)
    assert r.rsm_head_pose.offset_m == (0.804361, 0.559426, -1.90608)
    assert r.ccd_temperature_degc == -7.3158 and (r.lines, r.line_samples) == (256, 256)
    assert r.start_time_utc.startswith("2012-09-01T20:08:51.355") and r.sclk_start == "399801979.247"
    # the cache holds the record keyed by the label's hash, and gives back the same record
    files = list(cache.rglob("*.json"))
    assert len(files) == 1 and files[0].stem == r.sha256
    r2 = read_label(LBL)
    assert r2 == r


def test_edited_label_is_a_new_cache_key(cache, tmp_path):
    read_label(LBL)
    p = tmp_path / "x.LBL"
    p.write_text(LBL.read_text(encoding="latin-1").replace("(0.941373,0.343536,-1.92462)", "(0.941373,0.343536,-1.5)"),
                 encoding="latin-1")
    r = read_label(p)
    assert r.model.components["C"][2] == -1.5 and len(list(cache.rglob("*.json"))) == 2


def _bad(tmp_path, edit, name="bad.LBL") -> str:
    p = tmp_path / name
    p.write_text(edit(LBL.read_text(encoding="latin-1")), encoding="latin-1")
    with pytest.raises(BadInput) as e:
        parse_label(p)
    assert e.value.exit_code == 2 and str(p) in str(e.value)
    return str(e.value)


def _drop_group(text: str, group: str) -> str:
    a = text.index(f"GROUP                             = {group}")
    b = text.index(f"END_GROUP                         = {group}") + len(f"END_GROUP                         = {group}")
    return text[:a] + text[b:]


def test_missing_camera_group(tmp_path):
    msg = _bad(tmp_path, lambda t: _drop_group(t, "GEOMETRIC_CAMERA_MODEL_PARMS"))
    assert "GEOMETRIC_CAMERA_MODEL_PARMS" in msg and "no" in msg


def test_missing_rsm_group(tmp_path):
    assert "RSM_ARTICULATION_STATE_PARMS" in _bad(tmp_path, lambda t: _drop_group(t, "RSM_ARTICULATION_STATE_PARMS"))


def test_unknown_model_type(tmp_path):
    msg = _bad(tmp_path, lambda t: t.replace("MODEL_TYPE                      = CAHVOR", "MODEL_TYPE                      = PSPH"))
    assert "GEOMETRIC_CAMERA_MODEL_PARMS.MODEL_TYPE" in msg and "PSPH" in msg


def test_truncated_label(tmp_path):
    msg = _bad(tmp_path, lambda t: t[: len(t) // 2])
    assert "truncated" in msg and "END" in msg
    # cut inside a group (with an END glued on): the parser itself refuses
    msg = _bad(tmp_path, lambda t: t[: t.index("MODEL_COMPONENT_3")] + "\nEND\n", name="cut.LBL")
    assert "GEOMETRIC_CAMERA_MODEL_PARMS" in msg or "not a valid PDS3 label" in msg


def test_non_numeric_component(tmp_path):
    msg = _bad(tmp_path, lambda t: t.replace("(0.941373,0.343536,-1.92462)", "(0.941373,abc,-1.92462)"))
    assert "GEOMETRIC_CAMERA_MODEL_PARMS.MODEL_COMPONENT_1" in msg and "'abc'" in msg


def test_bad_label_through_the_cli_exits_2(tmp_path, cache):
    import subprocess
    import sys

    d = tmp_path / "labels"
    d.mkdir()
    (d / "a.LBL").write_text(LBL.read_text(encoding="latin-1").replace("MODEL_TYPE                      = CAHVOR",
                                                                       "MODEL_TYPE                      = XYZ"),
                             encoding="latin-1")
    r = subprocess.run([sys.executable, "-m", "pipeline.app.cli", "import-labels", str(d), "--out", str(tmp_path / "o")],
                       capture_output=True, text=True, env={**__import__("os").environ, "COLUMNS": "300"})
    assert r.returncode == 2, r.stderr
    assert "a.LBL" in r.stderr and "MODEL_TYPE" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "o").exists()


# ------------------------------------------------------- every camera model of labels_more
MORE = SHARED / "real/labels_more"
KINDS = {  # file prefix -> (rover, instrument, model type, width, height, mast device)
    "1f581291004": ("Opportunity (MER-B)", "FRONT_HAZCAM_RIGHT", "CAHVORE", 512, 512),
    "1n579700548": ("Opportunity (MER-B)", "NAVCAM_LEFT", "CAHV", 1024, 1024),
    "1p581379812": ("Opportunity (MER-B)", "PANCAM_LEFT", "CAHVOR", 1024, 1024),
    "NLF_0670": ("Perseverance (M2020)", "NAVCAM_LEFT", "CAHVORE", 1288, 968),
    "NRB_701384494": ("Curiosity (MSL)", "NAV_RIGHT_B", "CAHVOR", 1024, 1024),
    "NRF_0731": ("Perseverance (M2020)", "NAVCAM_RIGHT", "CAHVORE", 1288, 968),
    "RLB_701384675": ("Curiosity (MSL)", "RHAZ_LEFT_B", "CAHVORE", 1024, 1024),
}


def test_every_file_of_labels_more_imports_with_its_model_type(cache):
    from pipeline.tools.labels.cameras import find_camera_files, import_camera, round_trip_px

    files = find_camera_files(MORE)
    assert len(files) == len(KINDS) == 7  # the .IMG beside its label is not a camera file
    for f in files:
        c = import_camera(f)
        (want,) = [v for k, v in KINDS.items() if f.name.startswith(k)]
        assert (c.rover, c.instrument, c.kind, c.camera.width_px, c.camera.height_px) == want, f.name
        assert c.camera.kind == ("cahvore" if c.kind == "CAHVORE" else "cahvor")
        if c.kind == "CAHV":  # CAHV: no distortion terms
            assert np.allclose(c.camera.O, c.camera.A) and not c.camera.R.any()
        # the principal point (A.H, A.V) lies where the image size says (a model for another size would not);
        # the Mars 2020 tiles are subframes of a 5120 x 3840 detector, so only the MSL/MER frames are centred
        if not c.rover.startswith("Perseverance"):
            assert abs(c.camera.hc - c.camera.width_px / 2) < 0.05 * c.camera.width_px
        assert 0 < round_trip_px(c.camera) < 1e-6
        assert (c.config == "msl-curiosity") == c.instrument.startswith("NAV_")  # MSL Navcams only
        assert c.kind in c.summary() and c.instrument in c.summary()


def test_mer_label_groups_and_cahvore_type():
    r = parse_label(MORE / "1f581291004ednd2fcp1121r0m1.img.lbl")
    assert (r.instrument_host, r.mast_device, r.model.reference_frame) == ("MER1", "PMA", "ROVER_FRAME")
    assert r.model.components["T"] == (3.0,) and r.model.components["P"] == (0.37,)
    assert abs(r.rsm_rad["AZIMUTH-MEASURED"] - 3.03996) < 1e-12 and r.rover_pose.frame == "ROVER_FRAME"
    from pipeline.cameras.cahvor import cahvor_from_components

    assert cahvor_from_components("h", "f", (512, 512), r.model.components, "CAHVORE").linearity == 0.37


def test_cahvore_without_type_gets_the_hazcam_linearity_and_says_so():
    """MSL labels give C..E only: the linearity is assumed (0.37); the rear Hazcam's field then is its 124 deg."""
    from pipeline.cameras.cahvor import label_linearity
    from pipeline.tools.labels.cameras import import_camera

    c = import_camera(MORE / "RLB_701384675RAS_F0933408RHAZ00337M1.LBL")
    assert c.camera.linearity == 0.37 and "assumed" in c.linearity_source
    d = c.camera.unproject(np.array([[-0.5, 511.5], [1023.5, 511.5]]))
    assert 123.0 < np.degrees(np.arccos(d[0] @ d[1])) < 127.0
    with pytest.raises(ValueError, match="expected 1, 2"):
        label_linearity({"T": (4.0,)})


def test_bad_cahvore_type_and_bad_raw_json(tmp_path):
    src = (MORE / "1f581291004ednd2fcp1121r0m1.img.lbl").read_text(encoding="latin-1")
    p = tmp_path / "t.lbl"
    p.write_text(src.replace("MODEL_COMPONENT_8               = 3.0", "MODEL_COMPONENT_8               = 7.0"),
                 encoding="latin-1")
    with pytest.raises(BadInput) as e:
        parse_label(p)
    assert "MODEL_COMPONENT_8" in str(e.value) and "7.0" in str(e.value)
    import json

    from pipeline.formats.raw_metadata import read_raw_metadata

    good = json.loads((MORE / "NLF_0670_0726421423_362ECM_N0320604NCAM08111_01_095J01-metadata.json").read_text())
    for edit, field, words in (
            (lambda d: d.update(camera_model_type="PSPH"), "camera_model_type", "PSPH"),
            (lambda d: d.update(camera_model_component_list=d["camera_model_component_list"].rsplit(";", 1)[0]),
             "camera_model_component_list", "needs 9"),
            (lambda d: d.update(dimension="(1288.5,968)"), "dimension", "whole pixels"),
            (lambda d: d.pop("camera_model_type"), "camera_model_type", "missing")):
        bad = dict(good)
        edit(bad)
        q = tmp_path / "m-metadata.json"
        q.write_text(json.dumps(bad))
        with pytest.raises(BadInput) as e:
            read_raw_metadata(q)
        assert e.value.exit_code == 2 and field in str(e.value) and words in str(e.value) and str(q) in str(e.value)
