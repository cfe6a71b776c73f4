"""Window numbering and the ROI block, by hand-computed cases (SPEC §4, Fig. 5)."""

import pytest

from pipeline.errors import BadInput
from pipeline.geometry.roi import WindowGrid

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


def test_a_grid_wider_than_high_numbers_its_windows_row_major():
    g = WindowGrid(2048, 1024, 256)  # 8 columns, 4 rows
    assert (g.n_cols, g.n_rows, g.n_windows) == (8, 4, 32)
    assert g.pixel_ranges(9) == ((256, 511), (0, 255))  # the second row starts at window 9
    assert g.row_col(9) == (1, 0) and g.row_col(32) == (3, 7) and g.number(3, 7) == 32
    assert g.window_of_pixel(0, 256) == 9 and g.window_of_pixel(2047, 1023) == 32
    assert g.window_of_pixel(0, 1023.6) is None
    assert g.block(2, 3).windows == [11, 12, 13, 19, 20, 21]  # rows (4-2)//2 = 1, columns (8-3)//2 = 2
    assert WindowGrid(1024, 2048, 256).block(1, 1).windows == [14]  # 4 columns, 8 rows: row 3, column 1: 3*4 + 1 + 1


def test_windows_that_do_not_exist_are_refused():
    for k in (0, -1, 65):
        with pytest.raises(BadInput, match=f"window {k} does not exist"):
            G.row_col(k)


def test_the_v_axis_uses_pixel_centres_and_its_edges():
    assert G.window_of_pixel(0, 255.49) == 1
    assert G.window_of_pixel(0, 255.5) == 9  # the edge between rows 255 and 256
    assert G.window_of_pixel(0, -0.5) == 1 and G.window_of_pixel(0, -0.6) is None
    assert G.window_of_pixel(0, 2047.49) == 57 and G.window_of_pixel(0, 2047.6) is None


def test_blocks_at_the_grid_edges_and_odd_rows():
    assert G.block(8, 1).windows == [4 + 8 * r for r in range(8)]  # a full-height block: column (8-1)//2 = 3
    assert G.block(3, 2).windows == [20, 21, 28, 29, 36, 37]  # rows (8-3)//2 = 2: centring snaps down
    assert G.block(2, 3, top_left=6).windows == [6, 7, 8, 14, 15, 16]  # touching the right edge
    assert G.block(2, 3, top_left=49).windows == [49, 50, 51, 57, 58, 59]  # touching the bottom edge
    assert G.block(8, 8, top_left=1).windows == list(range(1, 65))


def test_block_margins_and_contains_are_half_open_like_pixels():
    b = G.block(2, 3)  # windows 27-29, 35-37: u in [511.5, 1279.5), v in [767.5, 1279.5)
    assert b.edges_px == (511.5, 1279.5, 767.5, 1279.5)
    assert b.margins_px(895.5, 800) == (384.0, 32.5)
    assert b.margins_px(600, 1279.0) == (88.5, 0.5)
    assert b.contains(511.5, 1000) and b.contains(600, 767.5)  # the block's own first pixel edges
    assert not b.contains(1279.5, 1000) and G.window_of_pixel(1279.5, 1000) == 30  # the next window's edge
    assert not b.contains(600, 1279.5) and G.window_of_pixel(600, 1279.5) == 43
    assert not b.contains(511.4, 1000) and not b.contains(895.5, 767.4)
