"""Calibration refinement from returned MSCam frames (SPEC §13, issue 15).

Fast: the fit on synthetic observations with known perturbations (recovered within 3 sigma; what the
frames cannot see reported and held), the registration gate (featureless and ambiguous views refused
with their reason), the calibration block of a rover config, the frames folder, the calibrate CLI on
the mini station A (a valid config that loads, never overwritten, never over an input).
Slow (mini stations with more targets picked on their DEM): held-back commands land nearer after
calibration, the replay re-runs only aim/sheet/report, 3-sigma from the fitted covariance and 1x1 blocks.
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from pipeline.app.cli import app
from pipeline.errors import BadInput
from pipeline.products.returned_frames import load_frames, read_frame
from pipeline.rover.fitting import PixelObservation, fit, param_values, survey_params, with_values
from pipeline.rover.model import RoverModel
from pipeline.tools.calibrate.register import register
from tests.conftest import MINI_SETTINGS
from tests.targets_gen import dem_targets

runner = CliRunner()


def cli(*args):
    return runner.invoke(app, [str(a) for a in args])


def copy_ws(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns(".lock"))
    return dst


# ------------------------------------------------------------------------------------------ the fit
PAIRS = [(y, -28.0) for y in (80.0, 40.0, 0.0, -40.0, -80.0)]


def _anchored_obs(truth: RoverModel, n: int, seed: int, noise_px: float = 0.5) -> list[PixelObservation]:
    """What the frames give: a terrain point measured in the left navcam of the nearest pair, seen by the MSCam."""
    rng = np.random.default_rng(seed)
    cam = truth.mscam
    out = []
    for k in range(n):
        yc, pc = rng.uniform(-85, 85), rng.uniform(-45, -12)
        T = truth.T_rover(cam.frame, yc, pc)
        uv = rng.uniform(700, 1350, 2)
        X = T[:3, :3] @ (cam.unproject(uv[None])[0] * rng.uniform(2.5, 8.0)) + T[:3, 3]
        qk = min(PAIRS, key=lambda q: abs(q[0] - yc))
        Tn = truth.T("navcam_left_optical", "rover", *qk)
        out.append(PixelObservation("mscam", yc, pc, tuple(Tn[:3, :3] @ X + Tn[:3, 3]), tuple(uv + rng.normal(0, noise_px, 2)),
                                    noise_px, f"o{k}", "navcam_left_optical", *qk))
    return out


@pytest.mark.parametrize("seed", [1, 7])
def test_known_perturbations_are_recovered_within_3_sigma_and_the_unobservable_held(model, seed):
    ps = survey_params(model)  # every survey group, lever arms held
    rng = np.random.default_rng(seed)
    truth = RoverModel(with_values(model.config, ps, param_values(model.config, ps) + rng.normal(0, 0.15, len(ps))))
    r = fit(model, ps, _anchored_obs(truth, 40, seed), _anchored_obs(truth, 15, seed + 50), variance_floor=1.0)
    held = {p.name for p in r.held}
    # the navcams ride the same mast: what comes before the pitch joint cancels exactly between them and the MSCam
    cancel = {"frames.mast_base.rpy_deg[0]", "frames.mast_base.rpy_deg[1]", "frames.mast_base.rpy_deg[2]",
              "frames.mast_yaw.rpy_deg[1]", "frames.mast_yaw.rpy_deg[2]", "frames.mast_yaw.joint.zero_offset_deg"}
    assert cancel <= held
    assert np.allclose(param_values(r.config, r.held), param_values(model.config, r.held))  # held at the prior
    assert sum(s < 1e-2 for s in r.singular_values) >= len(cancel)  # exactly 0 but for finite differences
    tv = dict(zip([p.name for p in ps], param_values(truth.config, ps)))
    fitted = {p.name for p in r.params}
    assert {"frames.mscam_optical.rpy_deg[0]", "frames.mscam_optical.rpy_deg[1]",
            "frames.mast_pitch.joint.zero_offset_deg"} <= fitted
    for p, v, s, x0 in zip(r.params, r.values, r.sigma, r.prior):
        assert 0 < s < p.prior_sigma, p.name
        assert abs(v - tv[p.name]) < 3 * s, (p.name, v, tv[p.name], s)
    assert r.before.pixel_rms_px > 3 and 0.2 < r.after.pixel_rms_px < 1.0
    assert 0.2 < r.validation_after.pixel_rms_px < 1.0 < r.validation_before.pixel_rms_px


def test_rover_frame_points_see_the_mount_the_anchored_ones_do_not(model):
    """The same commands with the points given in the rover frame: then the mount is observable."""
    ps = survey_params(model, groups=("mount",))
    truth = RoverModel(with_values(model.config, ps, param_values(model.config, ps) + [0.1, -0.1, 0.05]))
    anchored = _anchored_obs(truth, 20, 3, 0.3)
    in_rover = []
    for o in anchored:
        T = truth.T_rover(o.point_frame, o.point_yaw_deg, o.point_pitch_deg)
        in_rover.append(PixelObservation(o.camera, o.yaw_deg, o.pitch_deg, tuple(T[:3, :3] @ o.point_m + T[:3, 3]),
                                         o.uv_px, o.sigma_px, o.id))
    assert len(fit(model, ps, anchored).held) == 3
    r = fit(model, ps, in_rover)
    assert not r.held and np.allclose(r.values - r.prior, [0.1, -0.1, 0.05], atol=0.01)


# ------------------------------------------------------------------------------------------ registration
def _scene(rng, shape):
    base = cv2.GaussianBlur(rng.normal(0, 1, (shape[0] + 200, shape[1] + 200)).astype(np.float32), (0, 0), 10)
    return 500 + 2000 * base + 20 * rng.normal(0, 1, base.shape).astype(np.float32)


def _view(scene, s, cell_px, shape):
    v = cv2.GaussianBlur(scene, (0, 0), 0.4 * cell_px)[100:100 + shape[0], 100:100 + shape[1]]
    return 0.3 + 5e-4 * v.reshape(shape[0] // s, s, shape[1] // s, s).mean(axis=(1, 3))


@pytest.mark.parametrize("shift", [(3.3, -5.7), (-11.2, 7.9)])
def test_registration_measures_a_known_shift(shift):
    rng = np.random.default_rng(3)
    H, W, s = 256, 384, 4
    scene = _scene(rng, (H, W))
    M = np.float32([[1, 0, shift[0]], [0, 1, shift[1]]])
    frame = cv2.warpAffine(scene, M, (scene.shape[1], scene.shape[0]))[100:100 + H, 100:100 + W] + rng.normal(0, 5, (H, W))
    r = register(frame, np.ones((H, W), bool), _view(scene, s, 16.0, (H, W)), s, 16.0)
    assert r.ok and r.check is None
    err = np.hypot(*(np.array(r.shift_px) - shift))
    assert 0 < err < 0.5 and 0 < min(r.sigma_px) and max(r.sigma_px) < 3


def test_featureless_and_ambiguous_views_are_refused_with_their_reason():
    rng = np.random.default_rng(5)
    H, W, s = 256, 384, 4
    frame = 500 + rng.normal(0, 5, (H, W))
    flat = np.full((H // s, W // s), 0.3) + rng.normal(0, 1e-5, (H // s, W // s))
    r = register(frame, np.ones((H, W), bool), flat, s, 16.0)
    assert not r.ok and r.check == "texture" and "featureless" in r.reason
    y, x = np.mgrid[0:H, 0:W].astype(np.float32)
    dots = np.sin(2 * np.pi * x / 32.0) * np.sin(2 * np.pi * y / 32.0)
    r = register(500 + 300 * dots + rng.normal(0, 5, (H, W)), np.ones((H, W), bool),
                 (0.3 + 0.1 * dots).reshape(H // s, s, W // s, s).mean(axis=(1, 3)), s, 16.0)
    assert not r.ok and r.check == "ambiguous" and "second match" in r.reason
    # a frame that does not look like the view: no match
    scene = _scene(rng, (H, W))
    r = register(500 + 300 * rng.normal(0, 1, (H, W)), np.ones((H, W), bool), _view(scene, s, 16.0, (H, W)), s, 16.0)
    assert not r.ok and r.check in ("weak_peak", "peak_at_edge")
    # too little terrain under the block
    view = _view(scene, s, 16.0, (H, W))
    view[:, : view.shape[1] // 2] = np.nan
    r = register(frame, np.ones((H, W), bool), view, s, 16.0)
    assert not r.ok and r.check == "coverage"


# ------------------------------------------------------------------------------------------ the config
def _calibrated_dict(model, values=(0.01, -0.02)) -> dict:
    d = yaml.safe_load(Path(model.path).read_text())
    d["name"] = "cal-test"
    rpy = d["frames"]["mscam_optical"]["rpy_deg"]
    x0 = list(rpy)
    rpy[0] += values[0]
    rpy[1] += values[1]
    d["calibration"] = {
        "method": "test", "date_utc": "2026-01-01T00:00:00Z", "based_on": "zhurong-nominal", "workspaces": [],
        "n_observations": 4,
        "parameters": [{"frame": "mscam_optical", "key": "rpy_deg", "index": i, "value": rpy[i], "sigma": 0.01,
                        "prior": x0[i], "prior_sigma": 0.5} for i in (0, 1)],
        "held": [{"frame": "mscam_optical", "key": "rpy_deg", "index": 2, "prior_sigma": 0.5, "reason": "unobservable"}],
        "covariance": [[9e-4, 0.0], [0.0, 9e-4]], "control_sigma_deg": 0.02}
    return d


@pytest.mark.parametrize("edit,field", [
    (lambda d: d["calibration"]["parameters"][0].update(value=0.5), "calibration.parameters[0].value"),
    (lambda d: d["calibration"].update(covariance=[[1e-4]]), "covariance"),
    (lambda d: d["calibration"].update(covariance=[[9e-4, 1.0], [1.0, 9e-4]]), "covariance"),
    (lambda d: d["calibration"]["parameters"][1].update(frame="nope"), "calibration.parameters[1].frame"),
    (lambda d: d["calibration"]["held"][0].update(key="zero_offset_deg"), "calibration.held[0].key"),
])
def test_a_bad_calibration_block_is_refused_at_load(model, tmp_path, edit, field):
    d = _calibrated_dict(model)
    f = tmp_path / "cal.yaml"
    f.write_text(yaml.safe_dump(d, sort_keys=False))
    m = RoverModel.load(f)
    assert m.config.calibration.covariance_array.shape == (2, 2)
    edit(d)
    f.write_text(yaml.safe_dump(d, sort_keys=False))
    with pytest.raises(BadInput) as e:
        RoverModel.load(f)
    assert field in str(e.value) and str(f) in str(e.value)


def test_three_sigma_comes_from_the_fitted_covariance_and_a_1x1_block_is_checked(model, tmp_path):
    from pipeline.errors import TargetRefused
    from pipeline.inputs.settings import Settings
    from pipeline.inputs.targets import Target
    from stages.aim.plan import plan_command

    f = tmp_path / "cal.yaml"
    f.write_text(yaml.safe_dump(_calibrated_dict(model), sort_keys=False))
    cal = RoverModel.load(f)
    s = Settings()
    t = Target(id="t", rover_m=(-0.3, 0.6, 4.5), range_m=(1.5, 9.0), sigma_m=0.005)
    flat = plan_command(model, t, None, s).aiming_error
    fitted = plan_command(cal, t, None, s).aiming_error
    assert flat.error_model == "flat_joint_sigma" and fitted.error_model == "calibrated_covariance"
    assert fitted.joint_sigma_deg == 0.02  # the config's control error
    # 0.03 deg of fitted sigma per angle at f = 4818 px is 2.5 px: the survey term, two-sided
    assert 2.0 < min(fitted.survey_sigma_px) < max(fitted.survey_sigma_px) < 3.0
    assert 0 < fitted.three_sigma_deg < 0.5 * flat.three_sigma_deg
    # the 3-sigma is the survey term on top of the control error and the target: the same geometry without
    # the calibration block, planned with the control error as its flat joint error, gives the rest
    d = _calibrated_dict(model)
    d.pop("calibration")
    (tmp_path / "nocal.yaml").write_text(yaml.safe_dump(d, sort_keys=False))
    s2 = Settings()
    s2.errors.joint_sigma_deg = 0.02
    rest = plan_command(RoverModel.load(tmp_path / "nocal.yaml"), t, None, s2).aiming_error
    assert np.allclose(np.square(fitted.three_sigma_px), np.square(rest.three_sigma_px) + 9 * np.square(fitted.survey_sigma_px))
    one = cal.mscam.grid.block(1, 1)
    c = plan_command(cal, t, None, s, block_override=one)
    assert c.mscam.roi_windows == one.windows and c.checks.block_3sigma == "passed"
    big = Target(id="big", rover_m=(-0.3, 0.6, 4.5), range_m=(1.5, 9.0), sigma_m=0.15)
    with pytest.raises(TargetRefused) as e:
        plan_command(cal, big, None, s, block_override=one)
    assert e.value.check == "block_3sigma" and "does not fit the requested 1x1 block" in e.value.reason
    # the rover's default block is not refused, only flagged
    c = plan_command(cal, big, None, s)
    assert c.aiming_error.flagged and c.checks.block_3sigma == "flagged"


# ------------------------------------------------------------------------------------------ mini station A
@pytest.fixture(scope="module")
def mini_frames(mini_runs, tmp_path_factory):
    """A copy of the mini station A's workspace and its returned frames (rendered at the true rover)."""
    from pipeline.products.sheet import load_sheet
    from pipeline.tools.simulator.closed_loop import simulate_sheet

    root = tmp_path_factory.mktemp("cal_mini")
    ws = copy_ws(mini_runs["root"] / "A", root / "A")
    simulate_sheet(load_sheet(ws / "sheet.json"), mini_runs["build"] / "A", None, render=False, frames_dir=root / "frames")
    return {"ws": ws, "frames": root / "frames", "build": mini_runs["build"], "root": root}


def test_simulate_writes_returned_frames_of_the_downlinked_windows(mini_frames):
    idx = load_frames(mini_frames["frames"])
    sheet = json.loads((mini_frames["ws"] / "sheet.json").read_text())
    assert [f.target_id for f in idx.frames] == [c["target_id"] for c in sheet["commands"]]
    for f, c in zip(idx.frames, sheet["commands"]):
        assert (f.yaw_deg, f.pitch_deg) == (c["mast"]["yaw_deg"], c["mast"]["pitch_deg"])
        assert f.windows == c["mscam"]["roi_windows"]
        img = read_frame(mini_frames["frames"], f, (2048, 2048), 10)
        u0, u1, v0, v1 = (int(x + 0.5) for x in c["mscam"]["block"]["edges_px"])
        inside = img[v0:v1, u0:u1]
        assert inside.min() > 0 and 50 < inside.mean() < 1000  # exposed terrain in the block
        img[v0:v1, u0:u1] = 0
        assert not img.any()  # nothing outside the downlinked windows


def test_a_flat_frame_is_refused_as_an_observation_with_its_reason(mini_frames, tmp_path):
    from pipeline.tools.calibrate.observations import PlannedWorkspace, frame_observations

    f = shutil.copytree(mini_frames["frames"], tmp_path / "frames")
    idx = load_frames(f)
    good = frame_observations(PlannedWorkspace.open(mini_frames["ws"]), f)
    assert any(o.ok for o in good)
    tid = next(o.target_id for o in good if o.ok)
    e = idx.get(tid)
    img = cv2.imread(str(f / e.file), cv2.IMREAD_UNCHANGED)
    img[img > 0] = 400  # the windows came down featureless (a flat, e.g. dust-covered, frame)
    cv2.imwrite(str(f / e.file), img)
    o = next(o for o in frame_observations(PlannedWorkspace.open(mini_frames["ws"]), f) if o.target_id == tid)
    assert not o.ok and o.observation is None and o.check == "texture" and "frame is featureless" in o.reason
    # and one whose windows show other terrain (a frame of another command) matches nowhere
    other = next(x for x in idx.frames if x.target_id != tid)
    wrong = cv2.imread(str(mini_frames["frames"] / other.file), cv2.IMREAD_UNCHANGED)
    cv2.imwrite(str(f / e.file), wrong)
    o = next(o for o in frame_observations(PlannedWorkspace.open(mini_frames["ws"]), f) if o.target_id == tid)
    assert not o.ok and o.check in ("coverage", "weak_peak", "peak_at_edge", "ambiguous", "ecc", "inconsistent")


def test_frames_that_do_not_belong_to_the_sheet_are_bad_input(mini_frames, tmp_path):
    from pipeline.tools.calibrate.observations import PlannedWorkspace, frame_observations

    pw = PlannedWorkspace.open(mini_frames["ws"])
    f = shutil.copytree(mini_frames["frames"], tmp_path / "frames")
    raw = yaml.safe_load((f / "frames.yaml").read_text())
    raw["frames"][0]["yaw_deg"] += 0.5
    (f / "frames.yaml").write_text(yaml.safe_dump(raw, sort_keys=False))
    with pytest.raises(BadInput, match=r"frames\[.*\]: frame taken at yaw"):
        frame_observations(pw, f)
    raw["frames"][0]["yaw_deg"] -= 0.5
    raw["frames"][0]["file"] = "../x.png"
    (f / "frames.yaml").write_text(yaml.safe_dump(raw, sort_keys=False))
    with pytest.raises(BadInput, match="frames.yaml"):
        frame_observations(pw, f)
    (f / "frames.yaml").unlink()
    with pytest.raises(BadInput, match="not a returned-frames folder"):
        frame_observations(pw, f)


def test_calibrate_cli_writes_a_valid_config_that_loads_and_never_overwrites(mini_frames, tmp_path):
    ws, frames = mini_frames["ws"], mini_frames["frames"]
    out = tmp_path / "mini-cal.yaml"
    r = cli("calibrate", ws, "--frames", frames, "--out", out)
    assert r.exit_code == 0, r.output
    m = RoverModel.load(out)
    cal = m.config.calibration
    base = RoverModel.load(json.loads((ws / "sheet.json").read_text())["rover"]["file"])
    assert m.name == "mini-cal" and cal.workspaces == [str(ws.resolve())]
    assert [p.name for p in cal.parameters] == ["frames.mscam_optical.rpy_deg[0]", "frames.mscam_optical.rpy_deg[1]"]
    assert [h.key for h in cal.held] == ["rpy_deg"] and "unobservable" in cal.held[0].reason  # the roll: centre points
    for p in cal.parameters:
        assert p.value == m.config.frames[p.frame].rpy_deg[p.index] and 0 < p.sigma < p.prior_sigma
        assert p.prior == base.config.frames[p.frame].rpy_deg[p.index] != p.value
    assert cal.covariance_array.shape == (2, 2) and cal.n_observations >= 1
    assert {o["id"] for o in cal.observations} == {f"A/{c['target_id']}" for c in
                                                   json.loads((ws / "sheet.json").read_text())["commands"]}
    assert all(o["residual_after_px"] < o["residual_before_px"] for o in cal.observations if o["used"] == "fit")
    assert "survey parameters" in r.output and re.search(r"\(\d+ used, \d+ refused\)", r.output)
    # never overwritten, never an input
    before = out.read_bytes()
    r = cli("calibrate", ws, "--frames", frames, "--out", out)
    assert r.exit_code == 2 and "exists" in r.stderr and out.read_bytes() == before
    base_bytes = Path(base.path).read_bytes()
    r = cli("calibrate", ws, "--frames", frames, "--out", base.path)
    assert r.exit_code == 2 and "--out" in r.stderr and Path(base.path).read_bytes() == base_bytes
    r = cli("calibrate", ws, "--frames", frames, "--out", tmp_path / "x.yaml", "--fit", "mount,wheels")
    assert r.exit_code == 2 and "--fit" in r.stderr and not (tmp_path / "x.yaml").exists()
    r = cli("calibrate", ws, "--frames", frames, frames, "--out", tmp_path / "y.yaml")
    assert r.exit_code == 2 and "--frames" in r.stderr


# ------------------------------------------------------------------------------------------ mini with more targets
@pytest.fixture(scope="module")
def mini_more(mini_runs, tmp_path_factory):
    """The mini stations A then B, each with 8 more targets picked on its DEM, and their returned frames."""
    from pipeline.app.day import make_request, run_day
    from pipeline.tools.calibrate.observations import PlannedWorkspace
    from pipeline.tools.simulator.closed_loop import simulate_sheet

    root = tmp_path_factory.mktemp("cal_more")
    prev, out = None, {}
    for k, sid in enumerate(("A", "B")):
        ws = copy_ws(mini_runs["root"] / sid, root / sid)
        pw = PlannedWorkspace.open(ws)
        own = yaml.safe_load((mini_runs["build"] / sid / "targets.yaml").read_text())["targets"]
        more = dem_targets(pw.terrain, pw.T_site_rover_dem, pw.model, 8, seed=11 + k, prefix=f"dem{sid}")
        tf = root / f"targets_{sid}.yaml"
        tf.write_text(yaml.safe_dump({"targets": own + more}, sort_keys=False))
        res = run_day(make_request(mini_runs["build"] / sid, settings_file=MINI_SETTINGS, previous=prev, targets=tf), ws)
        assert [s["stage"] for s in res.run_log["stages"] if s["status"] == "ran"][:1] == ["pick"]  # terrain reused
        simulate_sheet(res.sheet, mini_runs["build"] / sid, None, render=False, frames_dir=root / "frames" / sid)
        prev = ws
        out[sid] = ws
    return {"ws": out, "frames": {s: root / "frames" / s for s in out}, "build": mini_runs["build"], "root": root}


@pytest.fixture(scope="module")
def mini_calibrated(mini_more):
    """The calibration on every returned frame of A and B (its registrations), shared by the slow tests."""
    from pipeline.tools.calibrate.calibrate import calibrate

    return calibrate([mini_more["ws"]["A"], mini_more["ws"]["B"]], [mini_more["frames"]["A"], mini_more["frames"]["B"]])


def _true_px(truth, cmd, new):
    from pipeline.geometry.frames import invert_T, transform_points

    if cmd["target_id"] in truth.targets:
        p = np.array(truth.targets[cmd["target_id"]]["site_ned_m"], float)
    else:  # picked on the DEM: the true ground where its rover-frame point is
        p = transform_points(truth.T_site_rover, np.array(cmd["target"]["rover_m"]))
        p[2] = -float(truth.terrain.height_at(p[:1], p[1:2])[0])
    cam = truth.rover.mscam
    T = truth.T_site_rover @ truth.rover.T_rover(cam.frame, new["mast"]["yaw_deg"], new["mast"]["pitch_deg"])
    return cam.project(transform_points(invert_T(T), p)[None])[0]


@pytest.mark.slow
def test_held_back_commands_land_nearer_after_calibration(mini_more, mini_calibrated, tmp_path):
    """Fit on the frames of A and B without a held-back third, re-plan that third: nearer the truth, both the
    true target (closed loop) and the terrain in its new frame (the registration), on every fold."""
    from pipeline.inputs.settings import Settings
    from pipeline.inputs.targets import Target
    from pipeline.tools.calibrate.calibrate import calibrate, write_config
    from pipeline.tools.calibrate.observations import PlannedWorkspace, register_command, window_mask
    from pipeline.tools.simulator.closed_loop import downlinked_frame
    from pipeline.tools.simulator.scene import Scene
    from pipeline.tools.simulator.truth import StationTruth
    from stages.aim.plan import plan_command

    wss, frs = [mini_more["ws"]["A"], mini_more["ws"]["B"]], [mini_more["frames"]["A"], mini_more["frames"]["B"]]
    full = mini_calibrated
    ids = [o.observation.id for o in full.used]
    assert len(ids) >= 8
    again = calibrate(wss, frs, collected=full)  # the same observations fitted again: the same fit
    assert np.array_equal(again.fit.values, full.fit.values) and again.observations is full.observations
    with pytest.raises(ValueError):  # another workspace set's observations are not reused
        calibrate(wss[:1], frs[:1], collected=full)
    with pytest.raises(ValueError):  # nor those of other frames
        calibrate(wss, frs[::-1], collected=full)
    pws = {s: PlannedWorkspace.open(mini_more["ws"][s]) for s in ("A", "B")}
    truths = {s: StationTruth.of(mini_more["build"] / s) for s in ("A", "B")}
    scenes = {s: Scene(truths[s].terrain) for s in ("A", "B")}
    settings = Settings.load(MINI_SETTINGS)
    miss, shift = {"before": [], "after": []}, {"before": [], "after": []}
    # before: the nominal config's command is the day's own, and its returned frame the one registered already
    shift["before"] = [float(np.hypot(*o.registration.shift_px)) for o in full.used]
    for k in range(3):
        held = ids[k::3]
        run = calibrate(wss, frs, exclude=held, collected=full)  # the frames registered once, fitted per fold
        assert {o["id"] for o in run.config["calibration"]["observations"] if o["used"] == "validation"} == set(held)
        after = RoverModel.load(write_config(run.config, tmp_path / f"fold{k}.yaml"))
        for i in held:
            sid, tid = i.split("/")
            cmd = next(c for c in pws[sid].sheet["commands"] if c["target_id"] == tid)
            t = Target(id=tid, rover_m=tuple(cmd["target"]["rover_m"]), range_m=tuple(cmd["allowed_range_m"]))
            for tag, m in (("before", full.base), ("after", after)):
                c = plan_command(m, t, None, settings).model_dump(mode="json")
                miss[tag].append(float(np.hypot(*(_true_px(truths[sid], cmd, c) - c["mscam"]["aim_px"]))))
                if tag == "before":
                    assert np.allclose([c["mast"]["yaw_deg"], c["mast"]["pitch_deg"]],
                                       [cmd["mast"]["yaw_deg"], cmd["mast"]["pitch_deg"]], atol=1e-6)
                    continue
                cam, tr = truths[sid].rover.mscam, truths[sid]
                b = c["mscam"]["block"]
                block = cam.grid.block(b["rows"], b["cols"], b["top_left_window"])
                T = tr.T_site_rover @ tr.rover.T_rover(cam.frame, c["mast"]["yaw_deg"], c["mast"]["pitch_deg"])
                img = downlinked_frame(scenes[sid], cam, T, tr.lighting, block, seed=k)
                reg, _, _ = register_command(m, pws[sid].terrain, pws[sid].T_site_rover_dem, c, img,
                                             window_mask(cam.grid, block.windows))
                if reg.ok:
                    shift[tag].append(float(np.hypot(*reg.shift_px)))
    mb, ma = np.median(miss["before"]), np.median(miss["after"])
    sb, sa = np.median(shift["before"]), np.median(shift["after"])
    assert 0 < ma < 0.8 * mb, (miss, ma, mb)
    assert 0 < sa < 0.6 * sb and sa < 9.0, (shift, sa, sb)


@pytest.mark.slow
def test_replay_with_the_calibrated_config_reruns_aim_sheet_report_and_uses_its_covariance(mini_more, mini_calibrated,
                                                                                         tmp_path):
    from pipeline.app.replay import replay
    from pipeline.tools.calibrate.calibrate import write_config

    run = mini_calibrated
    cfg = write_config(run.config, tmp_path / "cal.yaml")
    res = replay([mini_more["ws"]["A"], mini_more["ws"]["B"]], tmp_path / "replay", rover=str(cfg), jobs=1)
    for r in res:
        assert r["reran"] == ["aim", "sheet", "report"], r["reran"]
        moved = [row for row in r["rows"] if row["status"] == "commanded"]
        assert moved and all(0 < abs(row["d_yaw_deg"]) + abs(row["d_pitch_deg"]) < 0.5 for row in moved)
    old = {c["target_id"]: c for c in json.loads((mini_more["ws"]["A"] / "sheet.json").read_text())["commands"]}
    new = json.loads((Path(res[0]["workspace"]) / "sheet.json").read_text())
    assert new["rover"]["name"] == run.config["name"]
    for c in new["commands"]:
        e = c["aiming_error"]
        assert e["error_model"] == "calibrated_covariance" and 0 < max(e["survey_sigma_px"]) < 5
        assert e["three_sigma_deg"] < old[c["target_id"]]["aiming_error"]["three_sigma_deg"]
    # --block 1x1 on the calibrated config: one window where the 3-sigma fits, refused by block_3sigma where not
    r = cli("run", mini_more["build"] / "A", "--out", Path(res[0]["workspace"]), "--rover", cfg, "--settings",
            MINI_SETTINGS, "--targets", mini_more["root"] / "targets_A.yaml", "--block", "1x1", "--json")
    sheet = json.loads((Path(res[0]["workspace"]) / "sheet.json").read_text())
    assert sheet["commands"] and all(len(c["mscam"]["roi_windows"]) == 1 for c in sheet["commands"])
    assert all(c["checks"]["block_3sigma"] == "passed" for c in sheet["commands"])
    big = [x for x in sheet["refused"] if x["check"] == "block_3sigma"]
    assert r.exit_code == (3 if sheet["refused"] else 0)
    for x in big:
        assert "does not fit the requested 1x1 block" in x["reason"]
