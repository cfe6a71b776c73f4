"""The displacement stage (cross-station days): station B's pose in the site frame from features shared with A.

Every attempt is recorded, passed or not (``displacement.json``, a
:class:`~pipeline.products.results.DisplacementResult`): the estimate where there is
one, every gate with its value and threshold, the pairs considered and used.
A refused attempt is a committed stage too: a rerun refuses again without
recomputing while its inputs are unchanged.

The features of both stations are their ``features`` stages' products (this
day's upstream, the previous workspace's keyed in the inputs); a previous
workspace without that product (made before it existed) or with other
extraction parameters has its features extracted here instead, the same
features, only slower (the manifest's figures say which: ``features``).
"""

from __future__ import annotations

from pathlib import Path

from pipeline.inputs.station import Station
from pipeline.products.artifacts import save_displacement
from pipeline.products.context import PreviousStation, posed_station
from pipeline.rover.parts import chain_part
from pipeline.run.cpu import workers
from pipeline.run.runner import Digest, Stage
from pipeline.traverse.uncertain import odometry_prior, pose_cov

from .estimate import estimate
from .features3d import StationFeatures


def prior_station(prev: PreviousStation, station: Station) -> Station:
    """The new station posed at its odometry prior: the previous station's corrected pose (its displacement's or
    a traverse graph's, the frame the displacement is measured in) composed with the drive's odometry (the change
    of telemetry between the two stations), with the sigma the new station's telemetry states for its drive --
    never the new station's absolute telemetry, which carries the drift of every earlier drive."""
    if prev.telemetry is None:  # the previous station is where its telemetry says: the telemetry is the prior
        return station
    p = station.info.rover_pose
    sig = [p.position_sigma_m, p.heading_sigma_deg, p.attitude_sigma_deg]
    C = pose_cov(*[v or 0.0 for v in sig])
    T, C = odometry_prior(prev.T_site_rover, C, prev.telemetry.T_site_rover(), station.T_site_rover())
    return posed_station(station, T, C if all(v is not None for v in sig) else None)


class DisplacementStage(Stage):
    name = "displacement"
    depends = ("stereo", "features", "dem")

    def params(self, ctx):
        return ctx.settings.displacement.model_dump(mode="json")

    def inputs(self, ctx):
        prev = ctx.previous
        d = {"rover:navcam_chain": chain_part(ctx.model, ctx.station.navcam.camera_left),
             "station.yaml": ctx.station.root / "station.yaml",
             "previous:station.yaml": prev.station.root / "station.yaml",
             "previous:navcam.yaml": prev.station.root / "navcam.yaml"}
        for stage in ("stereo", "features", "dem"):
            d[f"previous:{stage}"] = Digest(prev.stage_keys.get(stage, "missing"))
        d["previous:pose"] = Digest(prev.pose_key)  # its corrected pose: the frame, and the prior's start
        return d

    def run(self, ctx, out: Path, progress):
        s = ctx.settings.displacement
        prev = ctx.previous
        A, B = (StationFeatures(st, ws, ctx.model, s.max_features, s.feature_downscale, s.sigma_disp_px,
                                dem_pose=dem_pose)
                for st, ws, dem_pose in ((prev.station, prev.ws, (prev.telemetry or prev.station).T_site_rover()),
                                         (prior_station(prev, ctx.station), ctx.ws, ctx.station.T_site_rover())))
        res = estimate(A, B, s, workers=workers("MASTAIM_DISPLACEMENT_WORKERS"))
        save_displacement(out, res)
        return {"passed": res.passed, "failed_gates": res.failed_gates, "inliers": res.inliers,
                "summary": res.summary(), "features": {"previous": A.source, "this": B.source}}
