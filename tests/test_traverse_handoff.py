"""Hand-off across a traverse (issue 30 items 4, 5): the relative pose's covariance from the graph's joint marginal,
the best connection and its chain, re-identification on the new station's DOM and its fallback, and a target whose
chained 3-sigma does not fit the block refused with the reason and the chain named."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pipeline.formats.geotiff import GridSpec
from pipeline.geometry.frames import make_T
from pipeline.products.terrain import TerrainProducts
from pipeline.traverse.handoff import (
    Connection,
    best_connection,
    graph_connection,
    relative_cov,
    target_cov_at,
)
from pipeline.traverse.model import (
    Edge,
    SiteFrame,
    StationRecord,
    Traverse,
    UncertainPose,
)
from pipeline.traverse.uncertain import compose
from stages.aim.reidentify import ReidSettings, reidentify


def _T(yaw_deg: float, t) -> np.ndarray:
    return make_T(Rotation.from_euler("z", yaw_deg, degrees=True).as_matrix(), np.asarray(t, float))


def _perturb(T: np.ndarray, d: np.ndarray) -> np.ndarray:
    """The project's left perturbation: R = exp(d_rot) R, t = t + d_t."""
    return make_T(Rotation.from_rotvec(d[:3]).as_matrix() @ T[:3, :3], T[:3, 3] + d[3:])


def test_relative_cov_matches_sampling_of_correlated_poses():
    rng = np.random.default_rng(1)
    Ti, Tk = _T(30, [1.0, 2.0, 0.1]), _T(75, [6.0, -3.0, 0.4])
    L = rng.normal(size=(12, 12)) * np.r_[[3e-3] * 3, [2e-2] * 3, [3e-3] * 3, [2e-2] * 3][:, None]
    J = L @ L.T + np.eye(12) * 1e-6
    J[:6, 6:] += 0.8 * np.sqrt(np.outer(np.diag(J)[:6], np.diag(J)[6:]))  # strongly correlated (a shared chain)
    J[6:, :6] = J[:6, 6:].T
    J = 0.5 * (J + J.T)
    w, V = np.linalg.eigh(J)
    J = (V * np.clip(w, 1e-9, None)) @ V.T
    D = rng.multivariate_normal(np.zeros(12), J, size=20000)
    T_ik = np.linalg.inv(Ti) @ Tk
    errs = []
    for d in D:
        R = np.linalg.inv(_perturb(Ti, d[:6])) @ _perturb(Tk, d[6:])
        errs.append(np.r_[Rotation.from_matrix(R[:3, :3] @ T_ik[:3, :3].T).as_rotvec(), R[:3, 3] - T_ik[:3, 3]])
    C_mc = np.cov(np.array(errs).T)
    C = relative_cov(J, Ti, Tk)
    assert np.allclose(C, C_mc, atol=0.05 * np.abs(C_mc).max())
    # the blocks alone (the correlation dropped) give another answer: the joint matters here
    Jd = J.copy()
    Jd[:6, 6:] = Jd[6:, :6] = 0
    assert not np.allclose(relative_cov(Jd, Ti, Tk), C_mc, atol=0.05 * np.abs(C_mc).max())


def _tr(prior_sigma_m: float, edges: list[tuple[str, str, str, np.ndarray, np.ndarray]]) -> Traverse:
    """Stations A, B, C on a line, the first with a loose prior; ``edges``: (kind, from, to, T, cov)."""
    P = {"A": _T(0, [0, 0, 0]), "B": _T(10, [5, 0.5, 0]), "C": _T(25, [10, 2.0, 0])}
    C0 = np.diag([1e-4] * 3 + [prior_sigma_m**2] * 3)
    recs = [StationRecord(id=s, workspace=Path(f"/nowhere/{s}"), station=Path(f"/nowhere/{s}"), frame="site",
                          telemetry=UncertainPose.of("site", P[s], C0), pose=UncertainPose.of("site", P[s], C0))
            for s in "ABC"]
    es = [Edge(kind=k, from_station=a, to_station=b, pose=UncertainPose.of(f"rover:{a}", T, C), detail={})
          for k, a, b, T, C in edges]
    return Traverse(frames=[SiteFrame(name="site", index=1)], stations=recs, edges=es)


def _rel(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.linalg.inv(a) @ b


def test_graph_connection_is_the_chain_not_the_sum_of_the_marginals():
    """A -> C through B with a loose prior on A (1 m): the graph's relative pose of A and C has the two drives'
    covariance composed (the prior shared by both poses cancels); the sum of the two marginals would carry the
    prior twice."""
    P = {"A": _T(0, [0, 0, 0]), "B": _T(10, [5, 0.5, 0]), "C": _T(25, [10, 2.0, 0])}
    Cd = np.diag([1e-6, 1e-6, 4e-6, 1e-4, 1e-4, 1e-4])
    edges = [("registration", "A", "B", _rel(P["A"], P["B"]), Cd), ("registration", "B", "C", _rel(P["B"], P["C"]), Cd)]
    tr = _tr(1.0, edges)
    conn = graph_connection(tr, "A", "C")
    _, C_chain = compose(_rel(P["A"], P["B"]), Cd, _rel(P["B"], P["C"]), Cd)
    assert np.allclose(conn.T_i_k, _rel(P["A"], P["C"]), atol=1e-6)
    assert np.allclose(conn.cov6, C_chain, rtol=0.02, atol=1e-9)
    assert conn.chain == ("A", "B", "C") and conn.hops == ("registration", "registration")
    assert "A -[registration]-> B -[registration]-> C" in conn.text and "joint marginal" in conn.text
    assert np.trace(conn.cov6[3:, 3:]) < 0.01  # the prior (1 m) is not in it


def test_best_connection_prefers_the_tighter_of_a_direct_registration_and_the_graph():
    P = {"A": _T(0, [0, 0, 0]), "B": _T(10, [5, 0.5, 0]), "C": _T(25, [10, 2.0, 0])}
    loose = np.diag([1e-4, 1e-4, 1e-3, 0.04, 0.04, 0.04])
    edges = [("odometry", "A", "B", _rel(P["A"], P["B"]), loose), ("odometry", "B", "C", _rel(P["B"], P["C"]), loose)]
    tight = np.diag([1e-6, 1e-6, 2e-6, 1e-4, 1e-4, 1e-4])
    p = np.array([8.0, 1.0, 0.3])
    conn, cands = best_connection(_tr(0.01, edges), "A", "C", p, np.eye(3) * 1e-4)
    assert conn.kind == "graph" and conn.hops == ("odometry", "odometry") and len(cands) == 1
    direct = edges + [("registration", "C", "A", _rel(P["C"], P["A"]), tight)]  # measured from C: inverted
    conn, cands = best_connection(_tr(0.01, direct), "A", "C", p, np.eye(3) * 1e-4)
    kinds = sorted(c.kind for c in cands)
    assert kinds == ["graph", "registration"]
    assert np.allclose(next(c for c in cands if c.kind == "registration").T_i_k, _rel(P["A"], P["C"]), atol=1e-9)
    # the graph fuses the direct edge with the chain: at least as tight; the direct one is the other candidate
    g = next(c for c in cands if c.kind == "graph")
    assert np.trace(target_cov_at(g, p, np.eye(3) * 1e-4)) <= np.trace(
        target_cov_at(next(c for c in cands if c.kind == "registration"), p, np.eye(3) * 1e-4)) + 1e-12
    assert conn is g and g.chain == ("A", "C")


# ---------------------------------------------------------------------------------------- re-identification
def _terrain(dom: np.ndarray, cell: float = 0.02, north0: float = -2.0, east0: float = -2.0) -> TerrainProducts:
    n = dom.shape[0]
    g = GridSpec(north0, east0, cell, n, dom.shape[1])
    z = np.zeros_like(dom, dtype=np.float32)
    return TerrainProducts(g, z, z + 0.01, np.zeros(dom.shape, np.uint8), dom.astype(np.float32), Path("."))


def _texture(n: int, seed: int) -> np.ndarray:
    import cv2

    rng = np.random.default_rng(seed)
    return cv2.GaussianBlur(rng.random((n, n)).astype(np.float32), (0, 0), 1.5)


def test_reidentification_finds_the_patch_where_the_new_view_puts_it():
    """The new station's DOM shows the ground 7 cm north and 4 cm west of where the earlier station's put it (its
    far-field error): the match moves the target there, with a sigma of a fraction of the cell."""
    tex = _texture(200, 3)
    shift_i, shift_j = 3.5, -2.0  # cells (0.02 m): 7 cm north, 4 cm west
    import cv2

    M = np.float32([[1, 0, shift_j], [0, 1, shift_i]])
    moved = cv2.warpAffine(tex, M, (200, 200), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    a, b = _terrain(tex), _terrain(moved)
    p = np.array([0.0, 0.0, 0.0])
    r = reidentify(a, p, b, np.eye(4), np.eye(2) * 0.05**2)
    assert r.found, r.reason
    assert np.allclose(r.ne_m, [0.07, -0.04], atol=0.006), r.ne_m
    assert 0 < np.sqrt(np.trace(r.cov2_m2) / 2) < 0.02
    assert "re-identified" in r.reason


def test_reidentification_falls_back_when_ambiguous_or_low_score():
    """Stripes repeat every 12 cm (the second peak as high as the first): ambiguous; noise unrelated to the
    earlier DOM: low score; a flat DOM: no texture.  Each says why, and finds nothing."""
    e = np.arange(200) * 0.02
    stripes = np.tile(0.5 + 0.4 * np.sin(2 * np.pi * e / 0.12), (200, 1)).astype(np.float32)
    p = np.zeros(3)
    r = reidentify(_terrain(stripes), p, _terrain(stripes), np.eye(4), np.eye(2) * 0.1**2)
    assert not r.found and r.reason.startswith("ambiguous"), r.reason
    r = reidentify(_terrain(_texture(200, 3)), p, _terrain(_texture(200, 4)), np.eye(4), np.eye(2) * 0.1**2)
    assert not r.found and r.reason.startswith("low score"), r.reason
    r = reidentify(_terrain(np.full((200, 200), 0.4)), p, _terrain(_texture(200, 4)), np.eye(4), np.eye(2) * 0.1**2)
    assert not r.found and "no texture" in r.reason
    # the match beyond the prediction's 3-sigma is not taken: the same texture moved 30 cm, predicted within 5 cm
    import cv2

    tex = _texture(200, 3)
    far = cv2.warpAffine(tex, np.float32([[1, 0, 0], [0, 1, 15]]), (200, 200), borderMode=cv2.BORDER_REFLECT)
    r = reidentify(_terrain(tex), p, _terrain(far), np.eye(4), np.eye(2) * 0.05**2, ReidSettings())
    assert not r.found


def test_reidentification_through_a_rotated_frame():
    """The new DEM frame turned 30 deg and moved: the patch is found where the relation puts it, plus the shift."""
    tex = _texture(260, 8)
    cell = 0.02
    a = _terrain(tex, north0=-2.6, east0=-2.6)
    T = _T(30, [0.5, -0.3, 0.0])  # maps a's frame into b's
    true_off = np.array([0.05, 0.03])  # where b really sees the ground: a's point + this, in a's axes
    # b's DOM: at b-point q, the texture of a at inv(T) q - true_off
    n = 260
    gi, gj = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    qn, qe = -2.6 + gi * cell, -2.6 + gj * cell
    Ti = np.linalg.inv(T)
    pa = Ti[:2, :2] @ np.vstack([qn.ravel(), qe.ravel()]) + Ti[:2, 3:4]
    src_n, src_e = pa[0] - true_off[0], pa[1] - true_off[1]
    vals = a.dom_at(src_n, src_e).reshape(n, n)
    b = _terrain(np.nan_to_num(vals, nan=0.5), north0=-2.6, east0=-2.6)
    r = reidentify(a, np.zeros(3), b, T, np.eye(2) * 0.05**2)
    assert r.found, r.reason
    expect = T[:2, :2] @ true_off + T[:2, 3]
    assert np.allclose(r.ne_m, expect, atol=0.008), (r.ne_m, expect)


# ---------------------------------------------------------------------------------------- on the mini stations
@pytest.fixture(scope="module")
def mini_traverse(mini_runs, tmp_path_factory):
    """The mini stations A, B as a traverse (B's day's displacement the registration edge), and the same traverse
    without that registration (odometry alone: B's telemetry sigma, decimetres and degrees)."""
    from pipeline.app.traverse import build_traverse

    out = tmp_path_factory.mktemp("mini_traverse")
    tr = build_traverse([mini_runs["root"] / "A", mini_runs["root"] / "B"], out, loop_closures=False,
                        register_drives=False, products=False)
    odo = tr.model_copy(update={"edges": [e for e in tr.edges if e.kind == "odometry"]})
    return tr, odo, out


def _truth_miss(cmd, build: Path, sid: str, tid: str) -> tuple[float, bool]:
    import yaml

    from pipeline.geometry.frames import invert_T, transform_points
    from pipeline.tools.simulator.truth import StationTruth

    truth = StationTruth.of(build / sid)
    p = np.array({t["id"]: t for t in yaml.safe_load((build / "A" / "truth" / "targets.yaml").read_text())["targets"]}
                 [tid]["site_ned_m"])
    m, cam = truth.rover, truth.rover.mscam
    pc = transform_points(invert_T(truth.T_site_rover @ m.T_rover(cam.frame, cmd.mast.yaw_deg, cmd.mast.pitch_deg)), p)
    uv = cam.project(pc[None])[0]
    b = cmd.mscam.block
    return float(np.hypot(*(uv - np.array(cmd.mscam.aim_px)))), bool(cam.grid.block(b.rows, b.cols,
                                                                                     b.top_left_window).contains(*uv))


def test_a_target_whose_chained_3_sigma_does_not_fit_the_block_is_refused_naming_the_chain(mini_runs, mini_traverse):
    """soil_far, catalogued at A, handed to B: through the registration it is commanded inside its 2x3 block on the
    truth; through odometry alone (B's telemetry sigma) its 3-sigma does not fit: refused by block_3sigma, the
    reason naming the chain A -[odometry]-> B and the re-identification's outcome."""
    from pipeline.app.traverse_handoff import handoff_target
    from pipeline.products.artifacts import load_picks
    from pipeline.products.results import Command, Refusal

    tr, odo, _ = mini_traverse
    pt = load_picks(mini_runs["root"] / "A").get("soil_far")
    d = handoff_target(tr, pt, "A", "B", reid=None, register_radius_m=0)
    assert isinstance(d.decision, Command), d.decision
    assert d.connection.hops == ("registration",) and "A -[registration]-> B" in d.decision.advice
    miss, inside = _truth_miss(d.decision, mini_runs["build"], "B", "soil_far")
    assert inside, miss
    r = handoff_target(odo, pt, "A", "B", reid=None, register_radius_m=0).decision
    assert isinstance(r, Refusal) and r.check == "block_3sigma", r
    assert "does not fit the requested 2x3 block" in r.reason
    assert "handed over from station A through A -[odometry]-> B (graph: GTSAM joint marginal of A and B" in r.reason
    assert "re-identification: not tried" in r.reason


def _scientist_pick(build: Path, ws: Path, sid: str, tid: str, p_true: np.ndarray):
    """``tid`` picked on station ``sid``'s products as a scientist picks it: where its DOM shows the target (the
    true ground's look around it, the simulator's albedo, found on the DOM as the eye finds it), that DOM position,
    the DEM height there (the pick stage's ``site_ned_m`` pick)."""
    from pipeline.formats.geotiff import read_geotiff
    from pipeline.geometry.frames import invert_T
    from pipeline.inputs.station import Station
    from pipeline.inputs.targets import Target
    from pipeline.rover.model import RoverModel
    from pipeline.run.workspace import Workspace
    from pipeline.tools.simulator.truth import StationTruth
    from stages.pick.picking import pick

    alb, g, _ = read_geotiff(build / sid / "truth" / "albedo.tif")
    dem, _, _ = read_geotiff(build / sid / "truth" / "dem.tif")
    z = np.zeros(alb.shape, np.float32)
    truth = TerrainProducts(g, dem.astype(np.float32), z, z.astype(np.uint8), alb.astype(np.float32), Path("."))
    st = Station.open(build / sid)
    terrain = TerrainProducts.load(ws)
    seen = reidentify(truth, p_true, terrain, st.T_site_rover() @ invert_T(StationTruth.of(build / sid).T_site_rover),
                      np.eye(2) * 0.15**2, ReidSettings(min_score=0.4))
    assert seen.found, seen.reason
    n, e = (float(x) for x in seen.ne_m)
    t = Target(id=tid, site_ned_m=(n, e, -float(terrain.height_at(n, e)[0])), range_m=(1.5, 4.5))
    return pick(t, st, Workspace(ws), RoverModel.load(st.rover_ref()), terrain)


def test_the_handed_over_target_is_re_identified_on_the_nearer_station(mini_runs, mini_traverse):
    """soil_far picked on A's DOM as a scientist picks it (6.8 m away: A's far-field stereo error in it),
    handed to B (about 3 m): re-identified on B's DOM, its position from B's view, nearer the truth in B's rover
    frame than the catalogue position moved through the registration, with a smaller sigma."""
    import yaml

    from pipeline.app.traverse_handoff import handoff_target
    from pipeline.geometry.frames import invert_T, transform_points
    from pipeline.products.results import Command
    from pipeline.tools.simulator.truth import StationTruth

    tr, _, _ = mini_traverse
    build = mini_runs["build"]
    p = np.array({t["id"]: t for t in yaml.safe_load((build / "A" / "truth" / "targets.yaml").read_text())["targets"]}
                 ["soil_far"]["site_ned_m"])
    pt = _scientist_pick(build, mini_runs["root"] / "A", "A", "soil_far", p)
    with_reid = handoff_target(tr, pt, "A", "B", register_radius_m=0)
    plain = handoff_target(tr, pt, "A", "B", reid=None, register_radius_m=0)
    assert isinstance(with_reid.decision, Command) and isinstance(plain.decision, Command)
    assert with_reid.position["position_from"].startswith("this station's DOM (re-identified)"), with_reid.position
    assert "re-identified on this station's DOM" in with_reid.decision.advice
    assert "re-identification: not tried" in plain.decision.advice
    truth = StationTruth.of(build / "B")
    p_true = transform_points(invert_T(truth.T_site_rover), p)
    e_reid = np.linalg.norm(np.array(with_reid.decision.target.rover_m) - p_true)
    e_cat = np.linalg.norm(np.array(plain.decision.target.rover_m) - p_true)
    assert e_reid < e_cat, (e_reid, e_cat)
    assert with_reid.decision.target.sigma_m < plain.decision.target.sigma_m
    for d in (with_reid, plain):
        assert _truth_miss(d.decision, build, "B", "soil_far")[1]


def test_the_verb_hands_the_earlier_out_of_range_targets_to_a_station(mini_runs, mini_traverse):
    """mastaim traverse-handoff DIR --to-station B: A's out-of-range soil_far (the only one) commanded at B from A
    through the registration; the JSON carries its schema id and the hand-offs are written; an unknown target is
    bad input naming --target."""
    import json

    from typer.testing import CliRunner

    from pipeline.app.cli import app

    _, _, folder = mini_traverse
    r = CliRunner().invoke(app, ["traverse-handoff", str(folder), "--to-station", "B", "--json"])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert doc["schema"] == "mastaim.traverse_handoffs/1" and doc["to_station"] == "B"
    assert [c["target_id"] for c in doc["commands"]] == ["soil_far"] and doc["refused"] == []
    assert doc["detail"]["soil_far"]["from_station"] == "A" and doc["detail"]["soil_far"]["stations"] == ["A", "B"]
    assert (folder / "handoffs" / "B.json").is_file()
    r = CliRunner().invoke(app, ["traverse-handoff", str(folder), "--to-station", "B", "--target", "rock_near"])
    assert r.exit_code == 2 and "--target" in r.output and "rock_near" in r.output, r.output


def test_the_connections_heading_sigma_is_about_rover_up_not_roll():
    """Hand case: i at heading 30 deg, k 5 m ahead at 35 deg, k's relative pose with telemetry sigmas 2 deg
    heading, 0.1 deg tilt: in i's rover axes (X up, R_FRD_ROVER) the rotation sigmas are [2.0, 0.1, 0.106] deg;
    the heading sigma is the 2 deg about rover up (index 0), not the roll (index 2) -- in the chain's text, the
    hand-off's detail and so the page's."""
    from pipeline.app.traverse_handoff import HandoffDecision
    from pipeline.geometry.frames import T_site_rover_from_pose
    from pipeline.products.results import Refusal
    from pipeline.traverse.uncertain import pose_cov, relative

    Z, C = relative(T_site_rover_from_pose([0, 0, 0], 30, 1, 0), T_site_rover_from_pose([5, 1, 0], 35, 1, 0),
                    pose_cov(0.1, 2.0, 0.1))
    c = Connection("A", "B", "registration", Z, C, ("A", "B"), ("registration",))
    assert c.sigma_heading_deg == pytest.approx(2.0, abs=0.01)
    assert "2.000 deg about rover up" in c.text, c.text
    d = HandoffDecision("t", "A", "B", Refusal(target_id="t", check="x", reason="y"), c)
    assert d.summary()["sigma_heading_deg"] == pytest.approx(2.0, abs=0.01)


def test_an_unknown_station_is_bad_input_naming_it_and_the_stations(mini_runs, mini_traverse):
    """mastaim traverse-handoff DIR --to-station NOPE: exit 2, one line naming --to-station, the value and the
    traverse's stations (was exit 1, an internal KeyError); handoff_target names the station it does not know."""
    from typer.testing import CliRunner

    from pipeline.app.cli import app
    from pipeline.app.traverse_handoff import handoff_target
    from pipeline.errors import BadInput
    from pipeline.products.artifacts import load_picks

    tr, _, folder = mini_traverse
    r = CliRunner().invoke(app, ["traverse-handoff", str(folder), "--to-station", "NOPE"])
    assert r.exit_code == 2, r.output
    line = r.output.strip()
    assert "\n" not in line and "--to-station" in line and "'NOPE'" in line and "stations: A, B" in line, line
    pt = load_picks(mini_runs["root"] / "A").get("soil_far")
    for a, b, name in (("A", "NOPE", "--to-station"), ("NOPE", "B", "from_station")):
        with pytest.raises(BadInput, match=f"{name}: no station 'NOPE' in the traverse \\(stations: A, B\\)"):
            handoff_target(tr, pt, a, b)


def test_a_day_with_a_traverse_needs_the_previous_station(mini_runs, mini_traverse, tmp_path):
    """mastaim run ST --traverse DIR without --previous: exit 2 naming --traverse ("needs --previous"); a
    request that carries a traverse and no previous station (a request.json written by hand) is refused the same
    when the day is opened (was: the traverse silently ignored, a same-station day)."""
    from typer.testing import CliRunner

    from pipeline.app.cli import app
    from pipeline.app.day import make_request, open_day
    from pipeline.errors import BadInput
    from tests.conftest import MINI_SETTINGS

    _, _, folder = mini_traverse
    st = mini_runs["build"] / "B"
    r = CliRunner().invoke(app, ["run", str(st), "--settings", str(MINI_SETTINGS), "--traverse", str(folder),
                                 "--out", str(tmp_path / "ws")])
    assert r.exit_code == 2 and "--traverse" in r.output and "needs --previous" in r.output, r.output
    req = make_request(st, settings_file=MINI_SETTINGS).model_copy(update={"traverse": Path(folder).resolve()})
    with pytest.raises(BadInput, match="--traverse: needs --previous"):
        open_day(req, tmp_path / "ws2")


def test_an_id_out_of_range_at_two_earlier_stations_is_handed_over_once_from_the_latest(mini_runs, mini_traverse,
                                                                                         tmp_path):
    """soil_far out of range at A and at A2 (a second look from A's spot, A's workspace copied, after A by an
    exact odometry edge): handed to B once (one decision per target id, as the day does), from the latest
    observation, A2's (was two decisions with the same target id: the page took the first, the day the latest)."""
    import shutil

    from pipeline.app.traverse_handoff import handoffs_to

    tr, _, _ = mini_traverse
    a = tr.station("A")
    ws2 = tmp_path / "A2"
    shutil.copytree(a.workspace, ws2, ignore=shutil.ignore_patterns(".lock", ".session", ".results.pkl"))
    a2 = a.model_copy(update={"id": "A2", "workspace": ws2.resolve()})
    odo = next(e for e in tr.edges if e.kind == "odometry")
    edge = odo.model_copy(update={"from_station": "A", "to_station": "A2",
                                  "pose": UncertainPose.of("rover:A", np.eye(4), np.diag([1e-8] * 3 + [1e-6] * 3))})
    two = tr.model_copy(update={"stations": [tr.stations[0], a2, *tr.stations[1:]], "edges": [*tr.edges, edge]})
    two.save(tmp_path / "tr")
    res = handoffs_to(tmp_path / "tr", "B", save=False, reid=None)
    ids = [d.target_id for d in [*res.commands, *res.refused]]
    assert ids == ["soil_far"], ids
    assert res.detail["soil_far"]["from_station"] == "A2"
