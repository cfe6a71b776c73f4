"""The fitting module on synthetic data with known perturbations: pixel and pose observations, observability."""

import numpy as np
import pytest

from pipeline.rover.fitting import (
    Param,
    PixelObservation,
    PoseObservation,
    fit,
    param_values,
    survey_params,
    with_values,
)
from pipeline.rover.model import RoverModel

PARAMS = [Param("mast_yaw", "rpy_deg", 1, 0.5), Param("mast_yaw", "rpy_deg", 2, 0.5), Param("mast_pitch", "rpy_deg", 0, 0.5),
          Param("mast_pitch", "rpy_deg", 2, 0.5), Param("mast_yaw", "zero_offset_deg", 0, 1.0),
          Param("mast_pitch", "zero_offset_deg", 0, 1.0),
          # roll about the yaw axis itself: exactly the same rotation as the yaw zero offset
          Param("mast_yaw", "rpy_deg", 0, 0.5)]
DELTA = np.array([0.2, -0.15, 0.25, 0.1, 0.3, -0.2, 0.0])


def _truth(model):
    return RoverModel(with_values(model.config, PARAMS, param_values(model.config, PARAMS) + DELTA))


def _pixel_obs(mt, n, seed, noise_px=0.3):
    rng = np.random.default_rng(seed)
    cam = mt.mscam
    out = []
    for _ in range(n):
        y, p = rng.uniform(-150, 150), rng.uniform(-60, 20)
        uv = rng.uniform(100, 1900, 2)
        T = mt.T_rover(cam.frame, y, p)
        P = T[:3, :3] @ (cam.unproject(uv[None])[0] * rng.uniform(3, 15)) + T[:3, 3]
        out.append(PixelObservation("mscam", y, p, tuple(P), tuple(uv + rng.normal(0, noise_px, 2)), noise_px))
    return out


@pytest.mark.parametrize("seed", [1, 7])
def test_pixel_observations_recover_known_perturbations(model, seed):
    mt = _truth(model)
    obs = _pixel_obs(mt, 40, seed)
    obs[3] = PixelObservation(obs[3].camera, obs[3].yaw_deg, obs[3].pitch_deg, obs[3].point_m,
                              (obs[3].uv_px[0] + 40.0, obs[3].uv_px[1]), 0.3)  # one outlier: the robust loss copes
    r = fit(model, PARAMS, obs, _pixel_obs(mt, 20, seed + 100))
    truth = dict(zip([p.name for p in PARAMS], param_values(mt.config, PARAMS)))
    # the exactly degenerate roll is found, reported and held at its prior
    assert [p.name for p in r.held] == ["frames.mast_yaw.rpy_deg[0]"]
    assert r.weak_directions and r.weak_directions[0]["singular_value"] < 1e-3
    assert "frames.mast_yaw.joint.zero_offset_deg" in r.weak_directions[0]
    assert param_values(r.config, r.held)[0] == param_values(model.config, r.held)[0]
    for p, v, s in zip(r.params, r.values, r.sigma):
        assert 0 < s < p.prior_sigma and abs(v - truth[p.name]) < 3 * s, p.name
    assert r.before.pixel_rms_px > 10 and 0.1 < np.median(r.after.pixel_px) < 0.8
    assert 35 < r.after.pixel_px[3] < 45  # the outlier stays an outlier, it did not pull the fit
    assert r.validation_before.pixel_rms_px > 10 and 0.1 < r.validation_after.pixel_rms_px < 0.8


def test_pose_observations_and_survey_params(model):
    ps = survey_params(model)
    groups = {p.group for p in ps}
    assert groups == {"mount", "pan_axis", "tilt_axis", "zero_offsets", "camera_rotation"}
    assert not any(p.key == "xyz_m" for p in ps)  # lever arms held by default
    assert any(p.key == "xyz_m" for p in survey_params(model, lever_arms=True))
    rng = np.random.default_rng(5)
    delta = rng.normal(0, 0.2, len(ps))
    mt = RoverModel(with_values(model.config, ps, param_values(model.config, ps) + delta))
    obs = []
    for y, p in rng.uniform([-150, -60], [150, 30], (30, 2)):
        T = mt.T("rover", "mscam_optical", y, p)
        obs.append(PoseObservation("mscam_optical", "rover", y, p, T, 1e-4, 1e-3))
    r = fit(model, ps, obs)
    assert r.held, "rotations of the mount, the pan axis and the camera trade against each other"
    # what the fit cannot separate it must still reproduce: the poses
    assert r.before.rotation_rms_deg > 0.05 and 0 <= r.after.rotation_rms_deg < 1e-4
    assert r.after.position_rms_m < 1e-5
    assert r.covariance.shape == (len(r.params), len(r.params)) and np.all(np.isfinite(r.sigma))


def test_fit_works_for_a_rover_with_other_joint_names():
    m = RoverModel.load("msl-curiosity")
    ps = [Param("rsm_azimuth", "rpy_deg", 0, 0.5), Param("rsm_elevation", "zero_offset_deg", 0, 0.5)]
    mt = RoverModel(with_values(m.config, ps, param_values(m.config, ps) + [0.1, -0.2]))
    obs = [PoseObservation("navcam_left_a", "rover_nav", a, e, mt.T("rover_nav", "navcam_left_a", a, e))
           for a, e in [(10, 60), (100, 80), (200, 70), (300, 90), (150, 65)]]
    r = fit(m, ps, obs)
    assert np.allclose(r.values - param_values(m.config, ps), [0.1, -0.2], atol=1e-6)


def test_the_covariance_matches_a_monte_carlo_of_the_fit(model):
    """30 fits of the same 40 views with fresh pixel noise of 0.15 px declared as 0.5 px: the spread of the
    estimates is what the fit's σ says (scaled by its variance factor, expected (0.15/0.5)^2 = 0.09); an
    unscaled covariance claims 3.3x that spread (measured spread/σ 0.79..1.06 per parameter, ~1 s)."""
    ps = [PARAMS[i] for i in (0, 1, 3, 4, 5)]  # well seen by the data: the prior does not shape their spread
    mt = RoverModel(with_values(model.config, ps, param_values(model.config, ps) + DELTA[[0, 1, 3, 4, 5]]))
    truth = param_values(mt.config, ps)
    rng = np.random.default_rng(3)
    views = []
    for _ in range(40):
        y, p, uv = rng.uniform(-150, 150), rng.uniform(-60, 20), rng.uniform(100, 1900, 2)
        T = mt.T_rover(mt.mscam.frame, y, p)
        views.append((y, p, tuple(T[:3, :3] @ (mt.mscam.unproject(uv[None])[0] * rng.uniform(3, 15)) + T[:3, 3]), uv))
    est, cov, vf = [], [], []
    for k in range(30):
        noise = np.random.default_rng(100 + k)
        obs = [PixelObservation("mscam", y, p, P, tuple(uv + noise.normal(0, 0.15, 2)), 0.5) for y, p, P, uv in views]
        r = fit(model, ps, obs)
        if k == 0:  # a floor of 1 on the variance factor: the declared sigmas are trusted as a lower bound
            floored = fit(model, ps, obs, variance_floor=1.0)
            assert floored.variance_factor == 1.0 and 0.05 < r.variance_factor < 0.15
            assert np.allclose(floored.covariance, r.covariance / r.variance_factor, rtol=1e-6)
            assert fit(model, ps, obs, variance_floor=0.01).variance_factor == r.variance_factor  # below: no effect
        assert not r.held
        est.append(r.values)
        cov.append(r.covariance)
        vf.append(r.variance_factor)
    est, cov = np.array(est), np.array(cov)
    assert 0.06 < np.mean(vf) < 0.12  # measured 0.085
    ratio = np.sqrt(np.diagonal(cov, axis1=1, axis2=2).mean(0)) / est.std(0, ddof=1)
    assert np.all((0.6 < ratio) & (ratio < 1.6)), ratio
    # the truth, whitened by each fit's own covariance: chi-square with 5 degrees of freedom on average
    d = est - truth
    chi2 = np.einsum("ki,kij,kj->k", d, np.linalg.inv(cov), d)
    assert 0.5 * 5 < chi2.mean() < 1.6 * 5, chi2.mean()


def test_with_values_sets_a_config_files_entries_and_keeps_the_rest_as_written():
    from pipeline.rover.config import RoverConfig
    from tests.conftest import SIMPLE

    raw = {"name": "simple", "frames": {**SIMPLE["frames"], "mscam": {"parent": "mast_pitch", "note": "as written"}},
           "cameras": SIMPLE["cameras"]}
    ps = [Param("mscam", "rpy_deg", 2), Param("mast_pitch", "zero_offset_deg"), Param("mast_base", "xyz_m", 2),
          Param("mast_base", "xyz_m", 0)]
    out = with_values(raw, ps, [1.5, -0.25, 1.25, 0.75])
    assert out["frames"]["mscam"] == {"parent": "mast_pitch", "note": "as written", "rpy_deg": [0.0, 0.0, 1.5]}
    assert out["frames"]["mast_pitch"]["joint"] == {**SIMPLE["frames"]["mast_pitch"]["joint"], "zero_offset_deg": -0.25}
    assert out["frames"]["mast_base"] == {"parent": "rover", "xyz_m": [0.75, 0.0, 1.25]}
    assert list(out) == ["name", "frames", "cameras"] and list(out["frames"]) == list(raw["frames"])
    assert raw["frames"]["mscam"] == {"parent": "mast_pitch", "note": "as written"}  # the input is not modified
    assert "zero_offset_deg" not in raw["frames"]["mast_pitch"]["joint"]
    # the same values as on the typed config
    typed = with_values(RoverConfig.model_validate(raw), ps, [1.5, -0.25, 1.25, 0.75])
    assert np.allclose(param_values(RoverConfig.model_validate(out), ps), param_values(typed, ps))
    assert np.allclose(param_values(typed, ps), [1.5, -0.25, 1.25, 0.75])
