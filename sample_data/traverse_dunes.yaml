# A simulated traverse over dunes on an 8.5 deg slope (the second terrain type; the terrain of sample_data/dunes.yaml):
# 9 stations, 59 m, up and across the slope and back down to A's and B's ground at I (3.6 m from B, turned to face
# as B did); the wheel slip grows with the slope driven.  Each station has its forward pan, two look-back pairs and,
# where the next drive turns more than 30 deg, a pair toward it (mast yaw positive to the left).  rock_far is catalogued at A and first in reach at I.  512-px navcams
# (tests/data/mini_rover.yaml, resolved from the repository root by benchmarks/bench_traverse.py).
seed: 4040
rover_config: tests/data/mini_rover.yaml
site_frame: site_dunes
terrain:
  seed: 23
  north_range_m: [-20.0, 17.0]
  east_range_m: [-17.0, 14.0]
  cell_m: 0.025
  slope_deg: 8.5
  slope_azimuth_deg: 0.0
  relief_m: 0.08
  n_craters: 3
  rock_density_per_m2: 0.05
  rock_min_m: 0.2
  rock_max_m: 1.1
  rock_power: 1.8
  base_albedo: 0.26
  detail_contrast: 0.24
  dune_height_m: 0.45
  dune_wavelength_m: 7.0
  dune_azimuth_deg: 110.0
drift:
  slip_frac: 0.03
  slip_frac_per_deg: 0.012
  heading_drift_deg_per_m: 0.05
  heading_noise_deg: 0.25
  # the 1-sigma each station states for its drive, from this drift model: the largest drive's modelled
  # error (slip 3 % + 1.2 %/deg of the slope driven: 4.4-12.5 % of the drive here; the heading:
  # the drift per metre times the drive, 0.3-0.4 deg, with the noise), rounded up (the NEES of the
  # stations that rest on odometry alone depends on it)
  position_sigma_frac: 0.13
  heading_sigma_deg: 0.5
stations:
  - {id: A, sol: 200, ned_m: [-14.0, 8.0], heading_deg: 336.8, sun_azimuth_deg: 250.0, sun_elevation_deg: 35.0,
     pan_yaw_deg: [40.0, 0.0, -40.0]}
  - {id: B, sol: 201, ned_m: [-7.0, 5.0], heading_deg: 336.8, sun_azimuth_deg: 248.0, sun_elevation_deg: 36.0,
     pan_yaw_deg: [40.0, 0.0, -40.0, 160.0, -160.0]}
  - {id: C, sol: 202, ned_m: [0.0, 3.0], heading_deg: 344.1, sun_azimuth_deg: 246.0, sun_elevation_deg: 37.0,
     pan_yaw_deg: [40.0, 0.0, -40.0, 160.0, -160.0]}
  - {id: D, sol: 203, ned_m: [7.0, 0.0], heading_deg: 336.8, sun_azimuth_deg: 244.0, sun_elevation_deg: 38.0,
     pan_yaw_deg: [40.0, 0.0, -40.0, 160.0, -160.0, 33.0]}
  - {id: E, sol: 204, ned_m: [11.0, -6.0], heading_deg: 303.7, sun_azimuth_deg: 242.0, sun_elevation_deg: 39.0,
     pan_yaw_deg: [40.0, 0.0, -40.0, 160.0, -160.0, 84.0]}
  - {id: F, sol: 205, ned_m: [5.0, -11.0], heading_deg: 219.8, sun_azimuth_deg: 240.0, sun_elevation_deg: 40.0,
     pan_yaw_deg: [40.0, 0.0, -40.0, 160.0, -160.0, 63.0]}
  - {id: G, sol: 206, ned_m: [-2.0, -8.0], heading_deg: 156.8, sun_azimuth_deg: 238.0, sun_elevation_deg: 41.0,
     pan_yaw_deg: [40.0, 0.0, -40.0, 160.0, -160.0]}
  - {id: H, sol: 207, ned_m: [-8.0, -3.0], heading_deg: 140.2, sun_azimuth_deg: 236.0, sun_elevation_deg: 42.0,
     pan_yaw_deg: [40.0, 0.0, -40.0, 160.0, -160.0, 32.0]}
  - {id: I, sol: 208, ned_m: [-10.0, 3.0], heading_deg: 336.8, sun_azimuth_deg: 234.0, sun_elevation_deg: 43.0,
     pan_yaw_deg: [40.0, 0.0, -40.0, 48.0, 78.0]}
targets:
  - {id: rock_a, station: A, kind: rock, range_m: 3.0, bearing_deg: 15.0, size_m: 0.4, allowed_range_m: [1.5, 6.0]}
  - {id: rock_far, station: A, kind: rock, range_m: 6.3, bearing_deg: -45.0, size_m: 0.4, allowed_range_m: [1.5, 4.5],
     note: "catalogued at A, out of reach until I"}
  - {id: rock_e, station: E, kind: rock, range_m: 3.0, bearing_deg: 10.0, size_m: 0.4, allowed_range_m: [1.5, 6.0]}
