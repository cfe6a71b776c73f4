"""The chain-of-three site-frame error (issue 30): a station's displacement is relative to the previous
station's corrected pose, never to its telemetry.

On the code before the fix, station C of the mini chain (A -> B 3.2 m -> C 3.0 m) was placed in the frame of B's
telemetry: its sheet pose was off the truth by 0.25 m and 1.43 deg (B's odometry error); with the fix 5 mm and
0.01 deg.  A, B, C are built by the traverse simulator (pipeline/tools/simulator/traverse.py) into a cache.
"""

from __future__ import annotations

import fcntl
import hashlib
from pathlib import Path

import numpy as np
import pytest
import yaml

from pipeline.geometry.frames import (
    T_site_rover_from_pose,
    hpr_deg_from_T_site_rover,
    invert_T,
    transform_points,
)
from tests.conftest import (
    DATA,
    MINI_SETTINGS,
    _once_per_session,
    _repo_tag,
    cached_build,
    carry_rover,
)

CHAIN = DATA / "mini_traverse.yaml"


def _fingerprint() -> str:
    from pipeline.run.codehash import code_key, module_closure

    h = hashlib.sha256(CHAIN.read_bytes() + (DATA / "mini_rover.yaml").read_bytes())
    h.update(code_key(module_closure("pipeline.tools.simulator.traverse")).encode())
    return h.hexdigest()


def build_chain(dest: Path) -> Path:
    """Build the mini chain's stations A, B, C into ``dest`` (each carrying the mini rover config)."""
    from pipeline.tools.simulator.traverse import TraverseScenario, build_traverse

    raw = yaml.safe_load(CHAIN.read_text())
    raw["rover_config"] = str(DATA / "mini_rover.yaml")
    build_traverse(TraverseScenario.model_validate(raw), dest)
    return carry_rover(dest, ("A", "B", "C"))


@pytest.fixture(scope="module")
def chain_build() -> Path:
    return cached_build("build_mini_traverse", _fingerprint(), build_chain)


@pytest.fixture(scope="module")
def chain_runs(chain_build, tmp_path_factory):
    """The days of A, B (previous A), C (previous B); kept between sessions (the stage keys decide reuse)."""
    from pipeline.app.day import make_request, run_day

    root = tmp_path_factory.getbasetemp().parent / f"chain_runs-{_repo_tag()}"
    root.mkdir(parents=True, exist_ok=True)

    def run():
        out, prev = {}, None
        for sid in ("A", "B", "C"):
            out[sid] = run_day(make_request(chain_build / sid, settings_file=MINI_SETTINGS, previous=prev), root / sid)
            prev = root / sid
        return out

    with open(root / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        return _once_per_session(root, run)


def _truth(build: Path, sid: str) -> np.ndarray:
    t = yaml.safe_load((build / sid / "truth" / "pose.yaml").read_text())
    return T_site_rover_from_pose(t["position_ned_m"], t["heading_deg"], t["pitch_deg"], t["roll_deg"])


@pytest.mark.slow
def test_the_third_station_is_placed_in_the_site_frame_not_in_the_previous_telemetry(chain_build, chain_runs):
    # the chain is one that shows the error: B's telemetry is off by decimetres and more than a degree
    tel = yaml.safe_load((chain_build / "B" / "station.yaml").read_text())["rover_pose"]
    T_tel_b = T_site_rover_from_pose(tel["position_ned_m"], tel["heading_deg"], tel["pitch_deg"], tel["roll_deg"])
    tb = _truth(chain_build, "B")
    assert np.linalg.norm(T_tel_b[:3, 3] - tb[:3, 3]) > 0.15
    c = chain_runs["C"].sheet
    assert c["rover_pose"]["source"] == "displacement from station B"
    p = c["rover_pose"]
    tc = _truth(chain_build, "C")
    pos_err = float(np.linalg.norm(np.array(p["position_ned_m"]) - tc[:3, 3]))
    head_err = float(abs(p["heading_deg"] - hpr_deg_from_T_site_rover(tc)[1][0]))
    assert 0 < pos_err < 0.03, pos_err  # before the fix: 0.25 m
    assert 0 < head_err < 0.1, head_err  # before the fix: 1.43 deg


@pytest.mark.slow
def test_the_displacement_prior_is_the_previous_corrected_pose_and_the_drive(chain_build, chain_runs):
    """C's displacement starts from B's corrected pose (B's sheet: its own displacement) composed with the B -> C
    odometry, with C's stated drive sigma -- not from C's absolute telemetry, which carries B's drift (before
    the fix the prior was C's telemetry, 0.25 m and 1.4 deg off the chained one)."""
    from pipeline.products.artifacts import load_displacement
    from pipeline.run.workspace import Workspace

    def tel(sid):
        p = yaml.safe_load((chain_build / sid / "station.yaml").read_text())["rover_pose"]
        return T_site_rover_from_pose(p["position_ned_m"], p["heading_deg"], p["pitch_deg"], p["roll_deg"]), p

    pb = chain_runs["B"].sheet["rover_pose"]
    T_b = T_site_rover_from_pose(pb["position_ned_m"], pb["heading_deg"], pb["pitch_deg"], pb["roll_deg"])
    (T_tel_b, _), (T_tel_c, sc) = tel("B"), tel("C")
    want = T_b @ invert_T(T_tel_b) @ T_tel_c
    rec = load_displacement(Workspace(chain_runs["C"].workspace))
    assert np.linalg.norm(np.array(rec.prior.position_ned_m) - want[:3, 3]) < 1e-3
    assert abs(rec.prior.heading_deg - hpr_deg_from_T_site_rover(want)[1][0]) < 1e-3
    assert np.linalg.norm(np.array(rec.prior.position_ned_m) - T_tel_c[:3, 3]) > 0.1  # not the telemetry
    assert abs(rec.prior_sigma[0] - sc["position_sigma_m"]) < 1e-6 and abs(rec.prior_sigma[1] - sc["heading_sigma_deg"]) < 1e-3


@pytest.mark.slow
def test_the_target_handed_from_the_second_station_is_aimed_at_its_true_place(chain_build, chain_runs):
    """B's far rock, handed to C: its point in C's rover frame as commanded against the truth."""
    cmd = next(x for x in chain_runs["C"].sheet["commands"] if x["target_id"] == "rock_bc")
    truth = {t["id"]: t for t in yaml.safe_load((chain_build / "B" / "truth" / "targets.yaml").read_text())["targets"]}
    p_true_c = transform_points(invert_T(_truth(chain_build, "C")), np.array(truth["rock_bc"]["site_ned_m"]))
    err = float(np.linalg.norm(np.array(cmd["target"]["rover_m"]) - p_true_c))
    assert 0 < err < 0.06, err  # before the fix: the C pose error (0.25 m, 1.4 deg at 3 m) moved it


@pytest.mark.slow
def test_the_previous_station_is_posed_at_its_corrected_pose_with_its_picks(chain_build, chain_runs):
    """Hand check on the chain's B: its sheet states its displacement pose; as a previous station B carries that
    pose (not its telemetry) and its picks move by T_corrected inv(T_telemetry)."""
    from pipeline.inputs.station import Station
    from pipeline.products.artifacts import load_picks, sheet_path
    from pipeline.products.context import PreviousStation
    from pipeline.products.sheet import load_sheet
    from pipeline.run.workspace import Workspace

    w = Workspace(chain_runs["B"].workspace)
    st = Station.open(chain_build / "B")
    sheet = load_sheet(sheet_path(w))
    assert sheet["rover_pose"]["source"].startswith("displacement")
    prev = PreviousStation.posed(w, st, sheet, load_picks(w), [], {})
    p = sheet["rover_pose"]
    T_sheet = T_site_rover_from_pose(p["position_ned_m"], p["heading_deg"], p["pitch_deg"], p["roll_deg"])
    assert np.allclose(prev.T_site_rover, T_sheet, atol=1e-9)
    assert np.allclose(prev.station.T_site_rover(), T_sheet, atol=1e-9)
    assert not np.allclose(prev.telemetry.T_site_rover(), T_sheet, atol=1e-3)
    M = T_sheet @ invert_T(st.T_site_rover())
    for a, b in zip(load_picks(w).picked, prev.picks.picked):
        assert np.allclose(b.p_site, transform_points(M, a.p_site), atol=1e-9)
        assert 0 < np.linalg.norm(b.p_site - a.p_site)


@pytest.mark.slow
def test_the_traverse_of_the_chain_is_solved_in_its_site_frames(chain_build, chain_runs, tmp_path):
    """A, B, C as a traverse, C opening a new site frame: every station within a few cm and hundredths of a degree
    of the truth (telemetry: decimetres, degrees), its error within 4 sigma; C at the origin of its own frame; the
    targets where the truth has them, through the links."""
    from pipeline.app.traverse import build_traverse
    from pipeline.traverse.model import Traverse

    build_traverse([chain_runs[s].workspace for s in "ABC"], tmp_path, new_frames=["C"], loop_closures=False)
    tr = Traverse.load(tmp_path)
    assert [(e.kind, e.from_station, e.to_station) for e in tr.edges] == [
        ("odometry", "A", "B"), ("odometry", "B", "C"), ("registration", "A", "B"), ("registration", "B", "C")]
    assert [f.name for f in tr.frames] == ["site_mini", "site_mini.2"] and tr.station("C").opens_frame
    assert np.allclose(tr.station("C").pose.matrix[:3, 3], 0, atol=1e-9)
    for sid in "BC":
        T, C = tr.pose_in(sid, "site_mini")
        tt = _truth(chain_build, sid)
        e_pos = np.linalg.norm(T[:3, 3] - tt[:3, 3])
        e_tel = np.linalg.norm(tr.station(sid).telemetry.matrix[:3, 3] - tt[:3, 3])
        assert 0 < e_pos < 0.03, (sid, e_pos)
        assert e_tel > 0.15, (sid, e_tel)
        d_head = np.deg2rad(hpr_deg_from_T_site_rover(T)[1][0] - hpr_deg_from_T_site_rover(tt)[1][0])
        assert 0 < abs(d_head) < 4 * np.sqrt(C[2, 2]), (sid, d_head, np.sqrt(C[2, 2]))
    truth = {t["id"]: t for t in yaml.safe_load((chain_build / "B" / "truth" / "targets.yaml").read_text())["targets"]}
    p, Cp = tr.target_in("rock_bc", "site_mini")
    assert 0 < np.linalg.norm(p[:2] - np.array(truth["rock_bc"]["site_ned_m"][:2])) < 0.05
    q, Cq = tr.target_in("rock_bc", "site_mini.2")  # the same point in C's frame: moved by C's origin only
    assert np.allclose(q, p - tr.pose_in("C", "site_mini")[0][:3, 3], atol=1e-9)
    assert np.trace(Cq) > np.trace(Cp)  # the link's uncertainty adds


@pytest.mark.slow
def test_a_day_in_a_traverse_takes_the_previous_pose_from_the_graph(chain_runs, tmp_path):
    """C's day with ``traverse``: its previous station B is posed where the traverse's graph puts B (not at B's
    telemetry, nor at B's sheet when the graph differs from it); a traverse without B's workspace is refused."""
    from pipeline.app.day import open_day, recorded_request
    from pipeline.app.traverse import build_traverse
    from pipeline.errors import BadInput

    ws = {s: chain_runs[s].workspace for s in "ABC"}
    tr = build_traverse([ws["A"], ws["B"], ws["C"]], tmp_path / "abc", loop_closures=False)
    req = recorded_request(ws["C"]).model_copy(update={"traverse": tmp_path / "abc"})
    prev = open_day(req, ws["C"], out_option=None).previous
    T_graph = tr.pose_in("B", "site_mini")[0]
    assert prev.pose_source.startswith("traverse") and np.allclose(prev.T_site_rover, T_graph, atol=1e-9)
    assert prev.cov6 is not None and prev.cov6.shape == (6, 6)
    plain = open_day(recorded_request(ws["C"]), ws["C"], out_option=None).previous
    assert 0 < np.linalg.norm(plain.T_site_rover[:3, 3] - T_graph[:3, 3]) < 0.01  # the graph fused B's two edges
    assert plain.pose_key != prev.pose_key
    bad = recorded_request(ws["C"]).model_copy(update={"traverse": tmp_path / "nowhere"})
    with pytest.raises(BadInput, match="no traverse here"):
        open_day(bad, ws["C"], out_option=None)
    # a traverse that does not hold B's workspace
    only_a = tmp_path / "a"
    build_traverse([ws["A"]], only_a, loop_closures=False)
    with pytest.raises(BadInput, match="holds no station of workspace") as e:
        open_day(recorded_request(ws["C"]).model_copy(update={"traverse": only_a}), ws["C"], out_option=None)
    assert e.value.field == "--traverse"


@pytest.mark.slow
def test_a_loop_back_to_earlier_ground_enters_the_graph(chain_build, chain_runs, tmp_path):
    """C is 6.2 m from A: registered against A too (not only B), that edge tightens C's pose."""
    from pipeline.app.traverse import build_traverse

    ws = [chain_runs[s].workspace for s in "ABC"]
    chain = build_traverse(ws, tmp_path / "chain", loop_closures=False)
    loop = build_traverse(ws, tmp_path / "loop", loop_closures=True)
    extra = [e for e in loop.edges if e.detail.get("loop_closure")]
    assert [(e.from_station, e.to_station) for e in extra] == [("A", "C")]
    sig = {n: np.sqrt(np.trace(t.pose_in("C", "site_mini")[1][3:5, 3:5])) for n, t in (("chain", chain), ("loop", loop))}
    assert 0 < sig["loop"] < 0.9 * sig["chain"], sig
    T, _ = loop.pose_in("C", "site_mini")
    assert 0 < np.linalg.norm(T[:3, 3] - _truth(chain_build, "C")[:3, 3]) < 0.03


@pytest.mark.slow
def test_a_traverse_refuses_bad_workspace_lists(chain_runs, tmp_path):
    from pipeline.app.traverse import build_traverse
    from pipeline.errors import BadInput

    ws = [chain_runs[s].workspace for s in "ABC"]
    with pytest.raises(BadInput, match="listed twice") as e:
        build_traverse([ws[0], ws[1], ws[1]], tmp_path, loop_closures=False)
    assert e.value.field == "WS"
    with pytest.raises(BadInput, match="no later station 'A' to open a site frame"):
        build_traverse(ws, tmp_path, new_frames=["A"], loop_closures=False)
    with pytest.raises(BadInput, match="not a mastaim workspace"):
        build_traverse([ws[0], tmp_path], tmp_path / "out", loop_closures=False)
    assert not (tmp_path / "traverse.json").exists()


def test_a_displacement_refused_only_for_its_precision_is_still_an_edge():
    """The hand-off gates on precision (sigmas, inliers, their spread) do not keep a registration out of the
    graph, which weighs it by its covariance; the gates on being right (consensus, residuals, prior) do, and so
    do fewer inliers than the coarse consensus asks."""
    from pipeline.app.traverse import usable
    from pipeline.products.results import DisplacementResult, Gate, Pose

    p = Pose.of([0, 0, 0], [0, 0, 0])
    base = {"from_station": "A", "to_station": "B", "reason": None, "prior": p, "prior_sigma": (1, 1, 1),
            "traverse_m": 8.0}
    cov = (np.eye(6) * 1e-4).tolist()

    def rec(failed, inliers=25, coarse=13):
        gates = [Gate.check("coarse_inliers", coarse, 12, "min"), Gate.check("inliers", inliers, 40, "min")]
        return DisplacementResult(passed=not failed, failed_gates=failed, estimate=p, cov6=cov, inliers=inliers,
                                  gates=gates, **base)

    assert usable(rec([], inliers=110))
    assert usable(rec(["sigma_position_m"], inliers=110))
    assert usable(rec(["inliers", "range_spread_m", "sigma_heading_deg", "sigma_position_m"], inliers=25))
    assert not usable(rec(["inliers", "sigma_position_m"], inliers=11))  # under the coarse consensus
    assert not usable(rec(["prior_heading_deg"], inliers=110))
    assert not usable(rec(["rms_px", "inliers"], inliers=30))
    assert not usable(DisplacementResult(passed=False, failed_gates=["shared_ground_m2"], **base))
