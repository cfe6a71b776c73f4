"""Window numbering and the ROI block, by hand-computed cases (SPEC §4, Fig. 5)."""

import pytest

from pipeline.errors import BadInput
from pipeline.roi import WindowGrid

G = WindowGrid(2048, 2048, 256)


def test_numbering_row_major_from_top_left():
    assert G.n_windows == 64
    assert G.pixel_ranges(1) == ((0, 255), (0, 255))
    assert G.pixel_ranges(8) == ((0, 255), (1792, 2047))
    assert G.pixel_ranges(9) == ((256, 511), (0, 255))
    assert G.pixel_ranges(64) == ((1792, 2047), (1792, 2047))
    assert G.pixel_ranges(27) == ((768, 1023), (512, 767))


def test_window_of_pixel_uses_pixel_centres():
    assert G.window_of_pixel(0, 0) == 1
    assert G.window_of_pixel(255.49, 0) == 1
    assert G.window_of_pixel(255.5, 0) == 2  # the edge between pixel 255 and 256
    assert G.window_of_pixel(300, 10) == 2
    assert G.window_of_pixel(10, 300) == 9
    assert G.window_of_pixel(2047, 2047) == 64
    assert G.window_of_pixel(-0.6, 0) is None
    assert G.window_of_pixel(2047.6, 0) is None


def test_default_block_is_centred_and_snapped():
    b = G.block(2, 3)
    assert b.windows == [27, 28, 29, 35, 36, 37]
    assert b.centre_px == (895.5, 1023.5)
    assert b.edges_px == (511.5, 1279.5, 767.5, 1279.5)
    assert b.margins_px(895.5, 1023.5) == (384.0, 256.0)
    assert b.contains(511.6, 768) and not b.contains(511.4, 768)


def test_block_at_a_window_and_errors():
    b = G.block(2, 3, top_left=1)
    assert b.windows == [1, 2, 3, 9, 10, 11] and b.centre_px == (383.5, 255.5)
    with pytest.raises(BadInput):
        G.block(2, 3, top_left=8)  # runs off the right edge
    with pytest.raises(BadInput):
        G.block(9, 1)
    with pytest.raises(BadInput):
        G.row_col(65)
