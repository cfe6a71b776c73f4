"""The CLI wiring of features built below it: aim --workspace, pick --replace, the unchecked-commands warning of
simulate/spice, spice --epoch, the real-data verbs (import-labels' flagged frames, cameras, import-pair),
run/handoff --traverse, and the traverse verb with status on its folder."""

import json
import shutil

import pytest
from typer.testing import CliRunner

from pipeline.app.cli import app
from tests.conftest import MINI_SETTINGS, SHARED
from tests.test_traverse_chain import chain_build, chain_runs  # noqa: F401  (the mini chain's fixtures)

runner = CliRunner()
REAL = SHARED / "real"
needs_real = pytest.mark.skipif(not REAL.is_dir(), reason=f"the real data folder {REAL} is absent (../shared/real)")


def _run(*args):
    return runner.invoke(app, [str(a) for a in args], catch_exceptions=False)


def _copy_ws(mini_runs, tmp_path, sid="A"):
    ws = tmp_path / sid
    shutil.copytree(mini_runs["root"] / sid, ws, ignore=shutil.ignore_patterns(".lock"))
    return ws


# ------------------------------------------------------------------------------------------ aim --workspace
def test_aim_with_the_workspace_refuses_what_the_day_refuses_and_without_it_warns(mini_runs, tmp_path):
    ws = _copy_ws(mini_runs, tmp_path)
    r = _run("aim", "--workspace", ws, "--json")
    s = json.loads(r.stdout)
    assert r.exit_code == 3 and ("soil_hidden", "visibility") in [(x["target_id"], x["check"]) for x in s["refused"]]
    assert s["commands"] and all(c["unchecked"] == [] for c in s["commands"])
    assert "UNCHECKED" not in r.stderr
    day = json.loads((mini_runs["root"] / "A" / "sheet.json").read_text())
    assert [(c["target_id"], c["mast"]) for c in s["commands"]] == [(c["target_id"], c["mast"]) for c in day["commands"]]
    # the same station without its workspace: every command unchecked, said once on stderr
    r = _run("aim", "--station", mini_runs["build"] / "A")
    warn = [ln for ln in r.stderr.splitlines() if ln.startswith("warning")]
    assert r.exit_code in (0, 3) and len(warn) == 1 and "UNCHECKED" in warn[0] and "soil_hidden (pick+visibility)" in warn[0]
    assert "--workspace" in _run("aim", "--help").stdout
    r = _run("aim", "--workspace", tmp_path / "nowhere")
    assert r.exit_code == 2 and "--workspace" in r.stderr


# ------------------------------------------------------------------------------------------ pick --replace
def test_pick_replace_picks_a_reused_id_again(mini_runs, tmp_path):
    from pipeline.inputs.catalogue import Catalogue

    ws = _copy_ws(mini_runs, tmp_path)
    n, e = mini_runs["A"].sheet["commands"][0]["target"]["site_ned_m"][:2]
    assert _run("pick", ws, "--site", n, e, "--id", "mine1").exit_code == 0
    r = _run("pick", ws, "--site", n + 0.3, e, "--id", "mine1")
    assert r.exit_code == 2 and "--replace" in r.stderr
    r = _run("pick", ws, "--site", n + 0.3, e, "--id", "mine1", "--replace", "--json")
    assert r.exit_code == 0, r.output
    assert [p["id"] for p in json.loads(r.stdout)["picked"]] == ["mine1"]
    cat = Catalogue.of_workspace(ws)
    (h,) = cat.history("mine1")
    cat.close()
    assert 0 <= abs(h["site_ned_m"][0] - (n + 0.3)) < 1e-9


# ------------------------------------------------------------------------------------------ simulate / spice
@pytest.fixture
def unchecked_sheet(mini_runs, tmp_path):
    out = tmp_path / "adhoc.json"
    r = _run("aim", "--station", mini_runs["build"] / "A", "--out", out)
    assert r.exit_code in (0, 3) and out.is_file(), r.output  # 3: a target out of the science range
    return out


def test_simulate_and_spice_of_an_unchecked_sheet_warn_on_stderr(mini_runs, unchecked_sheet, tmp_path):
    r = _run("simulate", unchecked_sheet, "--station", mini_runs["build"] / "A", "--out", tmp_path / "sim",
             "--no-render", "--no-frames", "--json")
    assert r.exit_code in (0, 3), r.output
    assert "UNCHECKED" in r.stderr and "warning" in r.stderr and "UNCHECKED" not in r.stdout
    json.loads(r.stdout)  # the warning is not in the document
    assert not (tmp_path / "sim").exists() or not list((tmp_path / "sim").rglob("*.png"))  # --no-render renders nothing
    r = _run("spice", unchecked_sheet, "--out", tmp_path / "k")
    assert r.exit_code == 0, r.output
    assert "warning" in r.stderr and "UNCHECKED" in r.stderr
    # the day's sheet: every command checked, no warning
    r = _run("spice", mini_runs["root"] / "A" / "sheet.json", "--out", tmp_path / "k2")
    assert r.exit_code == 0 and "UNCHECKED" not in r.stderr, r.output


def test_spice_epoch_sets_the_first_command_and_the_hint_loads_from_the_folder(unchecked_sheet, tmp_path):
    out = tmp_path / "k"
    r = _run("spice", unchecked_sheet, "--out", out, "--epoch", "2026-03-01T10:30:00Z", "--json")
    assert r.exit_code == 0, r.output
    tl = json.loads(r.stdout)["timeline"]
    assert tl["epoch_utc"].startswith("2026-03-01T10:30:00") and tl["epoch_source"] == "given epoch"
    r = _run("spice", unchecked_sheet, "--out", out)
    meta = [p.name for p in out.iterdir() if p.suffix == ".tm"]
    assert len(meta) == 1 and f"cd {out} && furnsh('{meta[0]}')" in " ".join(r.stdout.split())
    assert _run("spice", unchecked_sheet, "--out", out, "--epoch", "yesterday").exit_code == 2


# ------------------------------------------------------------------------------------------ real data verbs
@needs_real
def test_import_labels_prints_the_flagged_frames_and_excluded_pairs(tmp_path):
    from tests.test_label_import import STEM, _left, _right_from_left

    d = tmp_path / "labels"
    _left(d)
    _right_from_left(d)
    left = d / f"{STEM}1.LBL"
    left.write_text(left.read_text(encoding="latin-1").replace("(3.15249 <rad>,", "(3.19249 <rad>,"),
                    encoding="latin-1")  # the left frame slewed 2.3 deg: off the chain, its pair excluded
    r = _run("import-labels", d, "--out", tmp_path / "o", "--json")
    doc = json.loads(r.stdout)
    assert r.exit_code == 0 and doc["stereo_stations"] == []
    assert [f["product_id"] for f in doc["flagged"]][:1] == [f"{STEM}1"] and "no mast pose" in doc["flagged"][0]["reason"]
    ((pair),) = doc["excluded_pairs"]
    assert pair["left"] == f"{STEM}1" and "no mast pose" in pair["why"]
    r = _run("import-labels", d, "--out", tmp_path / "o2")
    text = " ".join(r.stdout.split())
    assert f"flagged {STEM}1 (sol 26, NAV_LEFT_A)" in text and f"pair excluded {STEM}1 +" in text


@needs_real
def test_cameras_prints_each_labels_camera_model(tmp_path):
    r = _run("cameras", REAL / "labels_more", "--json")
    doc = json.loads(r.stdout)
    assert r.exit_code == 0 and doc["schema"] == "mastaim.cameras/1"
    by = {c["product_id"]: c for c in doc["cameras"]}
    nav = next(c for c in doc["cameras"] if c["instrument"] == "NAV_RIGHT_B")
    assert nav["kind"] == "CAHVOR" and nav["size_px"] == [1024, 1024] and nav["config"] == "msl-curiosity"
    assert len(by) == len(doc["cameras"]) >= 5
    r = _run("cameras", REAL / "labels_more" / "NRB_701384494RAD_F0933408NCAM00200M1.LBL")
    assert r.exit_code == 0 and len(r.stdout.strip().splitlines()) == 1 and "NAV_RIGHT_B CAHVOR 1024x1024" in r.stdout
    r = _run("cameras", tmp_path / "none")
    assert r.exit_code == 2 and "label folder not found" in r.stderr
    (tmp_path / "empty").mkdir()
    assert _run("cameras", tmp_path / "empty").exit_code == 2


@needs_real
def test_import_pair_writes_a_station_archive_that_opens(tmp_path):
    from pipeline.inputs.station import Station

    pair = REAL / "msl_navcam_pair_sol1431"
    left, right = (pair / f"N{s}B_524534514EDR_F0562034NCAM00280M_.jpeg" for s in "LR")
    out = tmp_path / "st"
    r = _run("import-pair", left, right, "--out", out, "--id", "sol1431", "--sol", 1431, "--json")
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert doc["schema"] == "mastaim.import_pair/1" and doc["size_px"] == [1024, 1024]
    est = doc["estimated"]  # no label: the mast angles estimated from the ground
    assert 170 < est["azimuth_deg"] < 190 and est["n_points"] > 1000 and est["method"]
    st = Station.open(out)
    assert st.id == "sol1431" and len(st.navcam.pairs) == 1
    r = _run("import-pair", left, right, "--out", out)
    assert r.exit_code == 0 and "(estimated, no label)" in r.stdout and "estimated: azimuth_deg" in r.stdout
    r = _run("import-pair", left, right, "--out", pair / "inside")
    assert r.exit_code == 2 and not (pair / "inside").exists()


# ------------------------------------------------------------------------------------------ traverse
def test_run_traverse_is_validated_naming_the_option(mini_runs, tmp_path):
    st = mini_runs["build"] / "B"
    r = _run("run", st, "--out", tmp_path / "ws", "--settings", MINI_SETTINGS, "--traverse", tmp_path)
    assert r.exit_code == 2 and "--traverse" in r.stderr and "--previous" in r.stderr
    r = _run("run", st, "--out", tmp_path / "ws", "--settings", MINI_SETTINGS, "--previous", mini_runs["root"] / "A",
             "--traverse", tmp_path / "nowhere")
    assert r.exit_code == 2 and "--traverse" in r.stderr and "no traverse here" in r.stderr
    assert not (tmp_path / "ws").exists()
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "traverse.json").write_text("{}")
    r = _run("handoff", "--from", mini_runs["root"] / "A", "--to", _copy_ws(mini_runs, tmp_path, "B"), "--traverse", bad)
    assert r.exit_code == 2 and "traverse.json" in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.output
    from pipeline.app.day import rebased_request, recorded_request
    from pipeline.errors import BadInput

    with pytest.raises(BadInput) as e:
        rebased_request(recorded_request(mini_runs["root"] / "B"), traverse=tmp_path / "nowhere")
    assert e.value.field == "--traverse"


@pytest.mark.slow
def test_the_traverse_verb_solves_the_chain_and_status_shows_it(chain_runs, tmp_path):
    """A, B, C with C (given by its workspace) opening a new frame: traverse.json, the JSON's stations and edges;
    status on the folder shows the stations in their frames and the edges; run C again with --traverse."""
    from pipeline.traverse.model import Traverse

    ws = {s: chain_runs[s].workspace for s in "ABC"}
    out = tmp_path / "tr"
    r = _run("traverse", ws["A"], ws["B"], ws["C"], "--out", out, "--new-frame", ws["C"], "--no-loop-closures",
             "--json")
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert doc["schema"] == "mastaim.traverse/1" and [s["id"] for s in doc["stations"]] == ["A", "B", "C"]
    assert [(e["kind"], e["from_station"], e["to_station"]) for e in doc["edges"]] == [
        ("odometry", "A", "B"), ("odometry", "B", "C"), ("registration", "A", "B"), ("registration", "B", "C")]
    tr = Traverse.load(out)
    assert tr.station("C").opens_frame and [f.name for f in tr.frames] == ["site_mini", "site_mini.2"]
    r = _run("status", out)
    text = r.stdout
    assert r.exit_code == 0 and "site_mini.2 (opens it)" in text and "registration" in text and "odometry" in text
    rows = [ln for ln in text.splitlines() if "│ registration" in ln or "┃ registration" in ln or " registration " in ln]
    assert len(rows) == 2 and all("yes" in ln for ln in rows)
    assert json.loads(_run("status", out, "--json").stdout)["traverse"]["stations"][2]["frame"] == "site_mini.2"
    r = _run("traverse", ws["A"], ws["B"], "--out", ws["A"] / "tr")  # never inside an input workspace
    assert r.exit_code == 2 and "--out" in r.stderr
    # C's day again, its previous station B posed by the traverse's graph
    c = tmp_path / "C"
    shutil.copytree(ws["C"], c, ignore=shutil.ignore_patterns(".lock"))
    r = _run("handoff", "--from", ws["B"], "--to", c, "--traverse", out, "--json")
    assert r.exit_code in (0, 3), r.output
    assert json.loads((c / "request.json").read_text())["traverse"] == str(out.resolve())
