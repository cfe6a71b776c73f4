"""The MSCam ROI window grid and numbering (SPEC §4, the paper's Fig. 5).

The image is cut into square windows of ``window_px`` (default 256 px, 8x8 on
2048x2048).  Windows are numbered 1..N row-major from the top-left: window k
covers rows ``window_px*((k-1)//n_cols)`` .. +window_px-1 and columns
``window_px*((k-1) % n_cols)`` .. +window_px-1.  Pixel (u, v) = (column, row),
(0, 0) the centre of the top-left pixel, so pixel column c spans u in
[c-0.5, c+0.5).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pipeline.errors import BadInput


@dataclass(frozen=True)
class WindowGrid:
    width_px: int
    height_px: int
    window_px: int = 256

    @property
    def n_cols(self) -> int:
        return self.width_px // self.window_px

    @property
    def n_rows(self) -> int:
        return self.height_px // self.window_px

    @property
    def n_windows(self) -> int:
        return self.n_cols * self.n_rows

    def number(self, row: int, col: int) -> int:
        """Window number (1-based) of 0-based window row and column."""
        return row * self.n_cols + col + 1

    def row_col(self, k: int) -> tuple[int, int]:
        """0-based (window row, window column) of window ``k``."""
        if not 1 <= k <= self.n_windows:
            raise BadInput(f"window {k} does not exist; expected 1..{self.n_windows}", field="window")
        return (k - 1) // self.n_cols, (k - 1) % self.n_cols

    def pixel_ranges(self, k: int) -> tuple[tuple[int, int], tuple[int, int]]:
        """((row_first, row_last), (col_first, col_last)) pixel indices, inclusive."""
        r, c = self.row_col(k)
        w = self.window_px
        return (r * w, r * w + w - 1), (c * w, c * w + w - 1)

    def window_of_pixel(self, u: float, v: float) -> int | None:
        """Window containing image point (u, v), or None outside the image."""
        col = math.floor((u + 0.5) / self.window_px)
        row = math.floor((v + 0.5) / self.window_px)
        if not (0 <= col < self.n_cols and 0 <= row < self.n_rows):
            return None
        return self.number(row, col)

    def block(self, rows: int, cols: int, top_left: int | None = None) -> "RoiBlock":
        """A block of rows x cols windows; default centred on the image, snapped to the grid.

        Centring snaps down: the first window row is ``(n_rows - rows) // 2``.
        """
        if not (1 <= rows <= self.n_rows and 1 <= cols <= self.n_cols):
            raise BadInput(f"block {rows}x{cols} windows does not fit the {self.n_rows}x{self.n_cols} grid", field="block")
        if top_left is None:
            r0, c0 = (self.n_rows - rows) // 2, (self.n_cols - cols) // 2
        else:
            r0, c0 = self.row_col(top_left)
            if r0 + rows > self.n_rows or c0 + cols > self.n_cols:
                raise BadInput(
                    f"block {rows}x{cols} from window {top_left} runs off the {self.n_rows}x{self.n_cols} grid",
                    field="window",
                )
        return RoiBlock(self, r0, c0, rows, cols)


@dataclass(frozen=True)
class RoiBlock:
    """A rectangular block of windows: rows x cols starting at window row/col (0-based)."""

    grid: WindowGrid
    row0: int
    col0: int
    rows: int
    cols: int

    @property
    def windows(self) -> list[int]:
        return [self.grid.number(r, c) for r in range(self.row0, self.row0 + self.rows)
                for c in range(self.col0, self.col0 + self.cols)]

    @property
    def top_left(self) -> int:
        return self.grid.number(self.row0, self.col0)

    @property
    def edges_px(self) -> tuple[float, float, float, float]:
        """(u_min, u_max, v_min, v_max): the block's outer pixel edges in image coordinates."""
        w = self.grid.window_px
        return (self.col0 * w - 0.5, (self.col0 + self.cols) * w - 0.5,
                self.row0 * w - 0.5, (self.row0 + self.rows) * w - 0.5)

    @property
    def centre_px(self) -> tuple[float, float]:
        """(u, v) of the block centre: the aim point."""
        u0, u1, v0, v1 = self.edges_px
        return (0.5 * (u0 + u1), 0.5 * (v0 + v1))

    def margins_px(self, u: float, v: float) -> tuple[float, float]:
        """Distance from (u, v) to the nearest block edge along u and along v (negative: outside)."""
        u0, u1, v0, v1 = self.edges_px
        return (min(u - u0, u1 - u), min(v - v0, v1 - v))

    def contains(self, u: float, v: float) -> bool:
        """Whether (u, v) falls in one of the block's windows: its pixel edges half-open like a pixel's,
        [u_min, u_max) x [v_min, v_max), so a point on the edge it shares with the next window is the next
        window's (as :meth:`WindowGrid.window_of_pixel` says)."""
        u0, u1, v0, v1 = self.edges_px
        return u0 <= u < u1 and v0 <= v < v1
