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
