"""The ray-casting scene of a synthetic terrain (open3d RaycastingScene), in site NED metres."""

from __future__ import annotations

from functools import cached_property

import numpy as np
import open3d as o3d

from .terrain import SyntheticTerrain


class Scene:
    """Ground heightfield + rocks + far field as one triangle soup; per-triangle material lookups.

    Triangle ids: ground raster first, then the rocks, then the far field (``far_tri0`` on).
    """

    def __init__(self, terrain: SyntheticTerrain):
        self.terrain = terrain
        V, T = terrain.ground_mesh
        verts = [V]
        tris = [T.astype(np.int64)]
        rock_of = [np.full(T.shape[0], -1, dtype=np.int32)]
        off = V.shape[0]
        for i, r in enumerate(terrain.rocks):
            verts.append(r.vertices.astype(np.float32))
            tris.append(r.triangles + off)
            rock_of.append(np.full(r.triangles.shape[0], i, dtype=np.int32))
            off += r.vertices.shape[0]
        self.far_tri0 = sum(t.shape[0] for t in tris)
        if terrain.far_mesh is not None:
            Vf, Tf = terrain.far_mesh
            verts.append(Vf)
            tris.append(Tf.astype(np.int64) + off)
            rock_of.append(np.full(Tf.shape[0], -1, dtype=np.int32))
        self.n_ground_tris = T.shape[0]
        self.rock_of_tri = np.concatenate(rock_of)
        self.rock_albedo = np.array([r.albedo for r in terrain.rocks] + [0.0], dtype=np.float32)
        mesh = o3d.t.geometry.TriangleMesh()
        mesh.vertex.positions = o3d.core.Tensor(np.concatenate(verts).astype(np.float32))
        mesh.triangle.indices = o3d.core.Tensor(np.concatenate(tris).astype(np.uint32))
        self._scene = o3d.t.geometry.RaycastingScene()
        self._scene.add_triangles(mesh)
        self._shadow_cache: dict[tuple, np.ndarray] = {}

    def cast(self, origins: np.ndarray, dirs: np.ndarray, chunk: int = 1 << 22):
        """Cast rays (site NED); returns t_hit (N,) [inf on miss], triangle id (N,), unit normal (N, 3)."""
        n = dirs.shape[0]
        origins = np.broadcast_to(np.asarray(origins, np.float32), (n, 3))
        t = np.empty(n, np.float32)
        pid = np.empty(n, np.int64)
        nrm = np.empty((n, 3), np.float32)
        for k in range(0, n, chunk):
            rays = np.concatenate([origins[k:k + chunk], dirs[k:k + chunk].astype(np.float32)], axis=1)
            ans = self._scene.cast_rays(o3d.core.Tensor(np.ascontiguousarray(rays)))
            t[k:k + chunk] = ans["t_hit"].numpy()
            pid[k:k + chunk] = ans["primitive_ids"].numpy().astype(np.int64)
            nrm[k:k + chunk] = ans["primitive_normals"].numpy()
        pid[~np.isfinite(t)] = -1
        return t, pid, nrm

    def occluded(self, origins: np.ndarray, dirs: np.ndarray, t_max: float | np.ndarray = np.inf) -> np.ndarray:
        """True where a ray from ``origins`` along ``dirs`` hits something before ``t_max``."""
        t, _, _ = self.cast(origins, dirs)
        return t < np.asarray(t_max)

    def ground_shadow(self, sun_dir_ned: np.ndarray) -> np.ndarray:
        """Sun visibility (1 lit, 0 shadow) at every ground grid node, for a unit sun direction."""
        key = tuple(np.round(sun_dir_ned, 9))
        if key not in self._shadow_cache:
            tr = self.terrain
            V, _ = tr.ground_mesh
            o = V + np.float32(0.003) * np.array([0, 0, -1], np.float32)
            d = np.broadcast_to(np.asarray(sun_dir_ned, np.float32), o.shape)
            t, _, _ = self.cast(o, np.ascontiguousarray(d))
            self._shadow_cache[key] = (~np.isfinite(t)).astype(np.float32).reshape(tr.h.shape)
        return self._shadow_cache[key]

    @cached_property
    def _vertical_cast(self):
        """Rays straight down through every ground grid node: (t_hit, triangle id, top height), cast once."""
        V, _ = self.terrain.ground_mesh
        top = float(-V[:, 2].min()) + 5.0
        o = V.copy()
        o[:, 2] = -top
        d = np.zeros_like(o)
        d[:, 2] = 1.0
        t, pid, _ = self.cast(o, d)
        return t, pid, top

    def truth_dem(self) -> np.ndarray:
        """Top-surface height up (m) at every grid node (ground and rocks), by vertical rays."""
        t, _, top = self._vertical_cast
        h = top - t
        return np.where(np.isfinite(h), h, np.nan).astype(np.float32).reshape(self.terrain.h.shape)

    def truth_albedo(self, dem: np.ndarray | None = None) -> np.ndarray:
        """Albedo of the top surface at every grid node (rock albedo where a rock is on top)."""
        alb = self.terrain.albedo_ground.copy()
        _, pid, _ = self._vertical_cast
        rock = np.where(pid >= 0, self.rock_of_tri[np.maximum(pid, 0)], -1).reshape(alb.shape)
        alb[rock >= 0] = self.rock_albedo[rock[rock >= 0]]
        return alb
