"""The stereo stage's cleaning on images whose noise is above the fixed texture threshold (real JPEGs: blocking and
sensor noise of 3-5 DN on smooth sand and in the sky; the real sol-1431 pair's spikes at 2.5 DN).

A rectified pair, 256 px: band-limited texture at a known disparity; in it either a band of sand without texture
(independent noise of 3.5 DN in each image: SGBM matches noise to noise, at random disparities) or a sky (the same,
reaching the image's top, above a textured skyline).  The cleaning must drop (nearly) every match of the untextured
band and every match in the sky, and keep the textured ground."""

from __future__ import annotations

import cv2
import numpy as np

from pipeline.inputs.settings import StereoSettings
from stages.terrain.stereo import clean_disparity, match, sgbm

N, D, NOISE = 256, 12, 3.5


def _pair(seed: int, flat_rows: slice) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    tex = cv2.GaussianBlur(rng.normal(0, 1, (N, N + D)).astype(np.float32), (0, 0), 1.5)
    tex = 120 + 40 * tex / tex.std()
    left, right = tex[:, :-D].copy(), tex[:, D:].copy()  # right(x) = left(x + D): disparity D everywhere
    for img in (left, right):
        img[flat_rows] = 120.0
        img += rng.normal(0, NOISE, img.shape).astype(np.float32)  # independent noise in each image
    return (np.clip(left, 1, 255).astype(np.uint8), np.clip(right, 1, 255).astype(np.uint8))


def _matched(left, right, s):
    d = match(sgbm(s, 1), left, right, s)
    removed = clean_disparity(d, left, right, s)
    return d, removed


def test_untextured_noisy_ground_gives_no_matches():
    s = StereoSettings(num_disparities_px=32)
    left, right = _pair(1, slice(96, 160))  # a band of smooth, noisy sand between textured ground
    d, removed = _matched(left, right, s)
    assert removed["uncorrelated"] > 0
    sand = d[104:152, 24:-24]
    assert np.isfinite(sand).mean() < 0.01, np.isfinite(sand).mean()  # without the correlation check: 14 %
    ground = d[np.r_[16:88, 168:240]][:, 40:-24]
    assert np.isfinite(ground).mean() > 0.9
    assert np.nanmedian(np.abs(ground - D)) < 0.2


def test_a_noisy_sky_gives_no_matches():
    s = StereoSettings(num_disparities_px=32)
    horizon = 100
    left, right = _pair(2, slice(0, horizon))  # the sky: featureless (noisy) to the image's top
    d, removed = _matched(left, right, s)
    sky = d[:horizon - 5, 24:-24]  # (the windows of the last rows above the skyline correlate on the ridge)
    assert not np.isfinite(sky).any(), np.argwhere(np.isfinite(sky))[:5]  # without the correlation check: 4354 matches
    assert removed["uncorrelated"] > 0
    assert np.isfinite(d[horizon + 12:-16, 40:-24]).mean() > 0.9
