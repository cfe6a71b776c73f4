"""The per-station feature product (stage ``features``): stored once, read back as computed, reused by the
displacement, and extracted again where a previous workspace has none."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from pipeline.errors import BadInput
from pipeline.inputs.settings import Settings
from pipeline.inputs.station import Station
from pipeline.products.artifacts import features_exist, load_features, load_pair_features, save_features
from pipeline.products.features import FeatureMaker, params_of
from pipeline.products.keypoints import FeatureParams, PairKeypoints
from pipeline.rover.model import RoverModel
from pipeline.run.workspace import Workspace
from tests.conftest import MINI_SETTINGS

ARRAYS = ("keypoints", "descriptors", "rect_uvd", "p_rover", "sigma_m", "range_m")


def _same(a: PairKeypoints, b: PairKeypoints) -> bool:
    return a.pair == b.pair and all(getattr(a, k).dtype == getattr(b, k).dtype
                                    and np.array_equal(getattr(a, k), getattr(b, k), equal_nan=True) for k in ARRAYS)


def _committed(ws: Path, stage: str) -> Path:
    out = ws / "stages" / stage
    out.mkdir(parents=True)
    (out / "manifest.json").write_text(json.dumps({"stage": stage, "key": "test"}))
    return out


def test_a_feature_product_round_trips(tmp_path):
    rng = np.random.default_rng(3)
    n = 7
    valid = np.array([1, 1, 0, 1, 0, 1, 1], bool)
    nan3 = np.where(valid[:, None], rng.normal(size=(n, 3)), np.nan)
    pk = PairKeypoints("004", rng.uniform(0, 500, (n, 4)), rng.integers(0, 256, (n, 128), dtype=np.uint8),
                       np.column_stack([rng.uniform(0, 500, (n, 2)), np.where(valid, rng.uniform(2, 60, n), np.nan)]),
                       nan3, np.where(valid, 0.01, np.nan), np.where(valid, 3.0, np.nan))
    empty = PairKeypoints("005", np.zeros((0, 4)), np.zeros((0, 128), np.uint8), np.zeros((0, 3)), np.zeros((0, 3)),
                          np.zeros(0), np.zeros(0))
    prm = FeatureParams(9000, 2, 0.25, True, 0.7)
    out = _committed(tmp_path, "features")
    assert not features_exist(tmp_path / "nothing")
    save_features(out, prm, (512, 384), [pk, empty])
    assert features_exist(tmp_path)
    idx = load_features(tmp_path)
    assert idx.params == prm and idx.image_size == (512, 384) and idx.frame == "rover"
    assert idx.keypoints == {"004": 7, "005": 0} and idx.with_point == {"004": 5, "005": 0}
    back = load_pair_features(tmp_path, "004")
    assert _same(back, pk) and np.array_equal(back.valid, valid)
    assert _same(load_pair_features(tmp_path, "005"), empty)
    with pytest.raises(BadInput, match="no pair '006'"):
        load_pair_features(tmp_path, "006")
    np.savez(out / "features_004.npz", **{k: getattr(pk, k) for k in ARRAYS} | {"descriptors": pk.descriptors * 1.0})
    with pytest.raises(BadInput, match="array 'descriptors' is") as e:
        load_pair_features(tmp_path, "004")
    assert e.value.field == "descriptors" and "features_004.npz" in str(e.value.file)


def _settings():
    return Settings.load(MINI_SETTINGS).displacement


def test_the_stored_product_is_what_an_extraction_gives(mini_runs):
    """The features stage of the mini station B: every pair as a fresh extraction computes it, byte for byte;
    the index names the parameters of the day's settings, the image size, the frame and the counts."""
    st = Station.open(mini_runs["build"] / "B")
    ws = Workspace(mini_runs["root"] / "B")
    model = RoverModel.load(st.rover_ref())
    prm = params_of(_settings())
    idx = load_features(ws)
    maker = FeatureMaker(st, ws, model, prm)
    assert idx.params == prm and idx.frame == "rover" and idx.image_size == tuple(maker.rect.size)
    assert set(idx.keypoints) == {p.id for p in st.navcam.pairs}
    for p in st.navcam.pairs:
        stored, fresh = load_pair_features(ws, p.id), maker.pair(p.id)
        assert len(fresh) > 100 and 0.5 * len(fresh) < fresh.valid.sum() < len(fresh)
        assert _same(stored, fresh) and idx.keypoints[p.id] == len(fresh)
        assert idx.with_point[p.id] == int(fresh.valid.sum())


def _stations(mini_runs, root: Path, use_stored: bool):
    from stages.displacement.features3d import StationFeatures

    s = _settings()
    model = RoverModel.load(mini_runs["build"] / "A" / "rover.yaml")
    return [StationFeatures(Station.open(mini_runs["build"] / sid), Workspace(root / sid), model, s.max_features,
                            s.feature_downscale, s.sigma_disp_px, use_stored=use_stored) for sid in ("A", "B")]


def test_the_displacement_from_the_stored_products_is_the_one_from_a_fresh_extraction(mini_runs):
    from stages.displacement.estimate import estimate

    s = _settings()
    res = {}
    for use_stored in (True, False):
        A, B = _stations(mini_runs, mini_runs["root"], use_stored)
        r = estimate(A, B, s)
        assert (A.source, B.source) == (("product",) * 2 if use_stored else ("extracted",) * 2)
        res[use_stored] = {k: v for k, v in r.as_dict().items() if k != "seconds"}
    assert res[True]["passed"] and res[True]["inliers"] > 40
    assert res[True] == res[False]


def test_a_previous_workspace_without_the_product_has_its_features_extracted(mini_runs, tmp_path):
    """A previous workspace made before the features stage existed: the displacement extracts its features (the
    same result, the manifest says so); one whose product has other parameters is not read either."""
    from pipeline.app.day import make_request, run_stages
    from pipeline.products.artifacts import load_displacement

    prev = tmp_path / "A"
    shutil.copytree(mini_runs["root"] / "A", prev, ignore=shutil.ignore_patterns(".lock"))
    shutil.rmtree(prev / "stages" / "features")
    ws = tmp_path / "B"
    shutil.copytree(mini_runs["root"] / "B", ws, ignore=shutil.ignore_patterns(".lock"))
    A, _ = _stations(mini_runs, tmp_path, True)
    assert A.stored == {} and A.pair("000") is not None and A.source == "extracted"
    run_stages(make_request(mini_runs["build"] / "B", settings_file=MINI_SETTINGS, previous=prev,
                            until="displacement"), ws)
    man = json.loads((ws / "stages" / "displacement" / "manifest.json").read_text())
    assert man["description"]["inputs"]["previous:features"] == "missing"
    assert man["figures"]["features"] == {"previous": "extracted", "this": "product"}
    ref = load_displacement(mini_runs["root"] / "B").as_dict()
    got = load_displacement(ws).as_dict()
    assert {k: v for k, v in got.items() if k != "seconds"} == {k: v for k, v in ref.items() if k != "seconds"}
    # a product made with other extraction parameters: not read
    from stages.displacement.features3d import StationFeatures

    s = _settings()
    other = StationFeatures(Station.open(mini_runs["build"] / "B"), Workspace(mini_runs["root"] / "B"),
                            RoverModel.load(mini_runs["build"] / "A" / "rover.yaml"), s.max_features + 1,
                            s.feature_downscale, s.sigma_disp_px)
    assert other.stored == {} and features_exist(other.ws)
    # nor one made for other mast angles (navcam.yaml) or another navcam chain than this day's
    import dataclasses

    import yaml

    st = Station.open(mini_runs["build"] / "B")
    model = RoverModel.load(mini_runs["build"] / "A" / "rover.yaml")
    same = StationFeatures(st, Workspace(mini_runs["root"] / "B"), model, s.max_features, s.feature_downscale,
                           s.sigma_disp_px)
    assert same.stored and same.pair("000") is not None and same.source == "product"
    moved = tmp_path / "moved"
    moved.mkdir()
    nav = yaml.safe_load((st.root / "navcam.yaml").read_text())
    nav["pairs"][0]["pitch_deg"] += 0.5
    (moved / "navcam.yaml").write_text(yaml.safe_dump(nav))
    assert StationFeatures(dataclasses.replace(st, root=moved), same.ws, model, s.max_features, s.feature_downscale,
                           s.sigma_disp_px).stored == {}
    cfg = yaml.safe_load((mini_runs["build"] / "A" / "rover.yaml").read_text())
    frame = model.chain(model.camera(st.navcam.camera_left).frame)[-1]
    cfg["frames"][frame]["rpy_deg"][0] += 0.05
    (tmp_path / "rover.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    assert StationFeatures(st, same.ws, RoverModel.load(tmp_path / "rover.yaml"), s.max_features, s.feature_downscale,
                           s.sigma_disp_px).stored == {}


def _flann_matcher_reference(f1, f2, ratio):
    """What ``match(approximate=True)`` computed through ``cv2.FlannBasedMatcher`` (DMatch objects) before."""
    import cv2

    from pipeline.formats.features import FLANN_SEED

    cv2.setRNGSeed(FLANN_SEED)
    m = cv2.FlannBasedMatcher({"algorithm": 1, "trees": 4}, {"checks": 64})
    rows = [(a.queryIdx, a.trainIdx, a.distance) for a, *rest in (k for k in m.knnMatch(f1.descriptors, f2.descriptors, k=2)
                                                                 if len(k) == 2) if a.distance < ratio * rest[0].distance]
    out = np.array([r[:2] for r in rows], dtype=int).reshape(-1, 2)
    dist = np.array([r[2] for r in rows], dtype=float)
    if out.size:
        best_back = np.full(len(f2), -1)
        for b in m.knnMatch(f2.descriptors, f1.descriptors, k=1):
            if b:
                best_back[b[0].queryIdx] = b[0].trainIdx
        keep = best_back[out[:, 1]] == out[:, 0]
        out, dist = out[keep], dist[keep]
    return out, dist


def test_the_approximate_matcher_gives_the_flann_matchers_matches_to_the_bit():
    """``match(approximate=True)`` through ``cv2.flann_Index`` (arrays, the mutual check searching back from the
    matched keypoints only): the matches and distances of ``cv2.FlannBasedMatcher`` with the same trees."""
    from pipeline.formats.features import Features, match, unit_descriptors

    rng = np.random.default_rng(5)
    base = rng.integers(0, 120, (3000, 128)).astype(np.uint8)
    twin = np.clip(base[:2000].astype(int) + rng.integers(-6, 7, (2000, 128)), 0, 255).astype(np.uint8)
    f1 = Features(np.zeros((3000, 4)), unit_descriptors(base))
    f2 = Features(np.zeros((2500, 4)), unit_descriptors(np.vstack([twin, rng.integers(0, 120, (500, 128))]).astype(np.uint8)))
    for ratio in (0.8, 0.95):
        got, d = match(f1, f2, ratio=ratio, mutual=True, approximate=True, with_distance=True)
        ref, dr = _flann_matcher_reference(f1, f2, ratio)
        assert 1000 < len(got) < 2100 and np.array_equal(got, ref) and np.array_equal(d, dr)


def test_sums_by_point_are_add_at_to_the_bit():
    from stages.displacement.bundle import _summing

    rng = np.random.default_rng(2)
    idx = rng.integers(0, 40, 400)
    idx[idx == 7] = 8  # a point no row observes: zeros
    v = rng.normal(size=(400, 3, 5)) * 10.0 ** rng.uniform(-8, 8, (400, 1, 1))
    ref = np.zeros((41, 3, 5))
    np.add.at(ref, idx, v)
    got = _summing(idx, 41)(v)
    assert np.array_equal(got, ref) and not got[7].any() and not got[40].any()
    assert _summing(np.zeros(0, int), 3)(np.zeros((0, 2))).shape == (3, 2)


def test_one_blas_thread_sets_and_restores_the_thread_count():
    from pipeline.run.blas import _openblas, one_blas_thread

    libs = _openblas()
    assert libs, "numpy's OpenBLAS not found in the process's maps"
    before = [get() for _, get in libs]
    try:
        for set_, _ in libs:
            set_(2)
        with one_blas_thread():
            assert [get() for _, get in libs] == [1] * len(libs)
        assert [get() for _, get in libs] == [2] * len(libs)
    finally:
        for (set_, _), n in zip(libs, before):
            set_(n)
