"""Render camera images of a scene: Lambertian shading, cast shadows, sky, sensor noise, quantisation.

Rays come from the camera model itself (``PinholeCamera.unproject`` of every
pixel centre), so lens distortion is exactly the planning model's.  Rays that
miss the terrain (raster, rocks and far field) see the sky: a dark, featureless
band, slightly darker toward the zenith.  Image values are DN of ``bit_depth``
bits (uint8 for 8 bit, uint16 otherwise).  ``RenderPool`` renders many images
of one terrain on worker processes.
"""

from __future__ import annotations

import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from functools import lru_cache

import numpy as np

from pipeline.cameras.pinhole import PinholeCamera
from pipeline.run.cpu import workers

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
@lru_cache(maxsize=8)
def _pixel_rays(cam: PinholeCamera, step: int = 1) -> np.ndarray:
    """Unit rays (optical frame, float32, read-only) of every ``step``-th pixel, row-major; one Newton
    undistortion per camera and process (a third of an image's rendering), not one per image."""
    u, v = np.meshgrid(np.arange(0, cam.width_px, step, dtype=float), np.arange(0, cam.height_px, step, dtype=float))
    rays = cam.unproject(np.column_stack([u.ravel(), v.ravel()])).astype(np.float32)
    rays.flags.writeable = False
    return rays


def radiance(scene: Scene, cam: PinholeCamera, T_site_cam: np.ndarray, light: Lighting, step: int = 1):
    """Scene radiance (arbitrary linear units) per pixel, plus t_hit; shape (H, W)."""
    tr = scene.terrain
    rays_cam = _pixel_rays(cam, step)
    R = T_site_cam[:3, :3].astype(np.float32)
    o = T_site_cam[:3, 3].astype(np.float32)
    d = rays_cam @ R.T
    t, pid, nrm = scene.cast(o, d)
    hit = np.isfinite(t)
    # sky: featureless, 0.7 of light.sky at the zenith, light.sky at the horizon
    elev = np.clip(-d[:, 2], 0.0, 1.0)
    L = (light.sky * (1.0 - 0.3 * elev)).astype(np.float32)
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
    far = pid[idx] >= scene.far_tri0
    ground = ~is_rock & ~far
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
    fg = np.flatnonzero(far)
    if fg.size:
        fn, fe = P[fg, 0], P[fg, 1]
        det = 0.75 * t1.sample(fn, fe, footprint[fg]) + 0.6 * t2.sample(fn, fe, footprint[fg])
        alb[fg] = tr.albedo_far(fn, fe, footprint[fg]) * (1.0 + c * det)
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


def supersampled(cam: PinholeCamera, s: int) -> PinholeCamera:
    """The camera whose ``s`` x ``s`` pixels tile each pixel of ``cam`` (pixel centres at integers: sub-pixel
    (i, j) of pixel (u, v) is at s u + i, s v + j, its centre at u + (i + 0.5) / s - 0.5)."""
    k = (s - 1) / 2.0
    return replace(cam, width_px=cam.width_px * s, height_px=cam.height_px * s, fx_px=cam.fx_px * s,
                   fy_px=cam.fy_px * s, cx_px=cam.cx_px * s + k, cy_px=cam.cy_px * s + k)


def render_image(scene: Scene, cam: PinholeCamera, T_site_cam: np.ndarray, light: Lighting, seed: int,
                 sensor: Sensor | None = None, supersample: int = 1) -> np.ndarray:
    """A full-resolution image (H, W) of ``cam`` at pose ``T_site_cam``; deterministic in ``seed``.

    ``supersample`` s > 1: the radiance of s x s rays per pixel, averaged (the pixel's area, as optics and a
    sensor integrate it, where one ray per pixel centre aliases sub-pixel structure); s^2 times the rays."""
    if supersample > 1:
        L, _ = radiance(scene, supersampled(cam, supersample), T_site_cam, light)
        L = L.reshape(cam.height_px, supersample, cam.width_px, supersample).mean(axis=(1, 3))
    else:
        L, _ = radiance(scene, cam, T_site_cam, light)
    return expose(L, cam.bit_depth, light, sensor or Sensor(), np.random.default_rng(seed),
                  scene.terrain.params.base_albedo)


@dataclass(frozen=True)
class RenderJob:
    """One image to render: camera, pose (``T_site_cam``), lighting, noise seed."""

    cam: PinholeCamera
    T_site_cam: np.ndarray
    light: Lighting
    seed: int
    supersample: int = 1  # rays per pixel side (render_image)


_WORKER: dict = {}


def _worker_init(params_json: str) -> None:
    from pipeline.run.memory import keep_freed_memory

    keep_freed_memory()
    from .terrain import SyntheticTerrain, TerrainParams

    _WORKER["scene"] = Scene(SyntheticTerrain(TerrainParams.model_validate_json(params_json)))


def _worker_render(job: RenderJob) -> tuple[np.ndarray, float]:
    t0 = time.perf_counter()
    img = render_image(_WORKER["scene"], job.cam, job.T_site_cam, job.light, job.seed, supersample=job.supersample)
    return img, time.perf_counter() - t0


def render_workers() -> int:
    """Worker processes for rendering (``MASTAIM_RENDER_WORKERS`` overrides): the idle CPUs, at most 2
    (:func:`pipeline.run.cpu.idle_cpus`, what runs now, not the 1-minute load average); one (in-process) when
    the machine is already busy, where a second process only adds its ~15 s set-up (terrain, ray-casting
    structure) and competes for a core."""
    return workers("MASTAIM_RENDER_WORKERS")


class RenderPool:
    """Renders images of one terrain, on ``workers`` spawned processes (each builds its own Scene
    from the terrain parameters: open3d's thread pool does not survive a fork) or in-process."""

    def __init__(self, scene: Scene, workers: int | None = None):
        self.scene = scene
        self.workers = render_workers() if workers is None else workers
        self._ex = None
        if self.workers > 1:
            ctx = multiprocessing.get_context("spawn")
            self._ex = ProcessPoolExecutor(self.workers, mp_context=ctx, initializer=_worker_init,
                                           initargs=(scene.terrain.params.model_dump_json(),))
            for _ in range(self.workers):  # start the workers now: their scenes build while the caller works
                self._ex.submit(int)

    def render(self, jobs: list[RenderJob]) -> list[tuple[np.ndarray, float]]:
        """(image, seconds) per job, in order; identical to ``render_image`` in-process."""
        if self._ex is None:
            out = []
            for j in jobs:
                t0 = time.perf_counter()
                out.append((render_image(self.scene, j.cam, j.T_site_cam, j.light, j.seed, supersample=j.supersample),
                            time.perf_counter() - t0))
            return out
        return list(self._ex.map(_worker_render, jobs))

    def close(self) -> None:
        if self._ex is not None:
            self._ex.shutdown()
            self._ex = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
