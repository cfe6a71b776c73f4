"""Fitting rover-config geometry to observations (SPEC §12, §13): one module, two kinds of observation.

* :class:`PixelObservation` — the measured pixel of a known point seen by a
  camera of the tree at given mast angles (calibration refinement).  The point
  is given in ``rover``, or in another tree frame at other mast angles (a
  point measured by the navcams of a pair): then it moves with that frame's
  chain when the parameters change.
* :class:`PoseObservation` — a measured pose of a tree frame in another tree
  frame at given mast angles (the camera poses of flight image labels).

The unknowns are entries of the config (:class:`Param`: a frame's ``xyz_m`` or
``rpy_deg`` component, or its joint's ``zero_offset_deg``), chosen by the
caller; :func:`survey_params` picks the survey set of any rover (mast mount and
pan-axis tilt, tilt-axis non-orthogonality, joint zero offsets, camera mounting
rotation; lever arms only on request).  :func:`fit` solves robust least squares
(scipy ``least_squares``, soft-L1 by default) with a weak prior on every
parameter, reports the parameter covariance, the singular values of the
data Jacobian (columns scaled by the prior σ), the parameters the data cannot
see (held at their prior and refitted without them), residuals before and after
and on a held-back validation set.  Angles in degrees, lengths in metres at
this API; mast angles are the rover model's ``yaw_deg`` (pan) / ``pitch_deg`` (tilt).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, Sequence

import numpy as np
from scipy.spatial.transform import Rotation

from pipeline.rover.config import RoverConfig
from pipeline.rover.model import RoverModel

ParamKey = Literal["xyz_m", "rpy_deg", "zero_offset_deg"]


@dataclass(frozen=True)
class Param:
    """One config entry to fit, with the prior σ in its unit (m or deg)."""

    frame: str
    key: ParamKey
    index: int = 0
    prior_sigma: float = 0.5
    group: str = ""

    @property
    def name(self) -> str:
        if self.key == "zero_offset_deg":
            return f"frames.{self.frame}.joint.zero_offset_deg"
        return f"frames.{self.frame}.{self.key}[{self.index}]"


@dataclass(frozen=True)
class PixelObservation:
    """Camera ``camera`` at mast angles (deg) sees the point ``point_m`` at pixel ``uv_px`` (σ ``sigma_px``).

    ``point_m`` is in ``point_frame`` at the mast angles ``point_yaw_deg`` / ``point_pitch_deg``
    (``rover``, the default, does not move with the mast: the angles are unused).
    """

    camera: str
    yaw_deg: float
    pitch_deg: float
    point_m: tuple[float, float, float]
    uv_px: tuple[float, float]
    sigma_px: float = 0.5
    id: str = ""
    point_frame: str = "rover"
    point_yaw_deg: float = 0.0
    point_pitch_deg: float = 0.0


@dataclass(frozen=True)
class PoseObservation:
    """Measured ``T_reference_frame`` (4x4, m) at mast angles, with position and rotation σ."""

    frame: str
    reference: str
    yaw_deg: float
    pitch_deg: float
    T_reference_frame: np.ndarray
    sigma_m: float = 1e-4
    sigma_deg: float = 1e-3
    id: str = ""


Observation = PixelObservation | PoseObservation


# ------------------------------------------------------------ parameters
def _perp_rpy(axis) -> list[int]:
    """rpy indices that tilt a joint axis (the component about the axis itself trades with the zero offset)."""
    a = np.abs(np.asarray(axis, float))
    k = int(np.argmax(a))
    return [i for i in range(3) if i != k] if a[k] > 0.999 else [0, 1, 2]


def survey_params(model: RoverModel, cameras: Sequence[str] | None = None, mount_frames: Sequence[str] | None = None,
                  lever_arms: bool = False, rot_sigma_deg: float = 0.5, offset_sigma_deg: float = 1.0,
                  lever_sigma_m: float = 0.02,
                  groups: Sequence[str] = ("mount", "pan_axis", "tilt_axis", "zero_offsets", "camera_rotation")) -> list[Param]:
    """The survey parameters of any rover config.

    * ``mount``: rpy of ``mount_frames`` (default: the first frame below ``rover`` on the way to the pan joint,
      unless that is the pan frame itself).
    * ``pan_axis`` / ``tilt_axis``: the rpy terms of the joint frames that tilt the joint axis.
    * ``zero_offsets``: both joints' ``zero_offset_deg``.
    * ``camera_rotation``: rpy of each camera's own frame (``cameras``, default the aim camera).
    * ``lever_arms`` (off by default): ``xyz_m`` of the pan, tilt and camera frames.
    """
    pan, tilt = model.pan_frame, model.tilt_frame
    out: list[Param] = []
    if "mount" in groups:
        if mount_frames is None:
            ch = model.chain(pan)
            mount_frames = [ch[0]] if len(ch) > 1 else []
        for f in mount_frames:
            out += [Param(f, "rpy_deg", i, rot_sigma_deg, "mount") for i in range(3)]
    for g, f in (("pan_axis", pan), ("tilt_axis", tilt)):
        if g in groups:
            out += [Param(f, "rpy_deg", i, rot_sigma_deg, g) for i in _perp_rpy(model.config.frames[f].joint.axis)]
    if "zero_offsets" in groups:
        out += [Param(pan, "zero_offset_deg", 0, offset_sigma_deg, "zero_offsets"),
                Param(tilt, "zero_offset_deg", 0, offset_sigma_deg, "zero_offsets")]
    cams = list(cameras) if cameras is not None else ([model.config.aim_camera] if model.config.aim_camera else [])
    cam_frames = [model.config.cameras[c].frame for c in cams]
    if "camera_rotation" in groups:
        for f in cam_frames:
            out += [Param(f, "rpy_deg", i, rot_sigma_deg, "camera_rotation") for i in range(3)]
    if lever_arms:
        for f in [pan, tilt, *cam_frames]:
            out += [Param(f, "xyz_m", i, lever_sigma_m, "lever_arms") for i in range(3)]
    return out


def param_values(config: RoverConfig, params: Sequence[Param]) -> np.ndarray:
    vals = []
    for p in params:
        spec = config.frames[p.frame]
        vals.append(spec.joint.zero_offset_deg if p.key == "zero_offset_deg" else getattr(spec, p.key)[p.index])
    return np.array(vals, dtype=float)


def with_values(config: RoverConfig | dict, params: Sequence[Param], values) -> RoverConfig | dict:
    """A copy of ``config`` with the parameters set to ``values`` (the input is not modified).

    ``config`` is a :class:`RoverConfig`, or a config as its file holds it (a dict, e.g. a YAML file's): then
    only the entries set change, every other one stays as written (a vector the file omits starts at zeros,
    a missing ``joint`` block is added)."""
    raw = isinstance(config, dict)
    frames = dict(config["frames"] if raw else config.frames)
    for p, v in zip(params, values):
        spec = frames[p.frame]
        if p.key == "zero_offset_deg":
            joint = (spec.get("joint") or {}) if raw else spec.joint
            update = {"joint": {**joint, "zero_offset_deg": float(v)} if raw else
                      joint.model_copy(update={"zero_offset_deg": float(v)})}
        else:
            t = list(spec.get(p.key, (0.0, 0.0, 0.0)) if raw else getattr(spec, p.key))
            t[p.index] = float(v)
            update = {p.key: t if raw else tuple(t)}
        frames[p.frame] = {**spec, **update} if raw else spec.model_copy(update=update)
    return {**config, "frames": frames} if raw else config.model_copy(update={"frames": frames})


# ---------------------------------------------------------- residuals
def _points_rover(model: RoverModel, obs: Sequence[PixelObservation]) -> np.ndarray:
    """The observations' points in ``rover`` (N, 3), each through its ``point_frame`` at its angles."""
    out = np.array([o.point_m for o in obs], dtype=float).reshape(-1, 3)
    by_frame: dict[str, list[int]] = {}
    for k, o in enumerate(obs):
        if o.point_frame != "rover":
            by_frame.setdefault(o.point_frame, []).append(k)
    for f, idx in by_frame.items():
        T = model.T_rover_batch(f, [obs[k].point_yaw_deg for k in idx], [obs[k].point_pitch_deg for k in idx])
        out[idx] = np.einsum("nij,nj->ni", T[:, :3, :3], out[idx]) + T[:, :3, 3]
    return out


def _residual_blocks(model: RoverModel, obs: Sequence[Observation], cameras: dict) -> list[np.ndarray]:
    """Normalised residuals per observation (pixel: 2, pose: 6), grouped for speed."""
    out: list[np.ndarray | None] = [None] * len(obs)
    pix = [i for i, o in enumerate(obs) if isinstance(o, PixelObservation)]
    pose = [i for i, o in enumerate(obs) if isinstance(o, PoseObservation)]
    by_cam: dict[str, list[int]] = {}
    for i in pix:
        by_cam.setdefault(obs[i].camera, []).append(i)
    for cname, idx in by_cam.items():
        cam = cameras[cname]
        y = np.array([obs[i].yaw_deg for i in idx])
        p = np.array([obs[i].pitch_deg for i in idx])
        T = model.T_rover_batch(cam.frame, y, p)
        P = _points_rover(model, [obs[i] for i in idx]) - T[:, :3, 3]
        pc = np.einsum("nji,nj->ni", T[:, :3, :3], P)
        r = (cam.project(pc) - np.array([obs[i].uv_px for i in idx])) / np.array([obs[i].sigma_px for i in idx])[:, None]
        for k, i in enumerate(idx):
            out[i] = r[k]
    groups: dict[tuple[str, str], list[int]] = {}
    for i in pose:
        groups.setdefault((obs[i].frame, obs[i].reference), []).append(i)
    for (f, ref), idx in groups.items():
        y = np.array([obs[i].yaw_deg for i in idx])
        p = np.array([obs[i].pitch_deg for i in idx])
        Tf = model.T_rover_batch(f, y, p)
        Tr = model.T_rover_batch(ref, y, p)
        R = np.einsum("nji,njk->nik", Tr[:, :3, :3], Tf[:, :3, :3])
        t = np.einsum("nji,nj->ni", Tr[:, :3, :3], Tf[:, :3, 3] - Tr[:, :3, 3])
        Tobs = np.array([obs[i].T_reference_frame for i in idx])
        dt = (t - Tobs[:, :3, 3]) / np.array([obs[i].sigma_m for i in idx])[:, None]
        dR = np.einsum("nji,njk->nik", Tobs[:, :3, :3], R)  # R_obs^T R_pred
        rv = np.rad2deg(Rotation.from_matrix(dR).as_rotvec()) / np.array([obs[i].sigma_deg for i in idx])[:, None]
        for k, i in enumerate(idx):
            out[i] = np.concatenate([dt[k], rv[k]])
    return out  # type: ignore[return-value]


@dataclass
class ResidualSummary:
    """Per-observation residuals in physical units (pixel: px; pose: m and deg)."""

    pixel_px: np.ndarray  # (n_pix,) |du, dv|
    position_m: np.ndarray  # (n_pose,) |dt|
    rotation_deg: np.ndarray  # (n_pose,) angle of R_obs^T R_pred

    @staticmethod
    def _rms(a):
        return float(np.sqrt(np.mean(a * a))) if len(a) else float("nan")

    @property
    def pixel_rms_px(self) -> float:
        return self._rms(self.pixel_px)

    @property
    def position_rms_m(self) -> float:
        return self._rms(self.position_m)

    @property
    def rotation_rms_deg(self) -> float:
        return self._rms(self.rotation_deg)

    def as_dict(self) -> dict:
        d = {}
        if len(self.pixel_px):
            d.update(pixel_rms_px=self.pixel_rms_px, pixel_max_px=float(self.pixel_px.max()), n_pixel=len(self.pixel_px))
        if len(self.position_m):
            d.update(position_rms_m=self.position_rms_m, position_max_m=float(self.position_m.max()),
                     rotation_rms_deg=self.rotation_rms_deg, rotation_max_deg=float(self.rotation_deg.max()),
                     n_pose=len(self.position_m))
        return d


def residuals(model: RoverModel, obs: Sequence[Observation]) -> ResidualSummary:
    """Residuals of the observations under ``model``, in px / m / deg."""
    cams = {o.camera: model.camera(o.camera) for o in obs if isinstance(o, PixelObservation)}
    blocks = _residual_blocks(model, obs, cams)
    pix, pos, rot = [], [], []
    for o, b in zip(obs, blocks):
        if isinstance(o, PixelObservation):
            pix.append(np.linalg.norm(b) * o.sigma_px)
        else:
            pos.append(np.linalg.norm(b[:3]) * o.sigma_m)
            rot.append(np.linalg.norm(b[3:]) * o.sigma_deg)
    return ResidualSummary(np.array(pix), np.array(pos), np.array(rot))


# ---------------------------------------------------------------- the fit
@dataclass
class FitResult:
    """What :func:`fit` found: values with σ, covariance, observability and residuals."""

    params: list[Param]  # the fitted ones
    held: list[Param]  # unobservable: held at their prior value
    prior: np.ndarray  # prior values of ``params``
    values: np.ndarray
    sigma: np.ndarray
    covariance: np.ndarray
    singular_values: np.ndarray  # of the data Jacobian, columns scaled by the prior σ (all candidate params)
    weak_directions: list[dict[str, float]]  # for small singular values: the parameter combination
    posterior_ratio: dict[str, float]  # posterior σ / prior σ per candidate parameter (≈1: data blind to it)
    config: RoverConfig
    before: ResidualSummary
    after: ResidualSummary
    validation_before: ResidualSummary | None
    validation_after: ResidualSummary | None
    variance_factor: float
    n_obs: int
    success: bool
    message: str = ""
    extra: dict = field(default_factory=dict)

    def table(self) -> list[dict]:
        rows = [{"name": p.name, "group": p.group, "prior": float(x0), "value": float(v), "sigma": float(s),
                 "held": False} for p, x0, v, s in zip(self.params, self.prior, self.values, self.sigma)]
        rows += [{"name": p.name, "group": p.group, "prior": None, "value": None, "sigma": p.prior_sigma, "held": True}
                 for p in self.held]
        return rows


def _stack(blocks) -> np.ndarray:
    return np.concatenate(blocks) if blocks else np.zeros(0)


def fit(model: RoverModel, params: Sequence[Param], observations: Sequence[Observation],
        validation: Sequence[Observation] = (), loss: str = "soft_l1", f_scale: float = 3.0,
        weak_singular_value: float = 1.0, max_nfev: int = 200, variance_floor: float | None = None) -> FitResult:
    """Robust least squares of ``params`` to ``observations``; see the module doc.

    The covariance is scaled by the variance factor of unit weight (robust for a robust loss);
    ``variance_floor`` (e.g. 1) keeps it from shrinking below that when the observations' sigmas are
    to be trusted as a floor (few observations fit almost exactly).

    A direction of parameter space is *unobservable* when the data Jacobian (in
    prior-σ units) has a singular value below ``weak_singular_value`` along it:
    the data constrain it less than the prior.  For each such direction the
    parameter that dominates it is held at its prior value, and the rest refitted.
    """
    from scipy.optimize import least_squares  # here: most runs never fit (a CLI start stays quick)

    params = list(params)
    if not observations:
        raise ValueError("no observations to fit")
    cams = {o.camera: model.camera(o.camera) for o in [*observations, *validation] if isinstance(o, PixelObservation)}
    base = model.config

    def run(ps: list[Param]):
        x0 = param_values(base, ps)
        sig = np.array([p.prior_sigma for p in ps])

        def f(x):
            m = RoverModel(with_values(base, ps, x))
            return np.concatenate([_stack(_residual_blocks(m, observations, cams)), (x - x0) / sig])

        sol = least_squares(f, x0, x_scale=sig, loss=loss, f_scale=f_scale, method="trf", max_nfev=max_nfev,
                            diff_step=1e-7 / np.maximum(np.abs(x0), 1.0) * 10)
        return x0, sig, sol

    # pass 1: everything, to see what the data can see
    x0, sig, sol = run(params)
    n_data = sol.fun.size - len(params)
    J = sol.jac
    Jd = J[:n_data] * sig[None]  # data Jacobian in prior-σ units
    _, s_data, Vt = np.linalg.svd(Jd, full_matrices=True)
    s_all = np.zeros(len(params))  # fewer data rows than parameters: the rest of the space is unseen (0)
    s_all[: s_data.size] = s_data
    info = Jd.T @ Jd + np.eye(len(params))  # prior information is identity in these units
    post = np.sqrt(np.diag(np.linalg.inv(info)))
    ratio = {p.name: float(r) for p, r in zip(params, post)}
    # a direction the data constrain less than the prior (singular value < weak_singular_value, prior-σ units) is
    # unobservable: hold the parameter that dominates it (one per direction) at its prior, refit the rest
    weak, held_idx = [], []
    for s, v in sorted(zip(s_all, Vt), key=lambda t: t[0]):
        if s >= weak_singular_value:
            break
        top = np.argsort(-np.abs(v))
        weak.append({"singular_value": float(s), **{params[k].name: float(v[k]) for k in top[:4] if abs(v[k]) > 0.1}})
        k = next((int(k) for k in top if int(k) not in held_idx), None)
        if k is not None:
            held_idx.append(k)
    held = [params[k] for k in held_idx]
    keep = [p for k, p in enumerate(params) if k not in held_idx]
    if held:
        x0, sig, sol = run(keep)
    fitted = with_values(base, keep, sol.x)
    m_after = RoverModel(fitted)
    n_res = sol.fun.size
    dof = max(n_res - len(keep), 1)
    # variance factor of unit weight: robust (MAD) for a robust loss, so one outlier does not inflate every σ
    r_data = sol.fun[: n_res - len(keep)]
    if loss == "linear":
        vf = float(np.sum(r_data ** 2) / dof)
    else:
        vf = float((1.4826 * np.median(np.abs(r_data - np.median(r_data)))) ** 2)
    if variance_floor is not None:
        vf = max(vf, variance_floor)
    Js = sol.jac
    try:
        cov = np.linalg.inv(Js.T @ Js) * max(vf, 1e-300)
    except np.linalg.LinAlgError:
        cov = np.full((len(keep), len(keep)), np.nan)
    return FitResult(
        params=keep, held=held, prior=x0, values=sol.x, sigma=np.sqrt(np.diag(cov)), covariance=cov,
        singular_values=s_all, weak_directions=weak, posterior_ratio=ratio, config=fitted,
        before=residuals(model, observations), after=residuals(m_after, observations),
        validation_before=residuals(model, validation) if validation else None,
        validation_after=residuals(m_after, validation) if validation else None,
        variance_factor=vf, n_obs=len(observations), success=bool(sol.success), message=str(sol.message))


# ------------------------------------------------------- propagation
def pixel_jacobian(model: RoverModel, params: Sequence[Param], camera: str, p_rover, yaw_deg: float, pitch_deg: float,
                   step_deg: float = 1e-3, step_m: float = 1e-5) -> np.ndarray:
    """d(u, v)/d(params) (2, n): px per degree (angles) or per metre (lever arms), central differences.

    ``p_rover`` (m) is held fixed in ``rover``; the camera at mast angles ``yaw_deg``/``pitch_deg``.
    """
    params = list(params)
    x0 = param_values(model.config, params)
    p = np.asarray(p_rover, float).reshape(1, 3)
    J = np.zeros((2, len(params)))

    def uv(cfg):
        m = RoverModel(cfg)
        cam = m.camera(camera)
        T = m.T_rover(cam.frame, yaw_deg, pitch_deg)
        return cam.project((p - T[:3, 3]) @ T[:3, :3])[0]

    for k, prm in enumerate(params):
        h = step_m if prm.key == "xyz_m" else step_deg
        xp, xm = x0.copy(), x0.copy()
        xp[k] += h
        xm[k] -= h
        J[:, k] = (uv(with_values(model.config, params, xp)) - uv(with_values(model.config, params, xm))) / (2 * h)
    return J
