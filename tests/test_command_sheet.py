"""Command sheets: schema validity, atomic writing, rendering."""

import json

import pytest

from pipeline.command_sheet import build_sheet, load_sheet, render_text, validate_sheet, write_sheet
from pipeline.errors import BadInput, MastaimError
from pipeline.settings import Settings
from pipeline.targets import Target
from stages.aim.plan import plan_targets


@pytest.fixture
def sheet(model):
    ts = [Target(id="a", rover_m=(-0.3, 0.5, 3.0), range_m=(1.5, 6.0)),
          Target(id="far", rover_m=(-0.3, 0.5, 14.0), range_m=(1.5, 6.0))]
    cmds, refused = plan_targets(model, ts, None, Settings())
    return build_sheet(station=None, rover=model, inputs=[{"role": "rover", "path": str(model.path), "sha256": model.sha256}],
                       settings=Settings(), rover_pose=None, current_mast_deg=(0, 0),
                       commands=[c.model_dump(mode="json") for c in cmds], refused=[r.model_dump(mode="json") for r in refused])


def test_sheet_validates_and_has_the_contract_fields(sheet):
    validate_sheet(sheet)
    c = sheet["commands"][0]
    assert c["flow"] == "same_station"
    assert set(c["mast"]) == {"yaw_deg", "pitch_deg"}
    assert c["mscam"]["roi_windows"] == [27, 28, 29, 35, 36, 37]
    assert c["solver"]["residual_px"] < 1e-3
    assert sheet["refused"][0]["target_id"] == "far" and sheet["refused"][0]["check"] == "science_range"


def test_schema_rejects_a_broken_sheet(sheet):
    del sheet["commands"][0]["mast"]["yaw_deg"]
    with pytest.raises(MastaimError, match="schema"):
        validate_sheet(sheet)


def test_write_is_atomic_and_validates_first(sheet, tmp_path):
    path = tmp_path / "sheet.json"
    write_sheet(sheet, path)
    before = path.read_bytes()
    assert load_sheet(path)["commands"][0]["target_id"] == "a"
    broken = json.loads(before)
    broken["commands"][0]["mscam"]["roi_windows"] = []
    with pytest.raises(MastaimError):
        write_sheet(broken, path)
    assert path.read_bytes() == before  # the earlier sheet is intact
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_load_rejects_non_sheets(tmp_path):
    p = tmp_path / "x.json"
    p.write_text('{"schema": "other"}')
    with pytest.raises(BadInput, match=str(p)):
        load_sheet(p)


def test_rendering_lists_commands_and_refusals(sheet):
    text = render_text(sheet)
    assert "MASTAIM COMMAND SHEET" in text and "27,28,29,35,36,37" in text and "REFUSED" in text
