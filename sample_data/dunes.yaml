# A second synthetic scene, of another terrain type than the sample: an 8.5 deg slope
# covered with dunes (0.45 m, 7 m apart), few craters, sparse large rocks; the rover
# stands pitched 8.6 deg and rolled -5.8 deg (slope plus dune) and takes 8 pairs all around,
# looking up enough (pan pitch -24 deg) that the far frames show the horizon and sky.
# Built like the sample (ensure_scene("dunes") -> sample_data/build_dunes/A); only
# station A is rendered.  Used by the terrain tests and benchmarks/bench_terrain.py.
seed: 4711
rover_config: zhurong-nominal
site_frame: site_dunes
terrain:
  seed: 23
  north_range_m: [-24.0, 24.0]
  east_range_m: [-24.0, 24.0]
  cell_m: 0.02
  slope_deg: 8.5
  slope_azimuth_deg: 0.0
  relief_m: 0.08
  n_craters: 3
  rock_density_per_m2: 0.03
  rock_min_m: 0.2
  rock_max_m: 1.1
  rock_power: 1.8
  base_albedo: 0.26
  detail_contrast: 0.24
  dune_height_m: 0.45
  dune_wavelength_m: 7.0
  dune_azimuth_deg: 110.0
station_a_ned_m: [2.0, -3.0]
station_a_heading_deg: -50.0
drive_to_target: rock_far
drive_stop_m: 4.0
stations:
  - {id: A, sol: 77, sun_azimuth_deg: 250.0, sun_elevation_deg: 35.0,
     pan_yaw_deg: [-157.5, -112.5, -67.5, -22.5, 22.5, 67.5, 112.5, 157.5], pan_pitch_deg: -24.0}
targets:
  - {id: rock_ara, station: A, kind: rock, range_m: 3.5, bearing_deg: 15.0, size_m: 0.4,
     allowed_range_m: [1.5, 6.0], note: "rock on the stoss side"}
  - {id: soil_lupus, station: A, kind: soil, range_m: 6.0, bearing_deg: -60.0, size_m: 0.25,
     allowed_range_m: [1.5, 8.0], note: "bright soil, uphill left"}
  - {id: soil_norma, station: A, kind: soil, range_m: 5.0, bearing_deg: 150.0, size_m: 0.25,
     allowed_range_m: [1.5, 8.0], note: "soil behind the rover, downhill"}
  - {id: rock_pavo, station: A, kind: rock, range_m: 7.5, bearing_deg: 100.0, size_m: 0.6,
     allowed_range_m: [1.5, 10.0], note: "large rock, right"}
  - {id: soil_hidden2, station: A, kind: soil, range_m: 6.0, bearing_deg: -120.0, size_m: 0.2,
     allowed_range_m: [1.5, 10.0], occluder: true, note: "behind a rock as seen from A"}
  - {id: rock_far, station: A, kind: rock, range_m: 12.0, bearing_deg: -10.0, size_m: 0.5,
     allowed_range_m: [1.5, 6.0], note: "out of range from A"}
