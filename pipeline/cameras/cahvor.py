"""JPL CAHVOR and CAHVORE camera models (Gennery 2001, 2006; Di & Li 2004).

The model's vectors are in the camera's frame of the rover tree (``frame``):
``C`` the perspective centre (m), ``A`` the unit axis, ``H`` and ``V`` (px)
the horizontal and vertical image vectors, ``O`` the unit optical axis of the
radial distortion, ``R = (r0, r1, r2)``; CAHVORE adds ``E = (e0, e1, e2)`` (m,
the entrance-pupil motion along O) and the ``linearity`` L (1 perspective, 0
fisheye/equidistant, other values in between).  Pixel (x, y) = (column, row)
with (0, 0) the centre of the top-left pixel, as in JPL's convention and ours.

Projection of a point P (Gennery 2001; Di & Li 2004 eqs. 1-4):

    p = P - C,  zeta = p.O,  lambda = p - zeta O,  tau = |lambda|^2 / zeta^2
    mu = r0 + r1 tau + r2 tau^2,  p' = p + mu lambda
    x = (p'.H) / (p'.A),  y = (p'.V) / (p'.A)

CAHVORE (Gennery 2006): the ray from P meets the optical axis at
``C + Delta(theta) O`` with ``Delta = (theta / sin theta - 1)(e0 + e1 theta^2 + e2 theta^4)``,
theta its angle to O, found by Newton from
``f(theta) = zeta sin(theta) - l cos(theta) - (theta - sin theta) E(theta) = 0`` (l = |lambda|);
then ``chi = tan(L theta)/L`` (L > 0), ``sin(L theta)/L`` (L < 0), ``theta`` (L = 0),
``p' = (l / chi) O + (1 + mu(chi^2)) lambda`` and x, y as above.  With E = 0 and
L = 1 this is CAHVOR.

The pinhole equivalents (Yakimovsky & Cunningham 1978): hc = A.H, vc = A.V,
hs = |A x H|, vs = |A x V|, H' = (H - hc A)/hs, V' = (V - vc A)/vs.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from pipeline.cameras.model import CameraModel
from pipeline.cameras.pinhole import PinholeCamera
from pipeline.geometry.roi import WindowGrid

NEWTON_MAX = 60


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


@dataclass(frozen=True, eq=False)
class CahvorCamera(CameraModel):
    """A CAHVOR camera in its tree frame ``frame`` (vectors as numpy arrays, see module doc)."""

    kind = "cahvor"
    name: str
    frame: str
    width_px: int
    height_px: int
    C: np.ndarray
    A: np.ndarray
    H: np.ndarray
    V: np.ndarray
    O: np.ndarray  # noqa: E741 - the model's own name
    R: np.ndarray
    bit_depth: int = 8
    min_range_m: float = 0.0
    grid: WindowGrid | None = field(default=None)
    default_block: tuple[int, int] = (2, 3)

    def __post_init__(self):
        for k in ("C", "A", "H", "V", "O", "R"):
            object.__setattr__(self, k, np.asarray(getattr(self, k), dtype=float).reshape(3))
        # A and O are unit vectors by definition; labels round them to 6 digits
        object.__setattr__(self, "A", _unit(self.A))
        object.__setattr__(self, "O", _unit(self.O))

    # ---------------------------------------------------- pinhole terms
    @property
    def hc(self) -> float:
        return float(self.A @ self.H)

    @property
    def vc(self) -> float:
        return float(self.A @ self.V)

    @property
    def hs(self) -> float:
        return float(np.linalg.norm(np.cross(self.A, self.H)))

    @property
    def vs(self) -> float:
        return float(np.linalg.norm(np.cross(self.A, self.V)))

    @property
    def Hp(self) -> np.ndarray:
        """H' = (H - hc A) / hs: the image-plane x direction in ``frame``."""
        return (self.H - self.hc * self.A) / self.hs

    @property
    def Vp(self) -> np.ndarray:
        return (self.V - self.vc * self.A) / self.vs

    @property
    def centre_m(self) -> np.ndarray:
        return self.C.copy()

    @property
    def axis(self) -> np.ndarray:
        return self.A.copy()

    def R_frame_optical(self) -> np.ndarray:
        """Rotation from the camera's pinhole optical frame (z = A, x ~ H', y = z x x) into ``frame``."""
        z = self.A
        x = _unit(self.Hp - (self.Hp @ z) * z)
        return np.column_stack([x, np.cross(z, x), z])

    # ------------------------------------------------------ distortion
    def _distort(self, p: np.ndarray, jacobian: bool):
        """p (N, 3) relative to C -> distorted p' (and dp'/dp (N, 3, 3))."""
        O = self.O
        r0, r1, r2 = self.R
        zeta = p @ O
        lam = p - zeta[:, None] * O
        tau = np.einsum("ij,ij->i", lam, lam) / (zeta * zeta)
        mu = r0 + tau * (r1 + tau * r2)
        pd = p + mu[:, None] * lam
        if not jacobian:
            return pd, None
        P = np.eye(3) - np.outer(O, O)
        dtau = 2.0 * lam / (zeta * zeta)[:, None] - (2.0 * tau / zeta)[:, None] * O  # (N, 3)
        dmu = (r1 + 2.0 * r2 * tau)[:, None] * dtau
        J = np.eye(3)[None] + mu[:, None, None] * P[None] + lam[:, :, None] * dmu[:, None, :]
        return pd, J

    def _undistort_dirs(self, w: np.ndarray) -> np.ndarray:
        """Unit directions of the incoming rays for distorted directions ``w`` (N, 3) from C."""
        O = self.O
        r0, r1, r2 = self.R
        zeta = w @ O
        lam = w - zeta[:, None] * O
        rd = np.linalg.norm(lam, axis=1) / zeta  # |lambda'|/zeta = k (1 + mu(k^2)), solve for k
        k = rd.copy()
        for _ in range(NEWTON_MAX):
            k2 = k * k
            f = k * (1.0 + r0 + k2 * (r1 + k2 * r2)) - rd
            df = 1.0 + r0 + k2 * (3.0 * r1 + 5.0 * r2 * k2)
            dk = f / df
            k -= dk
            if np.all(np.abs(dk) < 1e-16 + 1e-15 * np.abs(k)):
                break
        mu = r0 + k * k * (r1 + k * k * r2)
        d = zeta[:, None] * O + lam / (1.0 + mu)[:, None]
        return _unit(d)

    # ---------------------------------------------------------- the interface
    def _cahv(self, pd: np.ndarray, Jd: np.ndarray | None):
        den = pd @ self.A
        x = (pd @ self.H) / den
        y = (pd @ self.V) / den
        uv = np.stack([x, y], axis=1)
        if Jd is None:
            return uv, None
        gx = (self.H[None] - x[:, None] * self.A[None]) / den[:, None]
        gy = (self.V[None] - y[:, None] * self.A[None]) / den[:, None]
        G = np.stack([gx, gy], axis=1)  # (N, 2, 3) d(x,y)/dp'
        return uv, G @ Jd

    def project(self, p_cam: np.ndarray, jacobian: bool = False):
        """Pixels (N, 2) of points (N, 3) in ``frame``; with ``jacobian`` also d(u,v)/dp (N, 2, 3).

        Points must be in front (``depth > 0``); callers check that first.
        """
        p = np.atleast_2d(np.asarray(p_cam, dtype=float)) - self.C
        pd, Jd = self._distort(p, jacobian)
        uv, J = self._cahv(pd, Jd)
        return (uv, J) if jacobian else uv

    def cahv_rays(self, uv: np.ndarray) -> np.ndarray:
        """Unit directions (N, 3) from C of the linear CAHV part: (V - y A) x (H - x A), toward +A."""
        uv = np.atleast_2d(np.asarray(uv, dtype=float))
        a = self.V[None] - uv[:, 1:2] * self.A[None]
        b = self.H[None] - uv[:, 0:1] * self.A[None]
        w = np.cross(a, b)
        w *= np.sign(w @ self.A)[:, None]
        return _unit(w)

    def unproject(self, uv: np.ndarray) -> np.ndarray:
        return self._undistort_dirs(self.cahv_rays(uv))

    # ------------------------------------------------------------ variants
    def scaled(self, s: int) -> "CahvorCamera":
        """The same camera for an image downsampled by ``s``: H -> H/s + (0.5/s - 0.5) A (same for V)."""
        if s == 1:
            return self
        k = 0.5 / s - 0.5
        return replace(self, width_px=self.width_px // s, height_px=self.height_px // s, H=self.H / s + k * self.A,
                       V=self.V / s + k * self.A, grid=None)

    def upscaled(self, s: int) -> "CahvorCamera":
        """The full-frame camera of which this is the ``s`` x ``s``-summed frame (the inverse of :meth:`scaled`).

        Summing convention (pixel centres, (0, 0) the centre of the top-left pixel): summed pixel i is the
        mean of full-frame pixels s i .. s i + s - 1, so its centre is the full frame's x = s i + (s - 1) / 2,
        i.e. x_full = s x_summed + (s - 1) / 2 (4x4: x_full = 4 x + 1.5) and H_full = s (H - (0.5 / s - 0.5) A).
        """
        if s == 1:
            return self
        k = 0.5 / s - 0.5
        return replace(self, width_px=self.width_px * s, height_px=self.height_px * s, H=s * (self.H - k * self.A),
                       V=s * (self.V - k * self.A), grid=None)

    def transformed(self, T_new_frame: np.ndarray, frame: str) -> "CahvorCamera":
        """The same camera expressed in another frame: vectors rotated, C moved (``T_new_frame`` maps ``frame`` -> new)."""
        R, t = T_new_frame[:3, :3], T_new_frame[:3, 3]
        return replace(self, frame=frame, C=R @ self.C + t, A=R @ self.A, H=R @ self.H, V=R @ self.V, O=R @ self.O)

    def as_dict(self) -> dict:
        """The config form (``c_m, a, h_px, v_px, o, r``)."""
        return {"model": self.kind, "c_m": self.C.tolist(), "a": self.A.tolist(), "h_px": self.H.tolist(),
                "v_px": self.V.tolist(), "o": self.O.tolist(), "r": self.R.tolist()}


@dataclass(frozen=True, eq=False)
class CahvoreCamera(CahvorCamera):
    """CAHVORE (Gennery 2006): CAHVOR plus entrance-pupil terms ``E`` (m) and ``linearity``.

    Non-central: rays start on the optical axis at ``C + Delta(theta) O`` (:meth:`ray_origins`).
    """

    kind = "cahvore"
    E: np.ndarray = field(default_factory=lambda: np.zeros(3))
    linearity: float = 1.0

    def __post_init__(self):
        super().__post_init__()
        object.__setattr__(self, "E", np.asarray(self.E, dtype=float).reshape(3))

    # chi(theta) and its derivative for the linearity L
    def _chi(self, th: np.ndarray):
        L = self.linearity
        if L > 1e-15:
            return np.tan(L * th) / L, 1.0 / np.cos(L * th) ** 2
        if L < -1e-15:
            return np.sin(L * th) / L, np.cos(L * th)
        return th.copy(), np.ones_like(th)

    def _theta_of_chi(self, chi: np.ndarray) -> np.ndarray:
        L = self.linearity
        if L > 1e-15:
            return np.arctan(L * chi) / L
        if L < -1e-15:
            return np.arcsin(L * chi) / L
        return chi.copy()

    def _Et(self, th: np.ndarray):
        e0, e1, e2 = self.E
        t2 = th * th
        return e0 + t2 * (e1 + t2 * e2), th * (2.0 * e1 + 4.0 * e2 * t2)

    def _distort(self, p: np.ndarray, jacobian: bool):
        O = self.O
        r0, r1, r2 = self.R
        zeta = p @ O
        lam = p - zeta[:, None] * O
        l = np.linalg.norm(lam, axis=1)  # noqa: E741
        th = np.arctan2(l, zeta)
        for _ in range(NEWTON_MAX):
            s, c = np.sin(th), np.cos(th)
            E, dE = self._Et(th)
            f = zeta * s - l * c - (th - s) * E
            ups = zeta * c + l * s - (1.0 - c) * E - (th - s) * dE
            dth = f / ups
            th = th - dth
            if np.all(np.abs(dth) < 1e-15):
                break
        if np.any(np.abs(th * self.linearity) >= np.pi / 2):
            raise ValueError("CAHVORE: a point lies beyond the model's field (|L theta| >= 90 deg)")
        small = th < 1e-8
        ths = np.where(small, 1.0, th)
        chi, dchi = self._chi(ths)
        chi2 = chi * chi
        mu = r0 + chi2 * (r1 + chi2 * r2)
        lsafe = np.where(small, 1.0, l)
        zp = l / chi
        pd = zp[:, None] * O + (1.0 + mu)[:, None] * lam
        pd[small] = p[small]
        if not jacobian:
            return pd, None
        s, c = np.sin(ths), np.cos(ths)
        E, dE = self._Et(ths)
        ups = zeta * c + l * s - (1.0 - c) * E - (ths - s) * dE
        lhat = lam / lsafe[:, None]
        dth = (-s / ups)[:, None] * O[None] + (c / ups)[:, None] * lhat  # dtheta/dp (N, 3)
        dchi_dp = dchi[:, None] * dth
        dzp = lhat / chi[:, None] - (l / chi2)[:, None] * dchi_dp
        dmu = ((2.0 * r1 + 4.0 * r2 * chi2) * chi)[:, None] * dchi_dp
        P = np.eye(3) - np.outer(O, O)
        J = (O[None, :, None] * dzp[:, None, :] + lam[:, :, None] * dmu[:, None, :]
             + (1.0 + mu)[:, None, None] * P[None])
        J[small] = np.eye(3)
        return pd, J

    def _incoming(self, w: np.ndarray):
        """Incoming-ray angle theta and unit in-plane direction for distorted directions ``w``."""
        O = self.O
        r0, r1, r2 = self.R
        zeta = w @ O
        lam = w - zeta[:, None] * O
        ln = np.linalg.norm(lam, axis=1)
        rd = ln / zeta  # = chi (1 + mu(chi^2))
        chi = rd.copy()
        for _ in range(NEWTON_MAX):
            c2 = chi * chi
            f = chi * (1.0 + r0 + c2 * (r1 + c2 * r2)) - rd
            df = 1.0 + r0 + c2 * (3.0 * r1 + 5.0 * r2 * c2)
            dc = f / df
            chi -= dc
            if np.all(np.abs(dc) < 1e-16 + 1e-15 * np.abs(chi)):
                break
        th = self._theta_of_chi(chi)
        lhat = np.where(ln[:, None] > 0, lam / np.where(ln > 0, ln, 1.0)[:, None], 0.0)
        return th, lhat

    def unproject(self, uv: np.ndarray) -> np.ndarray:
        th, lhat = self._incoming(self.cahv_rays(uv))
        return _unit(np.cos(th)[:, None] * self.O + np.sin(th)[:, None] * lhat)

    def ray_origins(self, uv: np.ndarray) -> np.ndarray:
        th, _ = self._incoming(self.cahv_rays(uv))
        E, _ = self._Et(th)
        s = np.sin(th)
        with np.errstate(invalid="ignore", divide="ignore"):
            delta = np.where(th > 1e-8, (th / np.where(th > 1e-8, s, 1.0) - 1.0) * E, 0.0)
        return self.C[None] + delta[:, None] * self.O[None]

    def as_dict(self) -> dict:
        d = super().as_dict()
        d.update(e=self.E.tolist(), linearity=float(self.linearity))
        return d


def cahvor_from_spec(name: str, spec) -> CahvorCamera:
    """A CAHVOR(E) camera from a validated config entry."""
    grid = None
    block = (2, 3)
    if spec.roi is not None:
        grid = WindowGrid(spec.width_px, spec.height_px, spec.roi.window_px)
        block = tuple(spec.roi.block_windows)
    common = dict(name=name, frame=spec.frame, width_px=spec.width_px, height_px=spec.height_px, C=spec.c_m, A=spec.a,
                  H=spec.h_px, V=spec.v_px, O=spec.o, R=spec.r, bit_depth=spec.bit_depth, min_range_m=spec.min_range_m,
                  grid=grid, default_block=block)
    if spec.model == "cahvore":
        return CahvoreCamera(**common, E=spec.e, linearity=spec.linearity)
    return CahvorCamera(**common)


def cahvor_from_components(name: str, frame: str, size_px: tuple[int, int], comps: dict, kind: str = "CAHVOR",
                           linearity: float | None = None) -> CahvorCamera:
    """A camera from a label's components (``C``, ``A``, ... as in :class:`pipeline.formats.pds3.CameraModelRecord`)."""
    w, h = size_px
    base = dict(name=name, frame=frame, width_px=int(w), height_px=int(h), C=comps["C"], A=comps["A"], H=comps["H"],
                V=comps["V"], O=comps.get("O", comps["A"]), R=comps.get("R", (0.0, 0.0, 0.0)))
    if kind == "CAHVORE":
        lin = linearity if linearity is not None else label_linearity(comps)[0]
        return CahvoreCamera(**base, E=comps["E"], linearity=lin)
    return CahvorCamera(**base)


#: CAHVORE linearity when a label gives no type T / parameter P (MSL labels list C..E only).  0.37 is the
#: general-type parameter of the MER Hazcam labels (T = 3, P = 0.37); with it the MSL rear Hazcam B label's
#: horizontal field is 125.4 deg, the instrument's 124 deg (with L = 1 it would be 98 deg, with L = 0 133 deg)
NO_TYPE_LINEARITY = 0.37


def label_linearity(comps: dict) -> tuple[float, str]:
    """(linearity, where it came from) of a label's CAHVORE components: type T 1 perspective (L = 1), 2 fisheye
    (L = 0), 3 general (L = P); without T, :data:`NO_TYPE_LINEARITY` (stated as assumed)."""
    if "T" not in comps:
        return NO_TYPE_LINEARITY, f"assumed {NO_TYPE_LINEARITY} (the label has no T/P components; MER/MSL Hazcam value)"
    t = int(round(float(comps["T"][0])))
    if t == 1:
        return 1.0, "T = 1 (perspective)"
    if t == 2:
        return 0.0, "T = 2 (fisheye)"
    if t == 3 and "P" in comps:
        return float(comps["P"][0]), f"T = 3 (general), P = {float(comps['P'][0])}"
    raise ValueError(f"CAHVORE type T = {comps['T'][0]} (with P {comps.get('P')}): expected 1, 2, or 3 with P")


# --------------------------------------------------------- OpenCV conversion
@dataclass(frozen=True)
class ModelFit:
    """A camera fitted to another over an image grid: the fitted camera and the pixel residual (px)."""

    camera: CameraModel
    rms_px: float
    max_px: float
    n_points: int


def _image_grid(w: int, h: int, n: int = 24, margin_px: float = 0.0) -> np.ndarray:
    u = np.linspace(-0.5 + margin_px, w - 0.5 - margin_px, n)
    v = np.linspace(-0.5 + margin_px, h - 0.5 - margin_px, n)
    U, V = np.meshgrid(u, v)
    return np.column_stack([U.ravel(), V.ravel()])


def to_opencv(cam: CahvorCamera, n_grid: int = 24, terms: str = "k1k2p1p2", frame: str | None = None) -> tuple[ModelFit, np.ndarray]:
    """Fit an OpenCV pinhole (fx, fy, cx, cy, distortion ``terms`` of k1 k2 p1 p2 k3) to a CAHVOR(E) camera.

    Returns the fit (the pinhole and its residual, px, over an ``n_grid``² grid of
    the image) and ``T_frame_optical``: the pinhole's optical frame (at C, z = A)
    in the CAHVOR camera's frame.  The pinhole's ``frame`` is ``frame`` (default
    ``<frame>_optical``); add it to the tree with ``T_frame_optical``.
    """
    from scipy.optimize import least_squares

    from pipeline.geometry.frames import make_T, rot_axis_angle

    uv = _image_grid(cam.width_px, cam.height_px, n_grid)
    R0 = cam.R_frame_optical()
    rays = cam.unproject(uv) @ R0  # in the optical frame
    names = ("k1", "k2", "p1", "p2", "k3")
    use = [n in terms for n in names]

    def build(x):
        fx, fy, cx, cy = x[:4]
        dist = np.zeros(5)
        dist[np.array(use)] = x[4:4 + sum(use)]
        rv = x[4 + sum(use):]
        ang = np.linalg.norm(rv)
        Rc = rot_axis_angle(rv / ang, ang) if ang > 0 else np.eye(3)
        return PinholeCamera(cam.name, frame or f"{cam.frame}_optical", cam.width_px, cam.height_px, fx, fy, cx, cy,
                             tuple(dist), cam.bit_depth, cam.min_range_m, cam.grid, cam.default_block), Rc

    def resid(x):
        pc, Rc = build(x)
        r = rays @ Rc  # Rc: optical -> refined optical
        return (pc.project(r) - uv).ravel()

    x0 = np.concatenate([[cam.hs, cam.vs, cam.hc, cam.vc], np.zeros(sum(use)), np.zeros(3)])
    sol = least_squares(resid, x0, method="lm", x_scale="jac", xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=2000)
    pc, Rc = build(sol.x)
    e = np.linalg.norm(sol.fun.reshape(-1, 2), axis=1)
    T = make_T(R0 @ Rc, cam.C)
    return ModelFit(pc, float(np.sqrt(np.mean(e * e))), float(e.max()), len(e)), T


def from_opencv(cam: PinholeCamera, n_grid: int = 24, frame: str | None = None) -> ModelFit:
    """Fit a CAHVOR camera (C = 0, in the pinhole's optical frame) to an OpenCV pinhole camera.

    CAHV takes fx, fy, cx, cy exactly; O (2 tilts) and R (r1, r2; r0 = 0) are fitted with
    H and V over a grid.  Tangential and k3 terms are not CAHVOR terms: the residual says how much they cost.
    """
    from scipy.optimize import least_squares

    uv = _image_grid(cam.width_px, cam.height_px, n_grid)
    P = cam.unproject(uv)
    A = np.array([0.0, 0.0, 1.0])
    k1, k2 = cam.distortion[:2]

    def build(x):
        fx, fy, cx, cy, ox, oy, r1, r2 = x
        O = _unit(np.array([ox, oy, 1.0]))
        H = np.array([fx, 0.0, cx])
        V = np.array([0.0, fy, cy])
        return CahvorCamera(cam.name, frame or cam.frame, cam.width_px, cam.height_px, np.zeros(3), A, H, V, O,
                            np.array([0.0, r1, r2]), cam.bit_depth, cam.min_range_m, cam.grid, cam.default_block)

    def resid(x):
        return (build(x).project(P) - uv).ravel()

    x0 = np.array([cam.fx_px, cam.fy_px, cam.cx_px, cam.cy_px, 0.0, 0.0, k1, k2])
    sol = least_squares(resid, x0, method="lm", x_scale="jac", xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=2000)
    e = np.linalg.norm(sol.fun.reshape(-1, 2), axis=1)
    return ModelFit(build(sol.x), float(np.sqrt(np.mean(e * e))), float(e.max()), len(e))


def at_temperature(cam: CahvorCamera, thermal, temperature_degc: float) -> CahvorCamera:
    """The camera at a CCD temperature under a linear thermal model (:class:`pipeline.rover.config.ThermalSpec`)."""
    dt = float(temperature_degc) - thermal.reference_degc
    return replace(cam, C=cam.C + dt * np.asarray(thermal.dc_m_per_degc), H=cam.H + dt * np.asarray(thermal.dh_px_per_degc),
                   V=cam.V + dt * np.asarray(thermal.dv_px_per_degc))
