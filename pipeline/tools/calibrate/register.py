"""Where did the target really land?  Register the predicted MSCam view against the returned frame.

The *predicted view* is what the plan expects the MSCam to see over the
downlinked block: rays of the planning camera at the commanded angles, cast
onto the station's DEM, coloured by its DOM (never the truth).  The DOM has
cells of a few centimetres, tens of MSCam pixels at a few metres, so both
images are compared at the DOM's scale: the frame is binned by ``scale``
(about a quarter of a DOM cell in MSCam pixels) and blurred to the DOM's
cell average.  Then

1. normalised cross-correlation (OpenCV ``matchTemplate``) of the central part
   of the predicted view over the frame, within +-``max_shift_px``: the peak,
   refined to sub-pixel by a parabola, and the best correlation away from it;
2. ECC (``findTransformECC``, translation) from that peak, over the valid pixels;
3. the 1-sigma of the shift from the Gauss-Newton information of the ECC fit:
   residual variance x (sum of gradient outer products)^-1, inflated by the
   residuals' correlation area (they are smooth at the blur scale).

Quality gates (each a named check; a frame that fails one gives no observation):
``coverage`` (the DEM covers too little of the block), ``texture`` (the view is
too featureless to register: predicted sigma too large; or the frame itself is flat), ``peak_at_edge`` (the
shift reaches the search limit), ``weak_peak`` (low correlation), ``ambiguous``
(a second peak nearly as high), ``ecc`` (no convergence or a low coefficient),
``inconsistent`` (ECC and the correlation peak disagree).
Shifts are in full-resolution MSCam pixels, (du, dv) = real - predicted.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import cv2
import numpy as np

from pipeline.geometry.roi import RoiBlock
from pipeline.products.terrain import TerrainProducts
from pipeline.rover.model import RoverModel


@dataclass(frozen=True)
class Gates:
    """Thresholds of the quality gate (correlations are normalised, -1..1)."""

    min_coverage: float = 0.7  # fraction of the block the DEM + DOM cover
    view_noise: float = 0.01  # DOM reflectance noise and mismatch (1-sigma, DOM units) the texture is judged against
    min_frame_contrast: float = 0.01  # std / mean of the frame at the DOM's scale: below it, a featureless frame
    max_sigma_px: float = 3.0  # predicted 1-sigma of the shift (full-resolution px): above it, too featureless
    min_peak: float = 0.8  # normalised cross-correlation at the peak
    max_second_ratio: float = 0.85  # best correlation away from the peak / the peak
    min_ecc: float = 0.8  # ECC correlation coefficient
    max_disagreement_px: float = 6.0  # |ECC - correlation peak| (full-resolution px)
    max_part_spread_px: float = 8.0  # parts of the block (its windows) registered alone: at least half of them must
    # land within this of the whole's shift
    min_part_samples: int = 24  # a part is registered alone only with at least this many samples a side
    #: what the DOM/DEM-vs-frame mismatch adds to the shift's 1-sigma (px): the registration error against the
    #: truth on the sample stations is 1-3 px where the fit information alone claims tenths of a pixel
    model_sigma_px: float = 1.5


@dataclass(frozen=True)
class Registration:
    """The shift of the frame against the predicted view, its 1-sigma, the gate figures and, if refused, why."""

    ok: bool
    shift_px: tuple[float, float]  # (du, dv): real - predicted, full-resolution px
    sigma_px: tuple[float, float]  # 1-sigma along u, v (px)
    scale: int  # binning of the comparison (full-resolution px per sample)
    coverage: float
    peak: float
    second_peak: float
    ecc: float
    check: str | None = None  # the failed gate
    reason: str | None = None

    def as_dict(self) -> dict:
        return asdict(self)


def comparison_scale(range_m: float, cell_m: float, f_px: float, max_scale: int = 8) -> int:
    """Binning factor: about a quarter of a DOM cell's footprint in MSCam pixels at ``range_m``."""
    return int(np.clip(round(f_px * cell_m / max(range_m, 1e-3) / 4.0), 1, max_scale))


def predicted_view(model: RoverModel, terrain: TerrainProducts, T_site_rover: np.ndarray, yaw_deg: float,
                   pitch_deg: float, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """DOM value (N,) and DEM point in site (N, 3) seen by the planning MSCam at pixels ``uv`` (N, 2); NaN where none."""
    cam = model.mscam
    T = T_site_rover @ model.T_rover(cam.frame, yaw_deg, pitch_deg)
    d = cam.unproject(uv) @ T[:3, :3].T
    o = T[:3, :3] @ cam.centre_m + T[:3, 3]
    t = terrain.cast(o, d)
    P = np.full((len(uv), 3), np.nan)
    ok = np.isfinite(t)
    P[ok] = o + d[ok] * t[ok, None]
    g = np.full(len(uv), np.nan)
    if ok.any():
        g[ok] = terrain.dom_at(P[ok, 0], P[ok, 1])
    return g, P


def block_samples(block: RoiBlock, scale: int) -> tuple[np.ndarray, tuple[int, int], tuple[int, int]]:
    """Full-resolution pixel centres (N, 2) of the binned samples of ``block``; (h, w); (u0, v0) of the crop."""
    u0, u1, v0, v1 = (int(round(x + 0.5)) for x in block.edges_px)
    w, h = (u1 - u0) // scale, (v1 - v0) // scale
    j, i = np.meshgrid(np.arange(w), np.arange(h))
    uv = np.column_stack([(u0 + j * scale + (scale - 1) / 2.0).ravel(), (v0 + i * scale + (scale - 1) / 2.0).ravel()])
    return uv, (h, w), (u0, v0)


def _bin(img: np.ndarray, s: int) -> np.ndarray:
    h, w = img.shape[0] // s, img.shape[1] // s
    return img[: h * s, : w * s].reshape(h, s, w, s).mean(axis=(1, 3))


def _z(img: np.ndarray, valid: np.ndarray) -> np.ndarray:
    v = img[valid]
    out = np.zeros_like(img, dtype=np.float32)
    sd = float(v.std()) if v.size else 0.0
    if sd > 0:
        out[valid] = (v - v.mean()) / sd
    return out


def _parabola(r: np.ndarray, y: int, x: int) -> tuple[float, float]:
    """Sub-pixel offset of the peak of ``r`` at (y, x) from a parabola per axis."""

    def off(a, b, c):
        d = a - 2 * b + c
        return 0.0 if d >= 0 else float(np.clip(0.5 * (a - c) / d, -0.5, 0.5))

    dx = off(r[y, x - 1], r[y, x], r[y, x + 1]) if 0 < x < r.shape[1] - 1 else 0.0
    dy = off(r[y - 1, x], r[y, x], r[y + 1, x]) if 0 < y < r.shape[0] - 1 else 0.0
    return dx, dy


def register(frame_block: np.ndarray, frame_valid: np.ndarray, view: np.ndarray, scale: int, cell_px: float,
             max_shift_px: float = 48.0, gates: Gates = Gates()) -> Registration:
    """Register the binned predicted ``view`` (h, w; NaN = no terrain) against the full-resolution
    ``frame_block`` (h*scale, w*scale) whose pixels ``frame_valid`` came down; see the module doc."""
    s = scale
    F = _bin(frame_block.astype(np.float32), s)
    Fv = _bin(frame_valid.astype(np.float32), s) > 0.999
    P = view.astype(np.float32)
    valid = np.isfinite(P) & Fv
    cov = float(valid.mean())

    def refuse(check, reason, shift=(np.nan, np.nan), peak=np.nan, second=np.nan, ecc=np.nan):
        return Registration(False, tuple(float(x) for x in shift), (np.nan, np.nan), s, cov, float(peak), float(second),
                            float(ecc), check, reason)

    if cov < gates.min_coverage:
        return refuse("coverage", f"the DEM and DOM cover {100 * cov:.0f} % of the block (< {100 * gates.min_coverage:.0f} %): "
                                  "nothing to register the frame against")
    # the DOM is a cell average: blur the binned frame to that scale (cell_px in full-resolution px)
    sig_f = max(0.4 * cell_px / s, 0.5)
    Pf = np.where(valid, P, np.nanmean(P[valid])).astype(np.float32)
    Pf = cv2.GaussianBlur(Pf, (0, 0), 0.5)
    Ff = cv2.GaussianBlur(np.where(Fv, F, F[Fv].mean() if Fv.any() else 0).astype(np.float32), (0, 0), sig_f)
    corr_area = 4.0 * np.pi * max(sig_f, 1.0) ** 2  # residuals are correlated over the blur
    # texture: what the view's gradients (DOM units) say about a shift, against the DOM's own noise level
    A_abs = _structure(Pf, valid)
    lam = np.linalg.eigvalsh(A_abs)
    sig_pred = float(s * gates.view_noise * np.sqrt(corr_area / max(lam[0], 1e-30)))
    if sig_pred > gates.max_sigma_px:
        return refuse("texture", f"the predicted view is too featureless to register: its contrast gives the shift "
                                 f"to {sig_pred:.3g} px (1-sigma) at best along its weakest direction "
                                 f"(> {gates.max_sigma_px} px)")
    fv = Ff[Fv]
    if fv.size == 0 or float(fv.std()) < gates.min_frame_contrast * max(float(np.abs(fv.mean())), 1.0):
        return refuse("texture", f"the returned frame is featureless over the block (contrast "
                                 f"{float(fv.std()) / max(float(np.abs(fv.mean())), 1.0):.2g} < {gates.min_frame_contrast} at "
                                 "the DOM's scale): nothing to register")
    Pz, Fz = _z(Pf, valid), _z(Ff, Fv)
    A = _structure(Pz, valid)
    m = int(np.ceil(max_shift_px / s))
    h, w = Pz.shape
    if h - 2 * m < 4 or w - 2 * m < 4:
        m = max(1, min(h, w) // 2 - 2)
    T = Pz[m:h - m, m:w - m]
    R = cv2.matchTemplate(Fz, T, cv2.TM_CCOEFF_NORMED)
    y, x = np.unravel_index(int(np.argmax(R)), R.shape)
    peak = float(R[y, x])
    second = _second_peak(R, y, x)
    dx, dy = _parabola(R, y, x)
    t_nc = np.array([x + dx - m, y + dy - m]) * s
    if x in (0, R.shape[1] - 1) or y in (0, R.shape[0] - 1):
        return refuse("peak_at_edge", f"the best match lies at the edge of the +-{m * s} px search: the frame is "
                                      "shifted further than that from the prediction, or matches nowhere",
                      t_nc, peak, second)
    if peak < gates.min_peak:
        return refuse("weak_peak", f"the best normalised correlation is {peak:.2f} (< {gates.min_peak}): the frame "
                                   "does not look like the predicted view", t_nc, peak, second)
    if second > gates.max_second_ratio * peak:
        return refuse("ambiguous", f"a second match ({second:.2f}) is nearly as good as the best ({peak:.2f}; ratio "
                                   f"> {gates.max_second_ratio}): the shift is ambiguous", t_nc, peak, second)
    warp = np.array([[1, 0, t_nc[0] / s], [0, 1, t_nc[1] / s]], np.float32)
    mask = (valid & _inner(valid.shape, m)).astype(np.uint8)
    try:
        ecc, warp = cv2.findTransformECC(Pz, Fz, warp, cv2.MOTION_TRANSLATION,
                                         (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-5), mask, 1)
    except cv2.error:
        return refuse("ecc", "ECC did not converge from the correlation peak", t_nc, peak, second)
    t = np.array([warp[0, 2], warp[1, 2]], float) * s
    if ecc < gates.min_ecc:
        return refuse("ecc", f"the ECC coefficient is {ecc:.2f} (< {gates.min_ecc})", t, peak, second, ecc)
    if np.hypot(*(t - t_nc)) > gates.max_disagreement_px:
        return refuse("inconsistent", f"ECC ({t[0]:.1f}, {t[1]:.1f}) px and the correlation peak ({t_nc[0]:.1f}, "
                                      f"{t_nc[1]:.1f}) px disagree by more than {gates.max_disagreement_px} px",
                      t, peak, second, ecc)
    # 1-sigma from the fit: residual of the frame (shifted back) against the view, in z units
    Fw = cv2.warpAffine(Fz, warp, (w, h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
    r = (Fw - ecc * Pz)[mask > 0]
    var_r = float(np.var(r)) if r.size else 1.0
    C = var_r * corr_area * np.linalg.inv(A + 1e-9 * np.eye(2))
    sig = np.sqrt(np.clip(np.diag(C), 0, None)) * s
    # the parts of the block (its windows, or the quadrants of a single window) registered alone from the whole
    parts = _part_shifts(Pz, Fz, mask, warp, s, gates.min_part_samples)
    if len(parts) >= 2:
        dev = np.hypot(*(parts - t).T)
        agree = dev <= gates.max_part_spread_px
        if 2 * agree.sum() < len(parts):
            return refuse("inconsistent", f"the parts of the block disagree: {len(parts) - agree.sum()} of {len(parts)} "
                                          f"registered alone land more than {gates.max_part_spread_px} px from the whole's "
                                          f"({t[0]:+.1f}, {t[1]:+.1f}) px (median offset {np.median(dev):.1f} px)",
                          t, peak, second, ecc)
        ok = parts[agree]
        sig = np.maximum(sig, 1.4826 * np.median(np.abs(ok - np.median(ok, 0)), 0) / np.sqrt(len(ok)))
    sig = np.hypot(np.maximum(sig, 0.05 * s), gates.model_sigma_px)
    return Registration(True, (float(t[0]), float(t[1])), (float(sig[0]), float(sig[1])), s, cov, peak, second,
                        float(ecc))


def _part_shifts(Pz, Fz, mask, warp, s: int, min_samples: int) -> np.ndarray:
    """ECC shifts (full-resolution px) of the block's parts, each from the whole block's warp."""
    h, w = Pz.shape
    win = max(256 // s, min_samples)
    nv, nu = max(1, round(h / win)), max(1, round(w / win))
    if nv * nu == 1:
        nv, nu = (2 if h // 2 >= min_samples else 1), (2 if w // 2 >= min_samples else 1)
    out = []
    if nv * nu < 2:
        return np.zeros((0, 2))
    for i in range(nv):
        for j in range(nu):
            m = np.zeros_like(mask)
            sl = (slice(i * h // nv, (i + 1) * h // nv), slice(j * w // nu, (j + 1) * w // nu))
            m[sl] = mask[sl]
            if m.sum() < min_samples * min_samples // 2:
                continue
            try:
                _, wp = cv2.findTransformECC(Pz, Fz, warp.copy(), cv2.MOTION_TRANSLATION,
                                             (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-4), m, 1)
            except cv2.error:
                continue
            out.append((wp[0, 2] * s, wp[1, 2] * s))
    return np.array(out).reshape(-1, 2)


def _second_peak(R: np.ndarray, y: int, x: int) -> float:
    """The highest local maximum of ``R`` other than the peak at (y, x) (its own hill excluded), or -1."""
    loc = (R >= cv2.dilate(R, np.ones((3, 3), np.uint8))) & (R > -1)
    loc[y, x] = False
    # the peak's own hill: pixels connected to it while R falls monotonically are not other peaks
    hill = np.zeros(R.shape, bool)
    stack = [(y, x)]
    hill[y, x] = True
    while stack:
        a, b = stack.pop()
        for da in (-1, 0, 1):
            for db in (-1, 0, 1):
                i, j = a + da, b + db
                if 0 <= i < R.shape[0] and 0 <= j < R.shape[1] and not hill[i, j] and R[i, j] <= R[a, b]:
                    hill[i, j] = True
                    stack.append((i, j))
    loc &= ~hill
    return float(R[loc].max()) if loc.any() else -1.0


def _structure(img: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Sum over the valid pixels of the gradient outer products (2, 2), per unit of ``img`` per sample."""
    gx = cv2.Sobel(img, cv2.CV_32F, 1, 0, ksize=3) / 8.0
    gy = cv2.Sobel(img, cv2.CV_32F, 0, 1, ksize=3) / 8.0
    a, b, c = (float(np.sum(x[valid])) for x in (gx * gx, gx * gy, gy * gy))
    return np.array([[a, b], [b, c]])


def _inner(shape, m: int) -> np.ndarray:
    out = np.zeros(shape, bool)
    out[m:shape[0] - m, m:shape[1] - m] = True
    return out
