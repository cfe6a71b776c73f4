"""The traverse record: covariance propagation (hand-computed), site frames moved only through links, strict
loading, atomic saving."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pipeline.errors import BadInput
from pipeline.geometry.frames import make_T, rot_z
from pipeline.traverse.model import (
    CataloguedTarget,
    FrameLink,
    SiteFrame,
    StationRecord,
    Traverse,
    UncertainPose,
)
from pipeline.traverse.uncertain import compose, invert, relative, transform_point


def _sample(T, C, rng, n):
    """Monte-Carlo draws (n, 4, 4) of a pose under the project's convention (left rotation, additive translation)."""
    from scipy.spatial.transform import Rotation

    d = rng.multivariate_normal(np.zeros(6), C, n)
    out = np.tile(np.eye(4), (n, 1, 1))
    out[:, :3, :3] = Rotation.from_rotvec(d[:, :3]).as_matrix() @ T[:3, :3]
    out[:, :3, 3] = T[:3, 3] + d[:, 3:]
    return out


def _cov_of(Ts, T0):
    from scipy.spatial.transform import Rotation

    rot = Rotation.from_matrix(Ts[:, :3, :3] @ T0[:3, :3].T).as_rotvec()
    return np.cov(np.hstack([rot, Ts[:, :3, 3] - T0[:3, 3]]).T)


def test_heading_sigma_moves_a_point_ten_metres_ahead_sideways_by_the_lever():
    """Hand case: a frame whose heading (rotation about down) has sigma 1 deg; a point 10 m north of its origin:
    the east sigma is 10 m x 1 deg in rad = 0.1745 m, north and down unaffected."""
    C = np.zeros((6, 6))
    C[2, 2] = np.deg2rad(1.0) ** 2
    p, Cp = transform_point(np.eye(4), C, np.array([10.0, 0, 0]), np.zeros((3, 3)))
    assert np.allclose(p, [10, 0, 0])
    assert np.sqrt(Cp[1, 1]) == pytest.approx(10 * np.deg2rad(1.0), rel=1e-12)
    assert Cp[0, 0] == pytest.approx(0, abs=1e-15) and Cp[2, 2] == pytest.approx(0, abs=1e-15)


def test_compose_and_invert_match_monte_carlo():
    rng = np.random.default_rng(3)
    T1, T2 = make_T(rot_z(0.7), [3.0, -1.0, 0.2]), make_T(rot_z(-1.2), [5.0, 2.0, -0.1])
    C1 = np.diag([1e-4, 2e-4, 4e-4, 0.01, 0.02, 0.005])
    C2 = np.diag([3e-4, 1e-4, 2e-4, 0.03, 0.01, 0.002])
    T, C = compose(T1, C1, T2, C2)
    mc = _cov_of(_sample(T1, C1, rng, 20000) @ _sample(T2, C2, rng, 20000), T)
    assert 0 < np.abs(mc - C).max() < 0.05 * np.abs(C).max()
    Ti, Ci = invert(T1, C1)
    mc = _cov_of(np.linalg.inv(_sample(T1, C1, rng, 20000)), Ti)
    assert 0 < np.abs(mc - Ci).max() < 0.05 * np.abs(Ci).max()
    # relative to an exact pose: the covariance rotated into its axes (hand: 90 deg about down swaps N and E)
    _, Cr = relative(make_T(rot_z(np.pi / 2)), np.eye(4), np.diag([0, 0, 0, 1.0, 4.0, 9.0]))
    assert np.allclose(np.diag(Cr)[3:], [4.0, 1.0, 9.0])


def _traverse() -> Traverse:
    """Three frames: SITE_1 (first), SITE_2 opened at station B 10 m north, SITE_3 at C 5 m east of B."""
    I = np.eye(4)
    link2 = UncertainPose.of("SITE_1", make_T(None, [10.0, 0, 0]), np.diag([0, 0, 0, 0.01, 0.04, 0.0]))
    link3 = UncertainPose.of("SITE_2", make_T(None, [0, 5.0, 0]), np.diag([0, 0, 0, 0.09, 0.0, 0.0]))
    st = [StationRecord(id=s, workspace=f"/ws/{s}", station=f"/st/{s}", frame=f, telemetry=UncertainPose.of("SITE_1", I, np.zeros((6, 6))))
          for s, f in (("A", "SITE_1"), ("B", "SITE_2"), ("C", "SITE_3"))]
    return Traverse(frames=[SiteFrame(name="SITE_1", index=1), SiteFrame(name="SITE_2", index=2, parent="SITE_1", origin_station="B"),
                            SiteFrame(name="SITE_3", index=3, parent="SITE_2", origin_station="C")],
                    links=[FrameLink(parent="SITE_1", child="SITE_2", pose=link2),
                           FrameLink(parent="SITE_2", child="SITE_3", pose=link3)],
                    stations=st,
                    targets=[CataloguedTarget(id="rock", station="A", frame="SITE_1", site_ned_m=(12.0, 6.0, 0.5),
                                              cov3=(np.eye(3) * 1e-4).tolist())])


def test_transform_between_composes_the_links_with_their_covariance():
    tr = _traverse()
    T, C = tr.transform_between("SITE_1", "SITE_3")
    assert np.allclose(T[:3, 3], [10.0, 5.0, 0.0])
    assert np.allclose(np.diag(C)[3:], [0.01 + 0.09, 0.04, 0.0])  # independent links: variances add
    T, C = tr.transform_between("SITE_3", "SITE_1")
    assert np.allclose(T[:3, 3], [-10.0, -5.0, 0.0])
    p, Cp = tr.target_in("rock", "SITE_3")  # 12 N 6 E in SITE_1 -> 2 N 1 E in SITE_3
    assert np.allclose(p, [2.0, 1.0, 0.5])
    assert np.allclose(np.diag(Cp), [1e-4 + 0.10, 1e-4 + 0.04, 1e-4])
    with pytest.raises(KeyError, match="no site frame"):
        tr.transform_between("SITE_1", "SITE_9")


def test_frames_not_joined_by_links_do_not_exchange_coordinates():
    tr = _traverse()
    tr.links = tr.links[:1]
    with pytest.raises(KeyError, match="no chain of links"):
        tr.transform_between("SITE_1", "SITE_3")


def test_saved_and_loaded_strictly(tmp_path):
    tr = _traverse()
    tr.save(tmp_path)
    back = Traverse.load(tmp_path)
    assert back == tr
    raw = json.loads((tmp_path / "traverse.json").read_text())
    raw["stations"][1]["frame"] = "SITE_7"
    (tmp_path / "traverse.json").write_text(json.dumps(raw))
    with pytest.raises(BadInput, match="SITE_7") as e:
        Traverse.load(tmp_path)
    assert e.value.field == "stations[1].frame"
    raw["stations"][1]["frame"] = "SITE_2"
    raw["links"][0]["pose"]["cov6"][3][3] = -1.0
    (tmp_path / "traverse.json").write_text(json.dumps(raw))
    with pytest.raises(BadInput, match="positive semi-definite"):
        Traverse.load(tmp_path)
    raw["links"][0]["pose"]["cov6"][3][3] = 0.01
    raw["extra"] = 1
    (tmp_path / "traverse.json").write_text(json.dumps(raw))
    with pytest.raises(BadInput, match="extra"):
        Traverse.load(tmp_path)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary left by the atomic write
