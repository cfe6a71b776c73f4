"""Predicted aiming error of one command (SPEC §5), by linear propagation.

Pixel covariance of where the target truly lands:
``S_px = Jq diag(sj^2) Jq^T + Jp S_target Jp^T [+ Jt S_params Jt^T]`` with ``Jq`` =
d(u,v)/d(yaw, pitch) (px/rad), ``Jp`` = d(u,v)/d(target in rover) (px/m) and, for a
calibrated rover config (SPEC §13), ``Jt`` = d(u,v)/d(fitted survey parameters)
(px/deg, px/m) with their fitted covariance ``S_params``.  ``sj`` is the paper's flat
joint error for an uncalibrated config, the mast's control error for a calibrated one.  The 3-sigma aiming
error in degrees is ``3 sqrt(trace S_px) / f`` (the same definition as the
Monte Carlo: 3 x RMS of the angle between aim ray and true line of sight).
The margin is the distance from the predicted pixel to the nearest edge of
the ROI block, per axis; a command whose 3-sigma extent along either axis
exceeds its margin there is flagged.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.geometry.roi import RoiBlock

from .solve import AimSolution


@dataclass
class AimingError:
    three_sigma_deg: float
    three_sigma_px: tuple[float, float]
    margin_px: tuple[float, float]
    margin_deg: float
    inside_block_3sigma: bool
    error_model: str = "flat_joint_sigma"  # or "calibrated_covariance"
    survey_sigma_px: tuple[float, float] | None = None  # 1-sigma (u, v) from the fitted parameter covariance

    def as_dict(self) -> dict:
        d = {
            "three_sigma_deg": self.three_sigma_deg,
            "three_sigma_px": list(self.three_sigma_px),
            "margin_px": list(self.margin_px),
            "margin_deg": self.margin_deg,
            "flagged": not self.inside_block_3sigma,
            "error_model": self.error_model,
        }
        if self.survey_sigma_px is not None:
            d["survey_sigma_px"] = list(self.survey_sigma_px)
        return d


def predict_aiming_error(sol: AimSolution, block: RoiBlock, fx_px: float, fy_px: float,
                         joint_sigma_deg: float, target_cov_m2: np.ndarray, J_params: np.ndarray | None = None,
                         params_cov: np.ndarray | None = None) -> AimingError:
    """3-sigma aiming error and block margin of ``sol`` (see module docstring).

    With ``J_params`` (2, n) and ``params_cov`` (n, n) the fitted survey covariance is propagated too
    and ``joint_sigma_deg`` is taken as the control error that comes on top of it.
    """
    sj = np.deg2rad(joint_sigma_deg)
    S = sol.J_q_px_per_rad @ (np.eye(2) * sj**2) @ sol.J_q_px_per_rad.T
    S = S + sol.J_p_px_per_m @ np.asarray(target_cov_m2, float) @ sol.J_p_px_per_m.T
    survey = None
    if J_params is not None and params_cov is not None and np.size(params_cov):
        Ss = np.asarray(J_params, float) @ np.asarray(params_cov, float) @ np.asarray(J_params, float).T
        S = S + Ss
        survey = (float(np.sqrt(Ss[0, 0])), float(np.sqrt(Ss[1, 1])))
    su, sv = 3.0 * np.sqrt(np.diag(S))
    f = 0.5 * (fx_px + fy_px)
    three_deg = float(np.rad2deg(3.0 * np.sqrt(np.trace(S)) / f))
    mu, mv = block.margins_px(*sol.predicted_px)
    margin_deg = float(np.rad2deg(min(np.arctan(mu / fx_px), np.arctan(mv / fy_px))))
    return AimingError(three_deg, (float(su), float(sv)), (float(mu), float(mv)), margin_deg,
                       bool(su <= mu and sv <= mv), "calibrated_covariance" if J_params is not None else "flat_joint_sigma",
                       survey)
