"""Registrations along a traverse (issue 30): a station posed away from the telemetry its DEM was built with.

Along a drifting traverse the previous station is posed at its corrected pose (the graph's, or its own
displacement's), metres and degrees from the telemetry its DEM is stated in.  What the registration reads off
that DEM (the ground's normal at each shared point, for the cross-station patch affine) must be looked up in the
DEM's own frame, not at the corrected coordinates: on dunes the normal changes by ten degrees within a metre.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from pipeline.geometry.frames import T_site_rover_from_pose, invert_T
from pipeline.traverse.uncertain import compose, odometry_prior, pose_cov, relative
from stages.displacement.refine import station_normals
from tests.test_traverse_chain import chain_build, chain_runs  # noqa: F401  (the chain's fixtures)


class Dunes:
    """h(N, E) = 0.25 sin(2 pi N / 7) + 0.1 E (heights up, m): dunes of 7 m wavelength on a slope."""

    def height_at(self, n, e):
        return 0.25 * np.sin(2 * np.pi * np.asarray(n) / 7.0) + 0.1 * np.asarray(e)


def _normal(ne):
    dn = 0.25 * 2 * np.pi / 7.0 * np.cos(2 * np.pi * ne[:, 0] / 7.0)
    nrm = np.column_stack([dn, np.full(len(ne), 0.1), np.ones(len(ne))])
    return nrm / np.linalg.norm(nrm, axis=1, keepdims=True)


def test_the_dem_normals_of_a_station_posed_off_its_telemetry_are_read_in_the_dem_frame():
    T_tel = T_site_rover_from_pose([3.0, -2.0, 0.1], 30.0, 2.0, -1.0)  # the pose the DEM was built with
    T_corr = T_site_rover_from_pose([3.9, -2.6, 0.12], 31.5, 2.05, -1.0)  # the graph's: 1.1 m, 1.5 deg away
    rng = np.random.default_rng(1)
    ne = rng.uniform(-2, 8, (50, 2))
    X_dem = np.column_stack([ne, -Dunes().height_at(ne[:, 0], ne[:, 1])])
    M = T_corr @ invert_T(T_tel)  # the DEM's site -> the corrected site
    X = X_dem @ M[:3, :3].T + M[:3, 3]
    st = SimpleNamespace(T_site_rover_dem=T_tel, terrain=Dunes())
    got = station_normals(st, X, T_corr)
    want = _normal(ne) @ M[:3, :3].T
    assert np.degrees(np.arccos(np.clip(np.sum(got * want, 1), -1, 1))).max() < 0.05
    # read at the corrected coordinates (the code before) the normals were off by degrees
    off = station_normals(SimpleNamespace(T_site_rover_dem=T_corr, terrain=Dunes()), X, T_corr)
    assert np.degrees(np.arccos(np.clip(np.sum(off * want, 1), -1, 1))).max() > 3.0


def test_the_odometry_prior_is_the_corrected_previous_pose_and_the_drive():
    """The new station's prior: the previous corrected pose composed with the relative telemetry, its
    covariance the drive's (the new station's stated sigma) turned into the corrected axes."""
    T_tel_a = T_site_rover_from_pose([0.0, 0.0, 0.0], 10.0, 1.0, 0.5)
    T_tel_b = T_site_rover_from_pose([7.5, 2.0, -0.3], 14.0, 1.2, 0.4)
    T_corr_a = T_site_rover_from_pose([0.6, -0.4, 0.02], 11.2, 1.0, 0.5)
    C_b = pose_cov(0.8, 0.5, 0.1)
    T, C = odometry_prior(T_corr_a, C_b, T_tel_a, T_tel_b)
    assert np.allclose(T, T_corr_a @ invert_T(T_tel_a) @ T_tel_b, atol=1e-12)
    assert not np.allclose(T[:3, 3], T_tel_b[:3, 3], atol=0.3)  # not the absolute telemetry
    Z, Cz = relative(T_tel_a, T_tel_b, C_b)
    assert np.allclose(C, compose(T_corr_a, np.zeros((6, 6)), Z, Cz)[1], atol=1e-15)
    assert np.isclose(np.trace(C[3:, 3:]), np.trace(C_b[3:, 3:])) and np.isclose(C[2, 2], C_b[2, 2], rtol=1e-3)


@pytest.mark.slow
def test_too_few_blind_matches_are_made_up_by_matching_in_the_odometry_prior_windows(chain_build, chain_runs):
    """The mini chain's B -> C with a ratio test so strict that the blind (windowless) matches cannot reach the
    coarse consensus: the pairs matched inside the windows of the odometry prior (B's corrected pose and the
    drive) give it, and the estimate is where the truth is (before: refused on coarse_inliers)."""
    from pipeline.app.traverse import StationCache, register
    from tests.test_traverse_chain import _truth

    cache = StationCache()
    ws = {s: chain_runs[s].workspace for s in "BC"}
    ctx = cache.day(ws["C"])  # the day the registration takes its settings from, with the strict ratio test
    strict = ctx.settings.displacement.model_copy(update={"coarse_ratio": 0.25})
    ctx.request = ctx.request.model_copy(update={"settings": ctx.settings.model_copy(update={"displacement": strict})})
    T_b = _truth(chain_build, "B")
    tel = {k: cache.day(ws[k]).station for k in "BC"}
    p = tel["C"].info.rover_pose
    T, C = odometry_prior(T_b, pose_cov(p.position_sigma_m, p.heading_sigma_deg, p.attitude_sigma_deg),
                          tel["B"].T_site_rover(), tel["C"].T_site_rover())
    rec = register(ws["B"], T_b, ws["C"], T, C, cache)
    blind = sum(u.coarse_matches or 0 for u in rec.pairs if u.status == "matched")
    windowed = sum(u.coarse_matches or 0 for u in rec.pairs if u.status == "guided")
    assert windowed > 0 and "coarse_inliers" not in rec.failed_gates, (blind, windowed, rec.failed_gates)
    tc = _truth(chain_build, "C")
    assert np.linalg.norm(rec.T_site_rover[:3, 3] - tc[:3, 3]) < 0.03
