"""The merged stereo cloud: voxel means, (optional) outlier removal (open3d tensor API), PLY I/O.

One convention for the cloud and the DEM: **x east, y north, z up, metres of
the site frame** (the DEM's GeoTIFF axes; site NED (n, e, d) is (y, x, -z)).
Every point carries ``sigma_z`` (m), its expected stereo error z^2 sigma_d / (f B),
written to the PLY as a float scalar field next to the grey value (as
red = green = blue), so that CloudCompare and other viewers show it.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import open3d as o3d

PLY_COMMENT = ("mastaim stereo cloud; axes x east, y north, z up (m) of site frame {frame}; "
               "sigma_z: expected height error (m); grey as red = green = blue")


@dataclass
class Cloud:
    """Points in the site frame with DEM axes: ``xyz`` (N, 3) float32 east, north, up (m)."""

    xyz: np.ndarray
    grey: np.ndarray  # (N,) uint8
    sigma_z: np.ndarray  # (N,) float32 (m)

    @classmethod
    def from_ned(cls, ned: np.ndarray, grey: np.ndarray, sigma_z: np.ndarray) -> "Cloud":
        xyz = np.column_stack([ned[:, 1], ned[:, 0], -ned[:, 2]]).astype(np.float32)
        return cls(xyz, grey.astype(np.uint8), sigma_z.astype(np.float32))

    def __len__(self) -> int:
        return int(self.xyz.shape[0])

    def select(self, m: np.ndarray) -> "Cloud":
        return Cloud(self.xyz[m], self.grey[m], self.sigma_z[m])

    def tensor(self) -> o3d.t.geometry.PointCloud:
        import open3d as o3d

        pc = o3d.t.geometry.PointCloud(o3d.core.Tensor(np.ascontiguousarray(self.xyz)))
        pc.point.colors = o3d.core.Tensor(np.ascontiguousarray(np.repeat(self.grey[:, None], 3, axis=1)))
        pc.point.sigma_z = o3d.core.Tensor(np.ascontiguousarray(self.sigma_z[:, None]))
        return pc

    @classmethod
    def of_tensor(cls, pc: o3d.t.geometry.PointCloud) -> "Cloud":
        col = pc.point.colors.numpy()
        grey = col[:, 0] if col.dtype == np.uint8 else np.clip(np.rint(col[:, 0]), 0, 255).astype(np.uint8)
        return cls(pc.point.positions.numpy().astype(np.float32), np.ascontiguousarray(grey),
                   pc.point.sigma_z.numpy().reshape(-1).astype(np.float32))


def voxel_mean(cloud: Cloud, voxel_m: float) -> Cloud:
    """Voxel means of positions, grey and sigma_z: one point per occupied voxel floor(xyz / voxel_m) of the
    site grid, in voxel order.

    The voxels and means of open3d's ``voxel_down_sample(reduction="mean")`` (a test pins them to it),
    by one sort of the voxel keys and sums per voxel instead of its hash map: ``bench_terrain.py`` prints
    the cloud stage's seconds (2.7 -> 1.1 s on the sample, 5.3 -> 1.8 s on dunes, 2026-12-22)."""
    if len(cloud) == 0:
        return cloud
    q = np.floor(cloud.xyz / np.float32(voxel_m)).astype(np.int64)
    q -= q.min(axis=0)
    span = q.max(axis=0) + 1
    key = (q[:, 0] * span[1] + q[:, 1]) * span[2] + q[:, 2]
    _, inv, cnt = np.unique(key, return_inverse=True, return_counts=True)

    def mean(a: np.ndarray) -> np.ndarray:
        return np.bincount(inv, weights=a, minlength=len(cnt)) / cnt

    xyz = np.column_stack([mean(cloud.xyz[:, k]) for k in range(3)]).astype(np.float32)
    grey = np.clip(np.rint(mean(cloud.grey.astype(np.float64))), 0, 255).astype(np.uint8)
    return Cloud(xyz, grey, mean(cloud.sigma_z).astype(np.float32))


def remove_outliers(v: Cloud, neighbors: int, std_ratio: float, sigma_bands: tuple[float, ...] = ()) -> tuple[Cloud, dict]:
    """open3d statistical outlier removal (``neighbors`` 0: none); returns (cloud, figures).

    The point density falls with range, and SOR judges each point against the global
    distribution of neighbour distances, so it would strip the sparse far field.  With
    ``sigma_bands`` (edges in expected sigma, i.e. in range) SOR runs per band, each
    band seeing its neighbours in a 20 % margin beyond its edges.
    """
    import open3d as o3d

    if neighbors <= 0:
        return v, {"points_in": len(v), "points_out": len(v)}
    s = v.sigma_z
    keep = np.zeros(len(v), bool)
    edges = [0.0, *sorted(sigma_bands), np.inf]
    for lo, hi in zip(edges[:-1], edges[1:]):
        own = (s >= lo) & (s < hi)
        if not own.any():
            continue
        idx = np.flatnonzero((s >= lo / 1.2) & (s < hi * 1.2))
        if idx.size <= neighbors:
            keep[own] = True
            continue
        pc = o3d.t.geometry.PointCloud(o3d.core.Tensor(np.ascontiguousarray(v.xyz[idx])))
        _, mask = pc.remove_statistical_outliers(nb_neighbors=neighbors, std_ratio=std_ratio)
        m = mask.numpy().astype(bool)
        sel = own[idx]
        keep[idx[sel]] = m[sel]
    return v.select(keep), {"points_in": len(v), "points_out": int(keep.sum())}


def clean_cloud(cloud: Cloud, voxel_m: float, neighbors: int, std_ratio: float,
                sigma_bands: tuple[float, ...] = ()) -> tuple[Cloud, dict]:
    """Voxel means, then (``neighbors`` > 0) statistical outlier removal; returns (cloud, figures)."""
    v = voxel_mean(cloud, voxel_m)
    out, fig = remove_outliers(v, neighbors, std_ratio, sigma_bands)
    return out, {"points_in": len(cloud), "voxels": len(v), "points_out": fig["points_out"]}


def write_ply(path: str | Path, cloud: Cloud, frame: str = "site") -> None:
    """Binary PLY through open3d's tensor I/O: x, y, z (east, north, up), red, green, blue, sigma_z.

    open3d writes its own header comment; the file's header then gets ours (axes, units,
    frame) in its place, the body copied in the kernel.
    """
    import open3d as o3d

    path = Path(path)
    tmp = path.with_name(f".{path.name}.o3d.ply")
    if not o3d.t.io.write_point_cloud(str(tmp), cloud.tensor(), write_ascii=False):
        raise OSError(f"open3d could not write {tmp}")
    comment = "comment " + PLY_COMMENT.format(frame=frame).replace("\n", " ") + "\n"
    with open(tmp, "rb") as src:
        head = src.read(4096)
        end = head.index(b"end_header\n") + len(b"end_header\n")
        lines = [ln for ln in head[:end].decode("ascii").splitlines(keepends=True) if not ln.startswith("comment")]
        lines.insert(2, comment)
        size = os.fstat(src.fileno()).st_size
        part = path.with_name(f".{path.name}.part")
        with open(part, "wb") as dst:
            dst.write("".join(lines).encode("ascii"))
            dst.flush()
            off, todo = end, size - end
            while todo > 0:
                n = os.copy_file_range(src.fileno(), dst.fileno(), todo, off)
                if n == 0:
                    break
                off += n
                todo -= n
    os.replace(part, path)
    tmp.unlink()


def read_ply(path: str | Path) -> Cloud:
    """Read a cloud written by :func:`write_ply` (open3d tensor I/O)."""
    import open3d as o3d

    pc = o3d.t.io.read_point_cloud(str(path))
    if "sigma_z" not in pc.point or "colors" not in pc.point:
        from pipeline.errors import BadInput

        raise BadInput("the point cloud has no sigma_z or colour fields", file=str(path))
    return Cloud.of_tensor(pc)
