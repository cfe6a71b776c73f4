# A small two-station scenario for fast end-to-end tests of the day pipeline (kill, lock, replay,
# status): 16 x 16 m of terrain, 512-px navcams (tests/data/mini_rover.yaml), 3 pairs at A and
# 4 at B (with a look-back pair).  Built by tests/conftest.py into a cache; the rover config path
# is filled in there.
seed: 77
rover_config: ROVER
site_frame: site_mini
terrain:
  seed: 5
  north_range_m: [-8.0, 8.0]
  east_range_m: [-8.0, 8.0]
  cell_m: 0.02
  rock_density_per_m2: 0.6
  n_craters: 4
station_a_ned_m: [-3.0, -3.0]
station_a_heading_deg: 45.0
drive_to_target: soil_far
drive_stop_m: 3.0
stations:
  - {id: A, sol: 7, sun_azimuth_deg: 120.0, sun_elevation_deg: 40.0, pan_yaw_deg: [40.0, 0.0, -40.0]}
  - {id: B, sol: 8, sun_azimuth_deg: 125.0, sun_elevation_deg: 44.0, pan_yaw_deg: [40.0, 0.0, -40.0, 175.0]}
targets:
  - {id: rock_near, station: A, kind: rock, range_m: 2.6, bearing_deg: -15.0, size_m: 0.3,
     allowed_range_m: [1.5, 6.0], note: "dark rock, near"}
  - {id: soil_mid, station: A, kind: soil, range_m: 3.6, bearing_deg: 20.0, size_m: 0.25,
     allowed_range_m: [1.5, 6.0], note: "bright soil patch"}
  - {id: rock_nav, station: A, kind: rock, range_m: 3.2, bearing_deg: -35.0, size_m: 0.25,
     allowed_range_m: [1.5, 6.0], pick: navcam, note: "picked on a navcam image"}
  - {id: soil_hidden, station: A, kind: soil, range_m: 3.4, bearing_deg: 30.0, size_m: 0.2,
     allowed_range_m: [1.5, 6.0], occluder: true, note: "behind a rock as seen from A"}
  - {id: soil_far, station: A, kind: soil, range_m: 6.8, bearing_deg: 5.0, size_m: 0.3,
     allowed_range_m: [1.5, 4.5], note: "out of range from A: cross-station"}
  - {id: rock_b, station: B, kind: rock, range_m: 2.8, bearing_deg: 25.0, size_m: 0.3,
     allowed_range_m: [1.5, 6.0], note: "picked at B"}
