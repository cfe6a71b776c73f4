"""Calibration refinement from returned MSCam frames (SPEC §13), an offline tool like the simulator.

``register``: the predicted view of a command (DEM + DOM) registered against its frame, with a
quality gate; ``observations``: a workspace's commands and frames -> pixel observations;
``calibrate``: the fit of the rover's survey parameters and the calibrated config it writes.
Imports the core only.

Calibration refinement (`mastaim calibrate`)

Every command comes back as an MSCam frame of its downlinked windows. A
*frames folder* (`pipeline/products/returned_frames.py`) holds one station's:
`frames.yaml` (`schema: mastaim.returned_frames/1`, station, camera, bit
depth, per frame the target id, file, the mast angles it was taken at and the
windows that came down) and `<target_id>.png` (full size, DN, zero outside the
windows). `mastaim simulate SHEET --station DIR --out OUT` writes `OUT/frames`
for a synthetic station (rendered at the true rover). Then

```
.venv/bin/mastaim calibrate ws/A ws/B --frames sim/A/frames --frames sim/B/frames --out configs/rovers/NEW.yaml
.venv/bin/mastaim replay ws/A ws/B --rover configs/rovers/NEW.yaml     # re-runs aim, sheet, report only
.venv/bin/mastaim run sample_data/build/A --out ws/A1 --rover configs/rovers/NEW.yaml --block 1x1
```

For each command the predicted view (planning rover at the commanded angles,
rays onto the station's DEM, coloured by its DOM; `pipeline/tools/calibrate/`) is
registered against the frame at the DOM's scale: normalised cross-correlation
for the peak, ECC for the sub-pixel shift, the parts of the block registered
alone as a check. A frame that fails a gate (`coverage`, `texture` — a
featureless view or frame —, `peak_at_edge`, `weak_peak`, `ambiguous`, `ecc`,
`inconsistent`) gives no observation and says why. Each observation is the
DEM point at the predicted target pixel, measured at that pixel plus the shift;
the point is anchored to the navcam pair that measured it, so a shared mast
parameter moves the terrain as it moves the MSCam. The fit
(`pipeline/rover/fitting.py`, soft-L1 with a prior per parameter) holds what the
frames cannot see and reports it: the mast mount, the pan-axis tilt and the
pan zero offset cancel exactly (the navcams ride the same mast), the MSCam's
roll needs targets off the image centre. By default it fits the MSCam's own
rotation (`--fit camera_rotation`); `--fit all` (or a list of groups, lever
arms with `--lever-arms`) fits the tilt-axis terms too, and a replay then
rebuilds the terrain. The new config keeps the old geometry but for the fitted
values and carries a `calibration` block (parameters with value, σ and prior,
the held ones and why, the covariance, singular values, per-observation
residuals before and after, workspaces, frames, date, base config). It is
never written over an existing file or an input (exit 2).

With a calibrated config each command's 3σ is the fitted covariance carried
to the pixel (`pipeline/pointing/uncertainty.py`, the Jacobian of the pixel in
the fitted parameters) plus the mast control error (`errors.control_sigma_deg`,
0.03° by default, or the config's) plus the target's σ, instead of the paper's
flat 0.2°; the sheet says which (`aiming_error.error_model`). A block the
planner asks for (`run --block 1x1`, `aim --block`, or a target's `block`) is
commanded only where that 3σ fits inside it; otherwise the target is refused
by the check `block_3sigma` with both figures. `benchmarks/bench_calibrate.py`
prints the observations, a 3-fold cross-validation of held-back commands
(closed-loop miss, the shift their new frames show, 1×1 windows), the fitted
parameters beside the simulator's truth and the replay (`--mini` on the mini
stations with targets picked on their DEMs, `--build-time` for the sample's
build cost).
"""
