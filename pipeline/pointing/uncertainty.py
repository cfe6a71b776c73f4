"""Predicted aiming error of one command (SPEC §5), by linear propagation.

Pixel covariance of where the target truly lands:
``S_px = Jq diag(sj^2) Jq^T + Jp S_target Jp^T`` with ``Jq`` = d(u,v)/d(yaw, pitch)
(px/rad) and ``Jp`` = d(u,v)/d(target in rover) (px/m).  The 3-sigma aiming
error in degrees is ``3 sqrt(trace S_px) / f`` (the same definition as the
Monte Carlo: 3 x RMS of the angle between aim ray and true line of sight).
The margin is the distance from the predicted pixel to the nearest edge of
the ROI block, per axis; a command whose 3-sigma extent along either axis
exceeds its margin there is flagged.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.roi import RoiBlock

from .solve import AimSolution


@dataclass
class AimingError:
    three_sigma_deg: float
    three_sigma_px: tuple[float, float]
    margin_px: tuple[float, float]
    margin_deg: float
    inside_block_3sigma: bool

    def as_dict(self) -> dict:
        return {
            "three_sigma_deg": self.three_sigma_deg,
            "three_sigma_px": list(self.three_sigma_px),
            "margin_px": list(self.margin_px),
            "margin_deg": self.margin_deg,
            "flagged": not self.inside_block_3sigma,
        }


def predict_aiming_error(sol: AimSolution, block: RoiBlock, fx_px: float, fy_px: float,
                         joint_sigma_deg: float, target_cov_m2: np.ndarray) -> AimingError:
    """3-sigma aiming error and block margin of ``sol`` (see module docstring)."""
    sj = np.deg2rad(joint_sigma_deg)
    S = sol.J_q_px_per_rad @ (np.eye(2) * sj**2) @ sol.J_q_px_per_rad.T
    S = S + sol.J_p_px_per_m @ np.asarray(target_cov_m2, float) @ sol.J_p_px_per_m.T
    su, sv = 3.0 * np.sqrt(np.diag(S))
    f = 0.5 * (fx_px + fy_px)
    three_deg = float(np.rad2deg(3.0 * np.sqrt(np.trace(S)) / f))
    mu, mv = block.margins_px(*sol.predicted_px)
    margin_deg = float(np.rad2deg(min(np.arctan(mu / fx_px), np.arctan(mv / fy_px))))
    return AimingError(three_deg, (float(su), float(sv)), (float(mu), float(mv)), margin_deg,
                       bool(su <= mu and sv <= mv))
