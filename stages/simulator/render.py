"""Render camera images of a scene: Lambertian shading, cast shadows, sensor noise, quantisation.

Rays come from the camera model itself (``PinholeCamera.unproject`` of every
pixel centre), so lens distortion is exactly the planning model's.  Image
values are DN of ``bit_depth`` bits (uint8 for 8 bit, uint16 otherwise).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from pipeline.camera import PinholeCamera

from .scene import Scene


@dataclass(frozen=True)
class Lighting:
    """Sun direction (unit, site NED, pointing *toward* the sun) and irradiance split."""

    sun_dir_ned: tuple[float, float, float]
    sun: float = 1.0
    ambient: float = 0.22
    sky: float = 0.10

    @classmethod
    def from_az_el(cls, azimuth_deg: float, elevation_deg: float, **kw) -> "Lighting":
        a, e = np.deg2rad([azimuth_deg, elevation_deg])
        return cls((float(np.cos(e) * np.cos(a)), float(np.cos(e) * np.sin(a)), float(-np.sin(e))), **kw)


@dataclass(frozen=True)
class Sensor:
    """Linear sensor: exposure puts flat lit regolith at ``mid_level`` of full scale."""

    full_well_e: float = 20000.0
    read_noise_e: float = 12.0
    mid_level: float = 0.42


@lru_cache(maxsize=8)
def _pixel_rays(cam: PinholeCamera, step: int = 1) -> np.ndarray:
    u, v = np.meshgrid(np.arange(0, cam.width_px, step, dtype=float), np.arange(0, cam.height_px, step, dtype=float))
    return cam.unproject(np.column_stack([u.ravel(), v.ravel()])).astype(np.float32)


def radiance(scene: Scene, cam: PinholeCamera, T_site_cam: np.ndarray, light: Lighting, step: int = 1):
    """Scene radiance (arbitrary linear units) per pixel, plus t_hit; shape (H, W)."""
    tr = scene.terrain
    rays_cam = _pixel_rays(cam, step)
    R = T_site_cam[:3, :3].astype(np.float32)
    o = T_site_cam[:3, 3].astype(np.float32)
    d = rays_cam @ R.T
    t, pid, nrm = scene.cast(o, d)
    hit = np.isfinite(t)
    L = np.full(t.shape, light.sky, np.float32)
    idx = np.flatnonzero(hit)
    P = o + d[idx] * t[idx, None]
    n = nrm[idx]
    dd = d[idx]
    flip = np.einsum("ij,ij->i", n, dd) > 0
    n[flip] *= -1
    s = np.asarray(light.sun_dir_ned, np.float32)
    cos_i = np.clip(n @ s, 0.0, None)
    cos_v = np.abs(np.einsum("ij,ij->i", n, dd))
    footprint = t[idx] / cam.fx_px / np.sqrt(np.maximum(cos_v, 0.1))
    rock = scene.rock_of_tri[pid[idx]]
    is_rock = rock >= 0
    ground = ~is_rock
    alb = np.empty(idx.size, np.float32)
    lit = np.ones(idx.size, np.float32)
    t1, t2 = tr.tiles
    c = tr.params.detail_contrast
    g = np.flatnonzero(ground)
    if g.size:
        gn, ge = P[g, 0], P[g, 1]
        det = 0.75 * t1.sample(gn, ge, footprint[g]) + 0.6 * t2.sample(gn, ge, footprint[g])
        alb[g] = tr.albedo_at(gn, ge) * (1.0 + c * det)
        lit[g] = tr.height_at(gn, ge, scene.ground_shadow(s))  # bilinear lookup on the grid
    rk = np.flatnonzero(is_rock)
    if rk.size:
        # rock texture: sample the tiles in a plane mixing height, so steep faces are not smeared
        rn = P[rk, 0] + 0.6 * P[rk, 2]
        re = P[rk, 1] - 0.4 * P[rk, 2]
        det = 0.9 * t1.sample(rn + 3.1, re + 1.7, footprint[rk]) + 0.5 * t2.sample(re, rn, footprint[rk])
        alb[rk] = scene.rock_albedo[rock[rk]] * (1.0 + 0.8 * c * det)
        facing = cos_i[rk] > 0
        sel = rk[facing]
        if sel.size:
            o2 = P[sel] + 0.002 * n[sel]
            lit[sel] = (~scene.occluded(o2, np.broadcast_to(s, o2.shape).copy())).astype(np.float32)
    alb = np.clip(alb, 0.005, 1.0)
    up = -n[:, 2]
    L[idx] = alb * (light.sun * cos_i * lit + light.ambient * (0.6 + 0.4 * up))
    h, w = cam.height_px // step, cam.width_px // step
    return L.reshape(h, w), t.reshape(h, w)


def expose(L: np.ndarray, bit_depth: int, light: Lighting, sensor: Sensor, rng: np.random.Generator,
           base_albedo: float = 0.22) -> np.ndarray:
    """Radiance to DN: exposure, shot and read noise, quantisation and clipping."""
    fs = 2**bit_depth - 1
    sun_el_sin = -light.sun_dir_ned[2]
    ref = base_albedo * (light.sun * sun_el_sin + light.ambient)
    e = L / ref * sensor.mid_level * sensor.full_well_e
    e = rng.poisson(np.clip(e, 0, None)).astype(np.float32) + rng.normal(0.0, sensor.read_noise_e, e.shape).astype(np.float32)
    dn = np.clip(np.rint(e / sensor.full_well_e * fs), 0, fs)
    return dn.astype(np.uint8 if bit_depth <= 8 else np.uint16)


def render_image(scene: Scene, cam: PinholeCamera, T_site_cam: np.ndarray, light: Lighting, seed: int,
                 sensor: Sensor | None = None) -> np.ndarray:
    """A full-resolution image (H, W) of ``cam`` at pose ``T_site_cam``; deterministic in ``seed``."""
    L, _ = radiance(scene, cam, T_site_cam, light)
    return expose(L, cam.bit_depth, light, sensor or Sensor(), np.random.default_rng(seed),
                  scene.terrain.params.base_albedo)
