"""Grey pictures of ground with nodata shown as what it is: pale blue diagonal stripes, never a grey.

Ground (DOM reflectance, hillshade, a rendered MSCam view) is drawn in grey
levels, so a nodata cell gets a colour no ground pixel can have: stripes of
two pale blues (``NODATA_RGB``/``NODATA_STRIPE_RGB``), ``period_px`` pixels
apart, which stay visible after the picture is scaled down.
"""

from __future__ import annotations

import numpy as np

NODATA_RGB = (178, 196, 228)  # pale blue: no grey level is this colour
NODATA_STRIPE_RGB = (120, 146, 196)


def nodata_stripes(shape: tuple[int, int], period_px: int) -> np.ndarray:
    """Boolean (rows, cols): True on the darker diagonal stripes (a third of each period)."""
    p = max(int(period_px), 3)
    r, c = np.ogrid[: shape[0], : shape[1]]
    return ((r + c) % p) < max(p // 3, 1)


def grey_rgb(values01: np.ndarray, period_px: int = 8) -> np.ndarray:
    """uint8 RGB (rows, cols, 3) of a 0-1 grey picture; NaN cells striped pale blue (see the module doc)."""
    v = np.asarray(values01, dtype=np.float32)
    ok = np.isfinite(v)
    g = np.rint(np.clip(np.where(ok, v, 0), 0, 1) * 255).astype(np.uint8)
    rgb = np.repeat(g[..., None], 3, axis=-1)
    stripe = nodata_stripes(v.shape, period_px)
    rgb[~ok] = NODATA_RGB
    rgb[~ok & stripe] = NODATA_STRIPE_RGB
    return rgb


def stretch01(values: np.ndarray, lo_pct: float = 1.0, hi_pct: float = 99.0) -> np.ndarray:
    """Values mapped to 0-1 between their lo and hi percentiles (NaN kept); all-NaN stays NaN."""
    v = np.asarray(values, dtype=np.float32)
    if not np.any(np.isfinite(v)):
        return v
    lo, hi = np.nanpercentile(v, [lo_pct, hi_pct])
    return np.clip((v - lo) / max(float(hi - lo), 1e-6), 0, 1)
