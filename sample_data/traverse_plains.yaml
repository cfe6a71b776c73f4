# A simulated traverse on plains (issue 30; pipeline/tools/simulator/traverse.py): 9 stations, 64 m, a loop that
# comes back to A's ground at I (3 m ahead of A, facing north as A did), odometry drifting as rovers' does (wheel
# slip growing with the slope driven, a heading drift per metre).  Each station has its forward pan, two look-back
# pairs toward the previous station and, where the next drive turns more than 30 deg, a pair toward it (mast yaw
# is positive to the left, headings clockwise; the pairs
# the next-station advice prescribes).  soil_far is catalogued at A and first in reach at H, seven stations later.  512-px navcams (the test rover,
# tests/data/mini_rover.yaml, resolved from the repository root by benchmarks/bench_traverse.py).
seed: 3030
rover_config: tests/data/mini_rover.yaml
site_frame: site_plains
terrain:
  seed: 31
  north_range_m: [-22.0, 14.0]
  east_range_m: [-19.0, 14.0]
  cell_m: 0.025
  slope_deg: 3.0
  slope_azimuth_deg: 60.0
  relief_m: 0.15
  n_craters: 10
  rock_density_per_m2: 0.5
drift:
  slip_frac: 0.04
  slip_frac_per_deg: 0.01
  heading_drift_deg_per_m: 0.04
  heading_noise_deg: 0.2
  # the 1-sigma each station states for its drive, from this drift model: the largest drive's modelled
  # error (slip 4 % + 1 %/deg of the slope driven: 4.2-8.1 % of the drive here; the heading:
  # the drift per metre times the drive, 0.3-0.4 deg, with the noise), rounded up (the NEES of the
  # stations that rest on odometry alone depends on it)
  position_sigma_frac: 0.08
  heading_sigma_deg: 0.5
stations:
  - {id: A, sol: 100, ned_m: [-16.0, -12.0], heading_deg: 0.0, sun_azimuth_deg: 120.0, sun_elevation_deg: 40.0,
     pan_yaw_deg: [40.0, 0.0, -40.0]}
  - {id: B, sol: 101, ned_m: [-8.0, -12.0], heading_deg: 0.0, sun_azimuth_deg: 122.0, sun_elevation_deg: 41.0,
     pan_yaw_deg: [40.0, 0.0, -40.0, 160.0, -160.0]}
  - {id: C, sol: 102, ned_m: [0.0, -11.0], heading_deg: 7.1, sun_azimuth_deg: 124.0, sun_elevation_deg: 42.0,
     pan_yaw_deg: [40.0, 0.0, -40.0, 160.0, -160.0, -33.0]}
  - {id: D, sol: 103, ned_m: [6.0, -6.0], heading_deg: 39.8, sun_azimuth_deg: 126.0, sun_elevation_deg: 43.0,
     pan_yaw_deg: [40.0, 0.0, -40.0, 160.0, -160.0, -43.0]}
  - {id: E, sol: 104, ned_m: [7.0, 2.0], heading_deg: 82.9, sun_azimuth_deg: 128.0, sun_elevation_deg: 44.0,
     pan_yaw_deg: [40.0, 0.0, -40.0, 160.0, -160.0, -57.0]}
  - {id: F, sol: 105, ned_m: [1.0, 7.0], heading_deg: 140.2, sun_azimuth_deg: 130.0, sun_elevation_deg: 45.0,
     pan_yaw_deg: [40.0, 0.0, -40.0, 160.0, -160.0, -70.0]}
  - {id: G, sol: 106, ned_m: [-6.0, 3.0], heading_deg: 209.7, sun_azimuth_deg: 132.0, sun_elevation_deg: 46.0,
     pan_yaw_deg: [40.0, 0.0, -40.0, 160.0, -160.0]}
  - {id: H, sol: 107, ned_m: [-11.0, -5.0], heading_deg: 238.0, sun_azimuth_deg: 134.0, sun_elevation_deg: 47.0,
     pan_yaw_deg: [40.0, 0.0, -40.0, 160.0, -160.0]}
  - {id: I, sol: 108, ned_m: [-13.0, -11.5], heading_deg: 0.0, sun_azimuth_deg: 136.0, sun_elevation_deg: 48.0,
     pan_yaw_deg: [40.0, 0.0, -40.0, -73.0, -103.0]}
targets:
  - {id: rock_a, station: A, kind: rock, range_m: 2.6, bearing_deg: -15.0, size_m: 0.3, allowed_range_m: [1.5, 6.0]}
  - {id: soil_far, station: A, kind: soil, range_m: 8.0, bearing_deg: 38.0, size_m: 0.3, allowed_range_m: [1.5, 4.5],
     note: "catalogued at A, out of reach until H"}
  - {id: rock_d, station: D, kind: rock, range_m: 3.0, bearing_deg: 20.0, size_m: 0.3, allowed_range_m: [1.5, 6.0]}
  - {id: rock_f, station: F, kind: rock, range_m: 2.8, bearing_deg: -20.0, size_m: 0.3, allowed_range_m: [1.5, 6.0]}
