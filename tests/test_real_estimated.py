"""station.yaml's ``estimated``: which mast angles / rover pose values are estimated, and how; validated by the strict
loader, written by import-pair, repeated by every product that carries the station's angles."""

from __future__ import annotations

import json
import shutil

import pytest
import yaml

from pipeline.errors import BadInput
from pipeline.inputs.station import Station
from tests.conftest import MINI_SETTINGS, SHARED

PAIR = SHARED / "real" / "msl_navcam_pair_sol1431"
NLB = PAIR / "NLB_524534514EDR_F0562034NCAM00280M_.jpeg"
NRB = PAIR / "NRB_524534514EDR_F0562034NCAM00280M_.jpeg"
HAND = {"method": "by hand, for the test", "mast_angles": [{"pair": "001", "angles": ["pitch_deg"]}],
        "rover_pose": ["heading_deg"]}
STATEMENT = "estimated: navcam pair 001 pitch_deg, rover pose heading_deg (by hand, for the test)"


def _station(mini_build, tmp_path, estimated=None):
    st = tmp_path / "A"
    shutil.copytree(mini_build / "A", st, ignore=shutil.ignore_patterns("truth"))
    if estimated is not None:
        info = yaml.safe_load((st / "station.yaml").read_text())
        info["estimated"] = estimated
        (st / "station.yaml").write_text(yaml.safe_dump(info, sort_keys=False))
    return st


def test_a_station_without_estimated_loads_as_before_and_one_with_it_is_validated(mini_build, tmp_path):
    old = Station.open(mini_build / "A")
    assert old.info.estimated is None and "estimated" not in old.info.model_dump(exclude_unset=True)
    st = Station.open(_station(mini_build, tmp_path / "ok", HAND))
    e = st.info.estimated
    assert e.pair_angles("001") == ["pitch_deg"] and e.pair_angles("000") == [] and e.rover_pose == ["heading_deg"]
    assert e.describe() == STATEMENT
    assert st.info.model_copy(update={"estimated": None}) == old.info  # nothing else read differently
    bad = [({**HAND, "mast_angles": [{"pair": "009", "angles": ["yaw_deg"]}]}, "estimated.mast_angles[0].pair", "009"),
           ({**HAND, "mast_angles": [{"pair": "000", "angles": ["roll_deg"]}]}, "estimated.mast_angles", "roll_deg"),
           ({"method": "nothing named"}, "estimated", "names nothing"),
           ({**HAND, "by": "someone"}, "estimated.by", "by"),
           ({**HAND, "rover_pose": ["roll_deg", "roll_deg"]}, "estimated.rover_pose", "listed twice"),
           ({k: v for k, v in HAND.items() if k != "method"}, "estimated.method", "method")]
    for i, (est, field, word) in enumerate(bad):
        with pytest.raises(BadInput) as exc:
            Station.open(_station(mini_build, tmp_path / f"bad{i}", est))
        msg = str(exc.value)
        assert exc.value.exit_code == 2 and "station.yaml" in msg and field in msg and word in msg, msg


@pytest.mark.slow
def test_every_product_carrying_the_station_angles_marks_them_estimated(mini_runs, mini_build, tmp_path):
    """The mini day A redone on its station with ``estimated``: the stage manifests that read the station (their
    figures untouched), the sheet's pose source, the report and the page's workspace info say what is estimated;
    the reference day (nothing estimated) says nothing."""
    from pipeline.app.day import make_request, run_day
    from pipeline.app.server.session import Session
    from pipeline.products.sheet import load_sheet
    from tests.test_day_pipeline import copy_ws

    ref = mini_runs["root"] / "A"
    ws = copy_ws(ref, tmp_path / "ws")
    run_day(make_request(_station(mini_build, tmp_path, HAND), settings_file=MINI_SETTINGS), ws)
    marked = []
    for m in sorted((ws / "stages").glob("*/manifest.json")):
        man, old = json.loads(m.read_text()), json.loads((ref / m.relative_to(ws)).read_text())
        assert "station_estimated" not in old
        reads_station = any("station.yaml" in k or "navcam.yaml" in k for k in man["description"]["inputs"])
        if man["key"] != old["key"] and reads_station:  # rerun on the new station.yaml
            assert man["station_estimated"]["statement"] == STATEMENT and man["station_estimated"]["rover_pose"] == [
                "heading_deg"], m
            marked.append(man["stage"])
        else:
            assert "station_estimated" not in man, m
    assert {"cloud", "dem", "pick", "aim", "sheet", "report"} <= set(marked), marked
    assert load_sheet(ws / "sheet.json").rover_pose.source == f"telemetry; {STATEMENT}"
    assert load_sheet(ref / "sheet.json").rover_pose.source == "telemetry"
    assert STATEMENT in (ws / "stages" / "report" / "report.md").read_text()
    assert "estimated" not in (ref / "stages" / "report" / "report.md").read_text()
    info, ref_info = Session(ws).info(), Session(copy_ws(ref, tmp_path / "ref")).info()
    assert info.estimated == STATEMENT and ref_info.estimated is None
    assert {n.pair: n.estimated for n in info.navcam} == {"000": [], "001": ["pitch_deg"], "002": []}
    assert all(n.estimated == [] for n in ref_info.navcam)


def test_import_pair_writes_what_it_estimated(tmp_path):
    if not NLB.is_file():
        pytest.skip(f"the real Navcam pair is not there: {PAIR} (../shared/real beside the repository)")
    from pipeline.rover.model import RoverModel
    from pipeline.tools.labels.real_pair import import_real_pair

    r = import_real_pair(NLB, NRB, tmp_path / "st", sol=1431, station_id="sol1431")
    st = Station.open(tmp_path / "st")
    e = st.info.estimated
    assert e.pair_angles("000") == ["yaw_deg", "pitch_deg"] and e.rover_pose == ["pitch_deg", "roll_deg"]
    assert "ground plane" in e.method and f"{r.estimated.n_points} points" in e.method
    # the rover has no MSCam: the station's config aims the left Navcam, and says so
    model = RoverModel.load(st.rover_ref())
    assert model.config.aim_camera == "navcam_left" and "no MSCam" in model.config.mast.note
    assert (model.mscam.grid.n_rows, model.mscam.grid.n_cols) == (1, 1)
