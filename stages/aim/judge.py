"""The aim decision for one picked target at a built station: a command, or a refusal (with drive advice).

One decision, used by the aim stage for the day's targets and by the picking
page for a click: the target is solved from the station's DEM pose with the
line-of-sight check over its DEM (judged against the DEM's sigma_z and the
target's own sigma, :func:`.visibility.dem_visibility`) and the other checks
of :func:`.plan.plan_command`; a target outside its allowed MSCam range is
refused with the advice of :func:`.advice.suggest_station` (text and
``suggested_pose``).  A pick without a ROI block of its own takes the run's
(``block``, rows x cols), as the day does.

:func:`judgement` adds what the page shows of a refused pick: the flow it
belongs to, the MSCam range and the line of sight at the mast solution.
"""

from __future__ import annotations

from dataclasses import dataclass

from pipeline.errors import TargetRefused
from pipeline.geometry.frames import invert_T, transform_points
from pipeline.pointing.solve import aim_target
from pipeline.products.context import BuiltStation
from pipeline.products.results import Command, PickedTarget, Refusal, SuggestedPose

from .advice import advice_text, suggest_station
from .plan import plan_command
from .visibility import dem_visibility

#: the flow a refusal leaves a target in: out of range is the cross-station flow; occluded stays same-station
FLOW_OF_CHECK = {"science_range": "cross_station", "visibility": "same_station"}


def with_run_block(pt: PickedTarget | None, block: tuple[int, int] | None) -> PickedTarget | None:
    """The pick with the run's ROI block (rows, cols; centred) when it has no block of its own."""
    if pt is None or block is None or pt.block is not None:
        return pt
    return pt.model_copy(update={"block": {"rows": int(block[0]), "cols": int(block[1]), "top_left_window": None}})


@dataclass(frozen=True)
class Judgement:
    """A pick judged: the decision and what the page shows of it.

    ``flow`` is ``same_station``, ``cross_station`` or None (refused by a check before any flow applies);
    ``range_m`` the MSCam-to-target distance (m) and ``visibility`` (clear, note) the line of sight at the mast
    solution (None: the solver found none); ``advice`` the drive advice of an out-of-range target
    (:func:`.advice.suggest_station`'s dict; None: in range, or no station found)."""

    decision: Command | Refusal
    flow: str | None
    range_m: float | None
    visibility: tuple[bool, str] | None
    advice: dict | None = None


def _decide(built: BuiltStation, pt: PickedTarget) -> tuple[Command | Refusal, dict | None]:
    """(the command or the refusal, the drive advice dict of an out-of-range target)."""
    T = built.T_site_rover
    vis = dem_visibility(built.model, built.terrain(), T, pt.sigma_m)  # the line of sight knows the target's sigma
    try:
        cmd = plan_command(built.model, pt.as_target(), T, built.settings, built.current_mast_deg, visibility=vis,
                           picked_by=pt.picked_by)
        # the site point is in the station's site frame (the sheet restates every site point in it)
        return cmd.model_copy(update={"frame": built.station.info.site_frame}), None
    except TargetRefused as exc:
        if exc.check != "science_range":
            return Refusal.of(exc), None
        s = suggest_station(built, pt.p_site, pt.range_m)
        return Refusal.of(exc, advice_text(s), suggested_pose=SuggestedPose.of_advice(s, T) if s is not None else None), s


def judge(built: BuiltStation, picked: PickedTarget, block: tuple[int, int] | None = None) -> Command | Refusal:
    """The aim decision for ``picked`` (site NED, m) at ``built``: its command, or the refusal naming the check
    that failed (out of range: with the drive advice).  ``block``: the run's ROI block for a pick without one."""
    return _decide(built, with_run_block(picked, block))[0]


def judgement(built: BuiltStation, picked: PickedTarget, block: tuple[int, int] | None = None) -> Judgement:
    """:func:`judge`'s decision with its flow, and for a refusal the range and line of sight at the mast solution."""
    pt = with_run_block(picked, block)
    decision, advice = _decide(built, pt)
    if isinstance(decision, Command):
        return Judgement(decision, decision.flow, float(decision.range_m),
                         (True, decision.checks.visibility_note or "clear"))
    T = built.T_site_rover
    p_rover = transform_points(invert_T(T), pt.p_site)
    try:
        sol = aim_target(built.model, p_rover, built.aim_px(pt.block), built.current_mast_deg, built.settings.solver,
                         target_id=pt.id)
    except TargetRefused:
        return Judgement(decision, FLOW_OF_CHECK.get(decision.check), None, None, advice)
    ok, note = dem_visibility(built.model, built.terrain(), T, pt.sigma_m)(p_rover, sol.yaw_deg, sol.pitch_deg)
    return Judgement(decision, FLOW_OF_CHECK.get(decision.check), float(sol.range_m), (bool(ok), note), advice)
