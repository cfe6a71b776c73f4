# A chain of three small stations for the traverse tests: the mini scenario's terrain and 512-px navcams, A then
# B 3.2 m on, then C 3.0 m further on the same heading; each later station has a look-back pair. A catalogues
# soil_far (in reach from B), B catalogues rock_bc (in reach from C).  The rover config path is filled in by
# the test.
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
stations:
  - {id: A, sol: 7, ned_m: [-3.0, -3.0], heading_deg: 45.0, sun_azimuth_deg: 120.0, sun_elevation_deg: 40.0,
     pan_yaw_deg: [40.0, 0.0, -40.0]}
  - {id: B, sol: 8, ned_m: [-0.74, -0.74], heading_deg: 45.0, sun_azimuth_deg: 125.0, sun_elevation_deg: 44.0,
     pan_yaw_deg: [40.0, 0.0, -40.0, 175.0]}
  - {id: C, sol: 9, ned_m: [1.38, 1.38], heading_deg: 45.0, sun_azimuth_deg: 130.0, sun_elevation_deg: 46.0,
     pan_yaw_deg: [40.0, 0.0, -40.0, 175.0]}
targets:
  - {id: rock_near, station: A, kind: rock, range_m: 2.6, bearing_deg: -15.0, size_m: 0.3,
     allowed_range_m: [1.5, 6.0], note: "dark rock, near"}
  - {id: soil_far, station: A, kind: soil, range_m: 6.8, bearing_deg: 5.0, size_m: 0.3,
     allowed_range_m: [1.5, 4.5], note: "out of range from A: handed to B"}
  - {id: rock_b, station: B, kind: rock, range_m: 2.8, bearing_deg: 25.0, size_m: 0.3,
     allowed_range_m: [1.5, 6.0], note: "picked at B"}
  - {id: rock_bc, station: B, kind: rock, range_m: 6.2, bearing_deg: -8.0, size_m: 0.3,
     allowed_range_m: [1.5, 4.5], note: "out of range from B: handed to C"}
