"""Merging the pairs' stereo points in ``site`` and cleaning them with open3d.

Voxel averaging comes first (it also averages each point's expected sigma,
carried in the normal channel), then statistical outlier removal on the much
smaller cloud: SOR on millions of raw points would cost more than the stereo.
"""

from __future__ import annotations

import numpy as np
import open3d as o3d


def voxel_average(xyz: np.ndarray, intensity: np.ndarray, sigma: np.ndarray, voxel_m: float):
    """Average points, intensities and sigmas per voxel of ``voxel_m`` (a sort, then segment sums)."""
    q = np.floor(xyz * np.float32(1.0 / voxel_m)).astype(np.int32)
    q -= q.min(axis=0)
    span = q.max(axis=0).astype(np.int64) + 1
    key = (q[:, 0].astype(np.int64) * span[1] + q[:, 1]) * span[2] + q[:, 2]
    order = np.argsort(key)
    ks = key[order]
    starts = np.flatnonzero(np.r_[True, ks[1:] != ks[:-1]])
    cnt = np.diff(np.r_[starts, ks.size]).astype(np.float32)
    p = (np.add.reduceat(xyz[order], starts, axis=0, dtype=np.float64) / cnt[:, None]).astype(np.float32)
    i = np.add.reduceat(intensity[order], starts, dtype=np.float32) / cnt
    s = np.add.reduceat(sigma[order], starts, dtype=np.float32) / cnt
    return p, np.clip(np.rint(i), 0, 255).astype(np.uint8), s.astype(np.float32)


def clean_cloud(xyz: np.ndarray, intensity: np.ndarray, sigma: np.ndarray, voxel_m: float, neighbors: int,
                std_ratio: float, sigma_bands: tuple[float, ...] = ()) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
    """Voxel-average, then open3d statistical outlier removal; returns (xyz, intensity, sigma, figures).

    The point density falls with range, and SOR judges each point against the global
    distribution of neighbour distances, so it would strip the sparse far field.  With
    ``sigma_bands`` (edges in expected sigma, i.e. in range) SOR runs per band, each
    band seeing its neighbours in a 20 % margin beyond its edges.
    """
    p, i, s = voxel_average(xyz, intensity, sigma, voxel_m)
    keep = np.zeros(p.shape[0], bool)
    edges = [0.0, *sorted(sigma_bands), np.inf]
    for lo, hi in zip(edges[:-1], edges[1:]):
        own = (s >= lo) & (s < hi)
        if not own.any():
            continue
        ctx = (s >= lo / 1.2) & (s < hi * 1.2)
        idx = np.flatnonzero(ctx)
        if idx.size <= neighbors:
            keep[own] = True
            continue
        pc = o3d.t.geometry.PointCloud(o3d.core.Tensor(p[idx]))
        _, mask = pc.remove_statistical_outliers(nb_neighbors=neighbors, std_ratio=std_ratio)
        m = mask.numpy().astype(bool)
        sel = own[idx]
        keep[idx[sel]] = m[sel]
    return p[keep], i[keep], s[keep], {"points_in": int(xyz.shape[0]), "voxels": int(p.shape[0]),
                                        "points_out": int(keep.sum())}


PLY_DTYPE = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("red", "u1"), ("green", "u1"), ("blue", "u1"),
                      ("sigma_z", "<f4")])


def write_ply(path, xyz: np.ndarray, intensity: np.ndarray, sigma: np.ndarray) -> None:
    """Binary little-endian PLY: x, y, z (site NED, m), grey as red=green=blue, sigma_z (m).

    open3d and other viewers read x/y/z and colours; mastaim reads sigma_z back too.
    """
    rec = np.empty(xyz.shape[0], PLY_DTYPE)
    rec["x"], rec["y"], rec["z"] = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    rec["red"] = rec["green"] = rec["blue"] = intensity
    rec["sigma_z"] = sigma
    header = ("ply\nformat binary_little_endian 1.0\ncomment mastaim stereo cloud, frame site (NED, m)\n"
              f"element vertex {xyz.shape[0]}\nproperty float x\nproperty float y\nproperty float z\n"
              "property uchar red\nproperty uchar green\nproperty uchar blue\nproperty float sigma_z\nend_header\n")
    with open(path, "wb") as fh:
        fh.write(header.encode("ascii"))
        fh.write(rec.tobytes())


def read_ply(path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Read a cloud written by :func:`write_ply`: (xyz, intensity, sigma)."""
    with open(path, "rb") as fh:
        data = fh.read()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode("ascii")
    n = int(next(ln.split()[2] for ln in header.splitlines() if ln.startswith("element vertex")))
    rec = np.frombuffer(data, PLY_DTYPE, count=n, offset=end)
    xyz = np.column_stack([rec["x"], rec["y"], rec["z"]])
    return xyz, rec["red"].copy(), rec["sigma_z"].copy()
