"""Plan commands for targets: resolve coordinates, choose the block, solve, check, predict error.

Each target ends either as a :class:`~pipeline.products.results.Command` (SPEC §9) or a
:class:`~pipeline.products.results.Refusal`; nothing in between.

The predicted 3-sigma (SPEC §5, §13): the paper's flat joint error for an
uncalibrated rover config; for a config written by ``mastaim calibrate`` the
fitted survey covariance propagated to the pixel, plus the mast control error
and the target's sigma.  A block the planner asked for (per run or per target,
e.g. one 256-px window) is commanded only where that 3-sigma fits inside it;
otherwise the target is refused by the check ``block_3sigma``.  The rover's
default block keeps the flag of SPEC §5.
"""

from __future__ import annotations

import numpy as np

from pipeline.errors import BadInput, MastaimError, TargetRefused
from pipeline.geometry.frames import invert_T, transform_points
from pipeline.inputs.settings import Settings
from pipeline.inputs.targets import Target
from pipeline.pointing.solve import aim_target
from pipeline.pointing.uncertainty import predict_aiming_error
from pipeline.products.context import roi_block
from pipeline.products.results import (
    AimingErrorInfo,
    BlockInfo,
    Checks,
    Command,
    MastAngles,
    MscamInfo,
    Refusal,
    SolverInfo,
    TargetInfo,
)
from pipeline.products.sheet import aiming_error_limits
from pipeline.rover.fitting import Param, pixel_jacobian
from pipeline.rover.model import RoverModel


def resolve_target(t: Target, T_site_rover: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
    """(p_rover, p_site or None) in metres for a target picked by coordinates."""
    if t.rover_m is not None:
        p_rover = np.array(t.rover_m, dtype=float)
        p_site = transform_points(T_site_rover, p_rover) if T_site_rover is not None else None
        return p_rover, p_site
    if t.site_ned_m is not None:
        if T_site_rover is None:
            raise BadInput(f"target {t.id!r} is given in site coordinates but no rover pose was given "
                           "(use --pose-ned/--hpr or rover_pose in the targets file)", field="rover_pose")
        p_site = np.array(t.site_ned_m, dtype=float)
        return transform_points(invert_T(T_site_rover), p_site), p_site
    raise TargetRefused(t.id, "pick", f"picked by {t.picked_by}, which needs the rebuilt terrain of a station (mastaim run)")


def plan_command(model: RoverModel, t: Target, T_site_rover: np.ndarray | None, settings: Settings,
                 current_deg=(0.0, 0.0), flow: str = "same_station", block_override=None, visibility=None,
                 target_cov_m2: np.ndarray | None = None, picked_by: str | None = None) -> Command:
    """One target to one command; raises TargetRefused on any failed check.

    ``visibility(p_rover, yaw_deg, pitch_deg) -> (ok, reason)`` checks the line of
    sight over the terrain; ``target_cov_m2`` (rover frame) overrides the isotropic
    target sigma in the error prediction (e.g. with a displacement covariance).
    """
    p_rover, p_site = resolve_target(t, T_site_rover)
    body = model.config.body
    if body is not None and body.contains(p_rover):
        raise TargetRefused(t.id, "rover_body", f"the target at rover X Y Z {np.round(p_rover, 3).tolist()} m is inside "
                            f"the rover body box {list(body.min_m)}..{list(body.max_m)} m of {model.name!r}")
    cam = model.mscam
    block = block_override if block_override is not None else roi_block(model, t.block)
    sol = aim_target(model, p_rover, block.centre_px, current_deg, settings.solver, target_id=t.id)
    lo, hi = t.range_m
    if not lo <= sol.range_m <= hi:
        raise TargetRefused(t.id, "science_range",
                            f"the MSCam is {sol.range_m:.2f} m from the target, outside its allowed range [{lo}, {hi}] m: "
                            "cross-station flow (image it from another station)")
    vis_state, vis_note = "not_checked", "no terrain given: visibility over the DEM is checked by mastaim run"
    if visibility is not None:
        ok, why = visibility(p_rover, sol.yaw_deg, sol.pitch_deg)
        if not ok:
            raise TargetRefused(t.id, "visibility", f"occluded from the MSCam: {why}")
        vis_state, vis_note = "passed", "line of sight over the station DEM is free"
    sigma = t.sigma_m if t.sigma_m is not None else settings.errors.target_sigma_m
    cov = target_cov_m2 if target_cov_m2 is not None else np.eye(3) * sigma**2
    sigma = float(np.sqrt(np.trace(cov) / 3.0))
    joint_sigma, J_params, params_cov = _error_inputs(model, settings, p_rover, sol)
    err = predict_aiming_error(sol, block, cam.fx_px, cam.fy_px, joint_sigma, cov, J_params, params_cov)
    deg_max, px_max = aiming_error_limits()
    if not (err.three_sigma_deg <= deg_max and max(err.three_sigma_px) <= px_max):
        raise TargetRefused(t.id, "block_3sigma",
                            f"the predicted 3-sigma aiming error ({err.three_sigma_deg:.0f} deg; "
                            f"{err.three_sigma_px[0]:.3g}, {err.three_sigma_px[1]:.3g} px) is beyond any block (at most "
                            f"{deg_max:g} deg, {px_max:g} px): target sigma {sigma:.3f} m at {sol.range_m:.2f} m"
                            f"{'' if J_params is not None else f', joint {joint_sigma} deg'}; locate the target better")
    requested = block_override is not None or t.block is not None
    if requested and not err.inside_block_3sigma:
        su, sv = err.three_sigma_px
        mu, mv = err.margin_px
        raise TargetRefused(t.id, "block_3sigma",
                            f"the predicted 3-sigma aiming error ({su:.1f}, {sv:.1f}) px (u, v; "
                            f"{'fitted survey covariance' if J_params is not None else f'flat joint error {joint_sigma} deg'}"
                            f" + target sigma {sigma:.3f} m) does not fit the requested {block.rows}x{block.cols} block "
                            f"(windows {block.windows}): the margin to its edge is ({mu:.1f}, {mv:.1f}) px; ask for a "
                            "larger block" + (", or plan with a calibrated rover config (mastaim calibrate)"
                                              if J_params is None else ", or locate the target better"))
    err_d = err.as_dict()
    err_d.update(joint_sigma_deg=joint_sigma, target_sigma_m=float(sigma))
    return Command(
        target_id=t.id, flow=flow,
        target=TargetInfo(picked_by=picked_by or t.picked_by, rover_m=tuple(float(x) for x in p_rover),
                          site_ned_m=None if p_site is None else tuple(float(x) for x in p_site),
                          sigma_m=float(sigma), note=t.note),
        range_m=sol.range_m, allowed_range_m=(float(lo), float(hi)),
        mast=MastAngles(yaw_deg=sol.yaw_deg, pitch_deg=sol.pitch_deg),
        mscam=MscamInfo(aim_px=sol.aim_px, predicted_target_px=sol.predicted_px, roi_windows=block.windows,
                        block=BlockInfo(rows=block.rows, cols=block.cols, top_left_window=block.top_left,
                                        edges_px=block.edges_px),
                        bands_nm=list(t.bands_nm) if t.bands_nm else (list(model.config.cameras[model.config.aim_camera].bands_nm or []) or None)),
        solver=SolverInfo(method=sol.method, iterations=sol.iterations, residual_px=sol.residual_px,
                          alternatives_deg=[tuple(a) for a in sol.alternatives]),
        aiming_error=AimingErrorInfo(**err_d),
        checks=verified_checks(model, sol, (lo, hi), settings, vis_state, vis_note, err.inside_block_3sigma),
    )


def _error_inputs(model: RoverModel, settings: Settings, p_rover: np.ndarray, sol):
    """(joint sigma deg, d(u,v)/d(params) or None, their covariance or None) for the 3-sigma prediction."""
    cal = model.config.calibration
    if cal is None or not cal.parameters:
        return settings.errors.joint_sigma_deg, None, None
    params = [Param(p.frame, p.key, p.index, p.prior_sigma, p.group) for p in cal.parameters]
    J = pixel_jacobian(model, params, model.config.aim_camera, p_rover, sol.yaw_deg, sol.pitch_deg)
    control = cal.control_sigma_deg if cal.control_sigma_deg is not None else settings.errors.control_sigma_deg
    return control, J, cal.covariance_array


def _verified(name: str, ok: bool, detail: str) -> str:
    if not ok:  # the solver refuses such targets; reaching here is a bug, never a command
        raise MastaimError(f"internal: check {name} failed after solving ({detail})")
    return "passed"


def verified_checks(model: RoverModel, sol, allowed_range_m, settings: Settings, vis_state: str, vis_note: str,
                    block_fits: bool = True) -> Checks:
    """The checks of SPEC §4 re-evaluated on the final solution: each says what it measured."""
    (ylo, yhi), (plo, phi) = model.limits_deg("yaw"), model.limits_deg("pitch")
    lo, hi = allowed_range_m
    return Checks(
        in_front=_verified("in_front", float(sol.p_cam_m[2]) > 0, f"z = {float(sol.p_cam_m[2]):.3f} m"),
        joint_limits=_verified("joint_limits", ylo <= sol.yaw_deg <= yhi and plo <= sol.pitch_deg <= phi,
                               f"yaw {sol.yaw_deg:.3f}, pitch {sol.pitch_deg:.3f} deg"),
        min_range=_verified("min_range", sol.range_m >= model.mscam.min_range_m, f"{sol.range_m:.3f} m"),
        science_range=_verified("science_range", lo <= sol.range_m <= hi, f"{sol.range_m:.3f} m"),
        converged=_verified("converged", sol.residual_px <= settings.solver.tol_px, f"{sol.residual_px:.3g} px"),
        visibility=vis_state, visibility_note=vis_note, block_3sigma="passed" if block_fits else "flagged")


def plan_targets(model: RoverModel, targets: list[Target], T_site_rover, settings: Settings,
                 current_deg=(0.0, 0.0), block_override=None) -> tuple[list[Command], list[Refusal]]:
    """Commands and refusals for every target, in input order."""
    commands, refused = [], []
    for t in targets:
        try:
            commands.append(plan_command(model, t, T_site_rover, settings, current_deg, block_override=block_override))
        except TargetRefused as exc:
            refused.append(Refusal.of(exc))
    return commands, refused
