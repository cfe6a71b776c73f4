"""``mastaim calibrate``: fit the rover config's survey parameters to where the targets really landed.

Observations come from the returned frames of every command of the given
workspaces (:mod:`.observations`).  The candidate parameters are survey groups
of the rover (:func:`pipeline.rover.fitting.survey_params`: mast mount, pan-axis
tilt, tilt-axis non-orthogonality, joint zero offsets, MSCam mounting rotation;
lever arms only on request), each with a prior sigma; by default the MSCam's
rotation (:data:`DEFAULT_GROUPS` says why).  :func:`pipeline.rover.fitting.fit`
solves robust least squares, holds what the observations cannot see at its
prior (and says so), and gives the covariance of the rest.  The new config is
the old one with the fitted values and a ``calibration`` block: parameters
with value, sigma and prior, the held ones and why, the covariance (what the
per-command 3-sigma propagates), singular values, residuals before and after
per observation, and the provenance (workspaces, frames, date, base config).
It is written to a new file only: never over an existing one or an input.
"""

from __future__ import annotations

import datetime as _dt
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import yaml

from pipeline.errors import BadInput
from pipeline.files.atomic import atomic_write_text
from pipeline.files.strict_io import read_data
from pipeline.rover.config import RoverConfig, check_tree
from pipeline.rover.fitting import FitResult, Param, fit, residuals, survey_params, with_values
from pipeline.rover.model import RoverModel

from .observations import FrameObservation, PlannedWorkspace, frame_observations
from .register import Gates

GROUPS = ("mount", "pan_axis", "tilt_axis", "zero_offsets", "camera_rotation")
#: what is fitted unless asked otherwise: the MSCam's own rotation on the mast head.  The frames are
#: registered against terrain the navcams measured through the same mast, so the mount, the pan-axis
#: tilt and the pan zero offset cancel exactly (reported as unobservable when asked for); the tilt-axis
#: terms and the tilt zero offset are seen only through the pan angle between a command and the pair
#: that saw its terrain, and a change of them moves that terrain too (a replay rebuilds it).
DEFAULT_GROUPS = ("camera_rotation",)
METHOD = ("registration of the predicted MSCam view (DEM + DOM) against the returned frames (OpenCV normalised "
          "cross-correlation + ECC); pipeline.rover.fitting.fit, soft-L1 robust least squares with a prior per parameter")


@dataclass
class CalibrationRun:
    """Everything a calibration found: the observations, the fit, and the new config (as a dict)."""

    base: RoverModel
    workspaces: list[Path]
    frames: list[Path]
    observations: list[FrameObservation]
    params: list[Param]
    fit: FitResult
    config: dict

    @property
    def used(self) -> list[FrameObservation]:
        return [o for o in self.observations if o.ok]

    @property
    def refused(self) -> list[FrameObservation]:
        return [o for o in self.observations if not o.ok]


def parse_groups(text: str | None) -> tuple[str, ...]:
    """``mount,pan_axis,...`` (or ``all``) -> the survey groups (BadInput naming --fit for an unknown one)."""
    if text is None:
        return DEFAULT_GROUPS
    if text.strip() == "all":
        return GROUPS
    gs = tuple(g.strip() for g in text.split(",") if g.strip())
    bad = [g for g in gs if g not in GROUPS]
    if bad or not gs:
        raise BadInput(f"unknown survey group(s) {bad or [text]}; choose from {', '.join(GROUPS)}", field="--fit")
    return gs


def collect(workspaces: Sequence[Path], frames: Sequence[Path] | None = None, gates: Gates = Gates(),
            max_shift_px: float = 48.0) -> tuple[RoverModel, list[FrameObservation]]:
    """Observations of every command of every workspace (frames: one folder per workspace, default WS/frames)."""
    workspaces = [Path(w) for w in workspaces]
    if not workspaces:
        raise BadInput("give at least one workspace", field="WS")
    if frames and len(frames) != len(workspaces):
        raise BadInput(f"{len(frames)} --frames folders for {len(workspaces)} workspaces: give one per workspace, "
                       "in the same order (or none: WS/frames)", field="--frames")
    fdirs = [Path(f) for f in frames] if frames else [w / "frames" for w in workspaces]
    opened = [PlannedWorkspace.open(w) for w in workspaces]
    base = opened[0].model
    for w in opened[1:]:
        if w.model.sha256 != base.sha256:
            raise BadInput(f"planned with {w.model.path} (sha256 {str(w.model.sha256)[:12]}), the first workspace with "
                           f"{base.path} ({str(base.sha256)[:12]}): calibrate workspaces of one rover config",
                           file=str(w.root), field="rover")
    out: list[FrameObservation] = []
    for w, f in zip(opened, fdirs):
        out += frame_observations(w, f, gates, max_shift_px)
    return base, out


def calibrate(workspaces: Sequence[Path], frames: Sequence[Path] | None = None, groups: Sequence[str] = DEFAULT_GROUPS,
              lever_arms: bool = False, rot_sigma_deg: float = 0.5, offset_sigma_deg: float = 1.0,
              lever_sigma_m: float = 0.02, control_sigma_deg: float | None = None, name: str | None = None,
              gates: Gates = Gates(), exclude: Sequence[str] = (),
              collected: "CalibrationRun | None" = None) -> CalibrationRun:
    """Observations, fit and the new config dict (not written: :func:`write_config`).

    ``exclude``: observation ids (``station/target``) left out of the fit (held back for validation);
    they are still listed, with their residuals before and after.  ``collected``: an earlier run on the
    same workspaces and frames whose observations (registered under that run's gates) are fitted again
    instead of registering every frame anew (the folds of a cross-validation); a run of other workspaces
    or frames is refused.
    """
    if collected is not None:
        def folders(wss, fs):  # the workspaces and their effective frames folders (default WS/frames)
            return ([Path(w).resolve() for w in wss], [Path(f).resolve() for f in (fs or [Path(w) / "frames" for w in wss])])

        if folders(collected.workspaces, collected.frames) != folders(workspaces, frames):
            raise ValueError("collected: observations of other workspaces or frames")
        base, obs = collected.base, collected.observations
    else:
        base, obs = collect(workspaces, frames, gates)
    fit_obs = [o.observation for o in obs if o.ok and o.observation.id not in set(exclude)]
    val_obs = [o.observation for o in obs if o.ok and o.observation.id in set(exclude)]
    if not fit_obs:
        why = "; ".join(f"{o.station}/{o.target_id}: {o.check}" for o in obs) or "the sheets have no commands"
        raise BadInput(f"no frame gave an observation to fit ({why})", field="WS")
    params = survey_params(base, groups=tuple(groups), lever_arms=lever_arms, rot_sigma_deg=rot_sigma_deg,
                           offset_sigma_deg=offset_sigma_deg, lever_sigma_m=lever_sigma_m)
    res = fit(base, params, fit_obs, val_obs, variance_floor=1.0)
    d = calibrated_config(base, res, obs, [Path(w).resolve() for w in workspaces],
                          [Path(f).resolve() for f in (frames or [Path(w) / "frames" for w in workspaces])],
                          control_sigma_deg, name, params, val_obs)
    return CalibrationRun(base, [Path(w) for w in workspaces], [Path(f) for f in (frames or [])], obs, params, res, d)


def _held_reason(p: Param, res: FitResult) -> str:
    for wd in res.weak_directions:
        if p.name in wd:
            combo = ", ".join(f"{k} {v:+.2f}" for k, v in wd.items() if k != "singular_value")
            return (f"unobservable: singular value {wd['singular_value']:.3g} (< 1 in prior-sigma units: the frames "
                    f"constrain it less than its prior) along {combo}; held at its prior")
    return "unobservable: held at its prior"


def calibrated_config(base: RoverModel, res: FitResult, obs: list[FrameObservation], workspaces: list[Path],
                      frames: list[Path], control_sigma_deg: float | None, name: str | None, candidates: list[Param],
                      validation: list) -> dict:
    """The base config (as written in its file) with the fitted values and the ``calibration`` block."""
    d = read_data(base.path)[0] if base.path else base.config.model_dump(mode="json", exclude_none=True)
    d = with_values(d, res.params, res.values)
    d["name"] = name or f"{base.name}-calibrated"
    used = [o for o in obs if o.ok]
    fit_ids = {o.id for o in [u.observation for u in used]} - {v.id for v in validation}
    fitted_model = RoverModel(res.config)
    rows = []
    before = {o.id: float(r) for o, r in zip([u.observation for u in used],
                                              residuals(base, [u.observation for u in used]).pixel_px)}
    after = {o.id: float(r) for o, r in zip([u.observation for u in used],
                                             residuals(fitted_model, [u.observation for u in used]).pixel_px)}
    for o in obs:
        row = {"id": f"{o.station}/{o.target_id}", "used": "fit" if o.ok and o.observation.id in fit_ids else
               ("validation" if o.ok else "refused")}
        if o.ok:
            row.update(measured_px=[round(float(x), 3) for x in o.observation.uv_px],
                       sigma_px=round(float(o.observation.sigma_px), 3), residual_before_px=round(before[o.observation.id], 3),
                       residual_after_px=round(after[o.observation.id], 3))
        else:
            row.update(check=o.check, reason=o.reason)
        rows.append(row)
    rb, ra = res.before, res.after
    resid = {"fit_before_rms": rb.pixel_rms_px, "fit_after_rms": ra.pixel_rms_px,
             "fit_before_median": float(np.median(rb.pixel_px)), "fit_after_median": float(np.median(ra.pixel_px)),
             "fit_after_max": float(ra.pixel_px.max())}
    if res.validation_after is not None:
        resid.update(validation_before_rms=res.validation_before.pixel_rms_px,
                     validation_after_rms=res.validation_after.pixel_rms_px)
    cal = {
        "method": METHOD,
        "date_utc": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "based_on": f"{base.name} ({base.path}, sha256 {base.sha256})",
        "workspaces": [str(w) for w in workspaces],
        "frames": [str(f) for f in frames],
        "n_observations": len(fit_ids),
        "parameters": [{"frame": p.frame, "key": p.key, "index": p.index, "group": p.group, "value": float(v),
                        "sigma": float(s), "prior": float(x0), "prior_sigma": p.prior_sigma}
                       for p, v, s, x0 in zip(res.params, res.values, res.sigma, res.prior)],
        "held": [{"frame": p.frame, "key": p.key, "index": p.index, "group": p.group, "prior_sigma": p.prior_sigma,
                  "reason": _held_reason(p, res)} for p in res.held],
        "covariance": [[float(x) for x in row] for row in res.covariance],
        "singular_values": [float(s) for s in res.singular_values],
        "control_sigma_deg": control_sigma_deg,
        "residuals_px": resid,
        "observations": rows,
        "note": (f"candidates: {len(candidates)} parameters "
                 f"({', '.join(sorted({p.group for p in candidates}))}); variance factor {res.variance_factor:.3g}"),
    }
    d["calibration"] = cal
    # the result must load as a rover config (and its calibration block check against its frames)
    check_tree(RoverConfig.model_validate(d), "calibrated config")
    return d


HEADER = """\
# {name}: written by `mastaim calibrate` on {date} from {base}.
#
# The survey parameters listed under `calibration.parameters` were fitted to
# where the targets of {n} commanded MSCam frames really appeared (the returned
# frames registered against the predicted view of the station's DEM + DOM);
# the rest of the geometry is the base config's.  `calibration.covariance` is
# what each command's predicted 3-sigma propagates (SPEC §13); parameters the
# frames could not see are under `calibration.held`, at their prior values.
# Edit no fitted value without refitting: the loader checks them against the
# covariance block.
"""


def check_out(out: Path, inputs: Sequence[Path] = ()) -> Path:
    """``out`` is a new .yaml file in an existing folder and none of ``inputs`` (BadInput, field --out)."""
    out = Path(out)
    res = out.resolve()
    for p in inputs:
        if p is not None and Path(p).resolve() == res:
            raise BadInput("is an input of this calibration; write the calibrated config to a new file", file=str(out),
                           field="--out")
    if out.exists():
        raise BadInput("exists; a calibration never overwrites a config: give a new file name", file=str(out), field="--out")
    if out.suffix not in (".yaml", ".yml"):
        raise BadInput("expected a .yaml file name", file=str(out), field="--out")
    if not out.parent.is_dir():
        raise BadInput("its folder does not exist", file=str(out), field="--out")
    return out


def write_config(d: dict, out: Path, inputs: Sequence[Path] = ()) -> Path:
    """Write the calibrated config to ``out``: never over an existing file or one of ``inputs`` (BadInput)."""
    out = check_out(out, inputs)
    cal = d["calibration"]
    text = HEADER.format(name=d["name"], date=cal["date_utc"], base=cal["based_on"], n=cal["n_observations"])
    atomic_write_text(out, text + yaml.safe_dump(d, sort_keys=False, width=120, default_flow_style=None))
    return out
