# The embedded sample: two synthetic stations A and B on one seeded terrain.
# `mastaim sample` (and `make demo`, and the tests) build sample_data/build/{A,B}
# from this file on first use and cache them; the build is deterministic.
seed: 2026
rover_config: zhurong-nominal
site_frame: site_sample
terrain:
  seed: 7
  north_range_m: [-24.0, 24.0]
  east_range_m: [-24.0, 24.0]
  cell_m: 0.02
station_a_ned_m: [-8.0, -4.0]
station_a_heading_deg: 30.0
drive_to_target: soil_altair
drive_stop_m: 4.5
stations:
  - {id: A, sol: 41, sun_azimuth_deg: 115.0, sun_elevation_deg: 42.0}
  # B also looks back toward A (yaw 170 deg): the look-back pair the displacement needs
  - {id: B, sol: 42, sun_azimuth_deg: 122.0, sun_elevation_deg: 45.0, pan_yaw_deg: [80.0, 40.0, 0.0, -40.0, -80.0, 170.0]}
targets:
  - {id: rock_vega, station: A, kind: rock, range_m: 3.0, bearing_deg: -20.0, size_m: 0.35,
     allowed_range_m: [1.5, 6.0], note: "dark rock, near"}
  - {id: soil_lyra, station: A, kind: soil, range_m: 5.5, bearing_deg: 35.0, size_m: 0.25,
     allowed_range_m: [1.5, 8.0], note: "bright soil patch"}
  - {id: rock_deneb, station: A, kind: rock, range_m: 8.0, bearing_deg: -50.0, size_m: 0.5,
     allowed_range_m: [1.5, 10.0], note: "large rock"}
  - {id: rock_rigel, station: A, kind: rock, range_m: 4.5, bearing_deg: 70.0, size_m: 0.25,
     allowed_range_m: [1.5, 8.0], pick: navcam, note: "picked on a navcam image"}
  - {id: soil_hidden, station: A, kind: soil, range_m: 6.5, bearing_deg: 55.0, size_m: 0.2,
     allowed_range_m: [1.5, 10.0], occluder: true, note: "behind a rock as seen from A"}
  - {id: soil_altair, station: A, kind: soil, range_m: 10.98, bearing_deg: 7.95, size_m: 0.3,
     allowed_range_m: [1.5, 6.0], note: "out of range from A: cross-station"}
  - {id: rock_castor, station: B, kind: rock, range_m: 3.5, bearing_deg: -30.0, size_m: 0.3,
     allowed_range_m: [1.5, 6.0], note: "picked at B"}
  # more targets, spread in yaw, range and pitch: enough commanded frames (>= 12 over A and B)
  # for the calibration refinement (mastaim calibrate) to fit and hold some back
  - {id: rock_sirius, station: A, kind: rock, range_m: 3.8, bearing_deg: 15.0, size_m: 0.3,
     allowed_range_m: [1.5, 8.0], note: "rock ahead, slightly right"}
  - {id: soil_vela, station: A, kind: soil, range_m: 4.2, bearing_deg: -75.0, size_m: 0.3,
     allowed_range_m: [1.5, 8.0], note: "soil patch far left"}
  - {id: rock_mira, station: A, kind: rock, range_m: 6.5, bearing_deg: -30.0, size_m: 0.4,
     allowed_range_m: [1.5, 10.0], note: "rock, mid range"}
  - {id: soil_carina, station: A, kind: soil, range_m: 2.6, bearing_deg: 50.0, size_m: 0.25,
     allowed_range_m: [1.5, 6.0], note: "soil patch, near right"}
  - {id: soil_pollux, station: B, kind: soil, range_m: 4.5, bearing_deg: 25.0, size_m: 0.3,
     allowed_range_m: [1.5, 8.0], note: "soil patch at B"}
  - {id: rock_spica, station: B, kind: rock, range_m: 5.5, bearing_deg: -60.0, size_m: 0.35,
     allowed_range_m: [1.5, 8.0], note: "rock, left of B"}
  - {id: rock_hadar, station: B, kind: rock, range_m: 2.8, bearing_deg: 60.0, size_m: 0.3,
     allowed_range_m: [1.5, 6.0], note: "near rock, right of B"}
  - {id: soil_ara, station: B, kind: soil, range_m: 6.5, bearing_deg: -15.0, size_m: 0.3,
     allowed_range_m: [1.5, 9.0], note: "soil patch, far at B"}
  - {id: rock_altais, station: A, kind: rock, range_m: 5.0, bearing_deg: -8.0, size_m: 0.3,
     allowed_range_m: [1.5, 8.0], note: "rock ahead"}
  - {id: soil_hydra, station: A, kind: soil, range_m: 3.4, bearing_deg: -42.0, size_m: 0.25,
     allowed_range_m: [1.5, 6.0], note: "soil patch, near left"}
  - {id: rock_antares, station: A, kind: rock, range_m: 4.8, bearing_deg: 88.0, size_m: 0.35,
     allowed_range_m: [1.5, 8.0], note: "rock, right"}
  - {id: rock_naos, station: B, kind: rock, range_m: 4.0, bearing_deg: 85.0, size_m: 0.3,
     allowed_range_m: [1.5, 8.0], note: "rock, far right of B"}
  - {id: soil_mimosa, station: B, kind: soil, range_m: 3.2, bearing_deg: -5.0, size_m: 0.3,
     allowed_range_m: [1.5, 6.0], note: "soil patch ahead of B"}
  - {id: rock_alnair, station: B, kind: rock, range_m: 6.0, bearing_deg: 40.0, size_m: 0.35,
     allowed_range_m: [1.5, 9.0], note: "rock, far right at B"}
