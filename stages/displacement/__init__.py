"""Cross-station displacement (SPEC §7): the rover's motion between two stations from shared features.

How the displacement is measured

At the next station the displacement is measured (`stages/displacement/`):
the pairs of the two stations are chosen by predicted shared ground (each
pair's stereo footprint under the odometry prior, counted where SIFT can
match the view change), SIFT (each station's `features` stage product: its
keypoints with their 3-D points, computed once per station, on two processes
when the CPUs are idle; extracted here only for a previous workspace made
without it) is matched without a window on those pairs (FLANN kd-trees) and a
4-DoF RANSAC on 3-D-3-D correspondences gives
a robust first estimate from the wide prior, then guided matching in windows
set by that estimate's sigma (a ratio test twice the window wide), a rigid gate on the matches whose point covariances include the
calibration's (a pair at another mast angle is shifted by it), each of B's
keypoints moved onto A's spot (A's patch resampled through the local ground
plane's affine between the two views -- A's DEM normal -- and matched by
Lucas-Kanade, B's disparity refined again there: SIFT finds a spot again
under a view change only to about a pixel), and a bundle
adjustment (B's pose, the shared
points observed as rectified u, v, disparity -- each keypoint's u, v sigma
growing with its SIFT scale, from 16 000 keypoints per 2048-px image -- the IMU's pitch/roll as a
prior, and the calibration the images cannot see -- mast mounts, encoders,
stereo disparity bias and scale -- as nuisance with their known sigmas, so
the covariance holds them). Gates (shared ground, inliers, their spread in
range and bearing, pose sigma, reprojection RMS, agreement with the prior)
refuse with exit 3 rather than hand over a wrong pose; every attempt, passed
or not, is written to `WS/stages/displacement/displacement.json` with its
estimate, gates (value, threshold) and pairs, and shown by `mastaim status`
and the report (settings: `displacement:` in the settings file). The handed-over
target is re-localised on the new station's DEM (heights fused by their
sigma) before it is aimed, and the out-of-range advice prescribes the navcam
pairs to take at the next station (look-back pairs toward the shared ground).
The
catalogue keeps each target's id and history from station to station.
`benchmarks/bench_displacement.py` prints sample B's displacement time and
errors against another checkout's code, alternating;
`benchmarks/bench_flows.py` prints the displacement error and every sample
target's simulated miss for the production and the naive solver;
`benchmarks/bench_handoff.py` the hand-off on seeded scenarios of two terrain
kinds (traverse 5-12 m, odometry error 3-12 %), with NEES against its chi-square bounds;
`benchmarks/bench_handoff_floor.py` what the rover's survey and encoder errors alone cost on
those stations (exact matches), and with `--terms` which calibration term sets that floor.

May import: the core only (never another stage, a tool or the app).
"""
