"""Monte Carlo aiming error on a grid of the plane X = plane_x_m of the rover frame.

For each grid target the commanded angles are solved (production solver), then:

* joint errors: the mast truly sits at commanded + e, e ~ N(0, sj^2) per axis;
* target-location errors: the command was solved for the believed target
  P + d, d ~ N(0, st^2 I3), while the target truly is at P;

and the aiming error is the angle between the aim-pixel ray of the camera as
it truly is and the true line of sight to the target.  The 3-sigma figure is
3 x RMS of that angle (so two independent 0.2 deg axes give 3 * 0.2 * sqrt(2)
= 0.849 deg far from the mast, the paper's 0.85 deg).  Samples are scrambled
Sobol points mapped to normals, shared by all grid cells (common random
numbers), so the maps are smooth and the maxima unbiased by noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.stats import norm, qmc

from pipeline.inputs.settings import ErrorMapSettings, SolverSettings
from pipeline.pointing.solve import solve_batch
from pipeline.rover.model import RoverModel


@dataclass
class ErrorMaps:
    """3-sigma maps (deg) on the grid; NaN where no valid command exists."""

    forward_m: np.ndarray  # (nz,) rover Z of grid columns
    lateral_m: np.ndarray  # (ny,) rover Y of grid rows
    joint_3sigma_deg: np.ndarray  # (ny, nz)
    target_3sigma_deg: np.ndarray
    combined_3sigma_deg: np.ndarray
    joint_sigma_deg: float
    target_sigma_m: float
    samples: int
    plane_x_m: float = -0.3  # rover X of the ground plane
    aim_px: tuple[float, float] | None = None  # MSCam pixel the targets are aimed at
    mast_yz_m: tuple[float, float] | None = None  # rover (Y, Z) of the mast's yaw axis

    def summary(self) -> dict:
        def stats(m):
            if not np.any(np.isfinite(m)):
                return None
            return {"max": float(np.nanmax(m)), "min": float(np.nanmin(m)), "mean": float(np.nanmean(m))}

        return {
            "joint_sigma_deg": self.joint_sigma_deg,
            "target_sigma_m": self.target_sigma_m,
            "samples_per_cell": self.samples,
            "grid": {"forward_m": [float(self.forward_m[0]), float(self.forward_m[-1])],
                     "lateral_m": [float(self.lateral_m[0]), float(self.lateral_m[-1])],
                     "cells": int(self.joint_3sigma_deg.size)},
            "three_sigma_deg": {"joint": stats(self.joint_3sigma_deg), "target": stats(self.target_3sigma_deg),
                                "combined": stats(self.combined_3sigma_deg)},
            "paper_three_sigma_deg": {"joint": 0.85, "target": 0.4, "combined": 1.25},
        }


def _normals(n: int, dim: int, seed: int) -> np.ndarray:
    m = int(np.ceil(np.log2(n)))
    u = qmc.Sobol(dim, scramble=True, seed=seed).random_base2(m)[:n]
    return norm.ppf(np.clip(u, 1e-12, 1 - 1e-12))


def _angle_to_ray(p_cam: np.ndarray, ray: np.ndarray) -> np.ndarray:
    c = (p_cam @ ray) / np.linalg.norm(p_cam, axis=-1)
    return np.arccos(np.clip(c, -1.0, 1.0))


def error_maps(model: RoverModel, aim_px, joint_sigma_deg: float, target_sigma_m: float,
               grid: ErrorMapSettings | None = None, solver: SolverSettings | None = None,
               progress=None) -> ErrorMaps:
    """Compute the three 3-sigma maps; ``progress(fraction)`` is called as work advances."""
    g = grid or ErrorMapSettings()
    fz = np.arange(g.forward_m[0], g.forward_m[1] + 1e-9, g.step_m)
    fy = np.arange(g.lateral_m[0], g.lateral_m[1] + 1e-9, g.step_m)
    Z, Y = np.meshgrid(fz, fy)
    P = np.stack([np.full(Z.size, g.plane_x_m), Y.ravel(), Z.ravel()], axis=1)
    m = P.shape[0]
    S = g.samples
    ray = model.mscam.unproject(np.asarray(aim_px, float)[None])[0]
    chain = model.mscam_chain
    cmd = solve_batch(model, P, aim_px, settings=solver)
    valid = cmd.ok & (cmd.range_m >= model.mscam.min_range_m)
    q_cmd = np.deg2rad(np.stack([cmd.yaw_deg, cmd.pitch_deg], axis=1))
    ej = _normals(S, 2, g.seed) * np.deg2rad(joint_sigma_deg)
    et = _normals(S, 3, g.seed + 1) * target_sigma_m
    joint = np.full(m, np.nan)
    target = np.full(m, np.nan)
    comb = np.full(m, np.nan)
    idx = np.flatnonzero(valid)
    chunk = max(1, 200_000 // S)
    for k0 in range(0, idx.size, chunk):
        ii = idx[k0:k0 + chunk]
        n = ii.size
        Pt = np.repeat(P[ii], S, axis=0)
        qc = np.repeat(q_cmd[ii], S, axis=0)
        qj = qc + np.tile(ej, (n, 1))
        a_j = _angle_to_ray(chain.points(Pt, qj), ray).reshape(n, S)
        joint[ii] = 3.0 * np.sqrt(np.mean(a_j**2, axis=1))
        if target_sigma_m > 0:
            Pb = Pt + np.tile(et, (n, 1))
            sb = solve_batch(model, Pb, aim_px, current_deg=(0.0, 0.0), settings=solver)
            qb = np.deg2rad(np.stack([sb.yaw_deg, sb.pitch_deg], axis=1))
            a_t = _angle_to_ray(chain.points(Pt, qb), ray).reshape(n, S)
            a_c = _angle_to_ray(chain.points(Pt, qb + np.tile(ej, (n, 1))), ray).reshape(n, S)
            okb = sb.converged.reshape(n, S)
            a_t = np.where(okb, a_t, np.nan)
            a_c = np.where(okb, a_c, np.nan)
            target[ii] = 3.0 * np.sqrt(np.nanmean(a_t**2, axis=1))
            comb[ii] = 3.0 * np.sqrt(np.nanmean(a_c**2, axis=1))
        else:
            target[ii] = 0.0
            comb[ii] = joint[ii]
        if progress:
            progress(min(1.0, (k0 + n) / idx.size))
    shape = Z.shape
    mast = model.T_rover("mast_yaw")[:3, 3]
    return ErrorMaps(fz, fy, np.rad2deg(joint).reshape(shape), np.rad2deg(target).reshape(shape),
                     np.rad2deg(comb).reshape(shape), joint_sigma_deg, target_sigma_m, S, float(g.plane_x_m),
                     (float(aim_px[0]), float(aim_px[1])), (float(mast[1]), float(mast[2])))
