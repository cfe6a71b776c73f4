# Example targets for `mastaim aim --targets` and the interim `make demo`.
# Coordinates in the rover frame (X up, Y right, Z forward; ground near X = -0.3 m)
# or in the site frame (NED) with the rover pose below.
rover_pose:
  position_ned_m: [12.40, -3.10, 0.00]
  heading_deg: 35.0
  pitch_deg: 2.1
  roll_deg: -1.4
targets:
  - id: rock_near
    rover_m: [-0.20, 0.60, 3.20]
    range_m: [1.5, 6.0]
    bands_nm: [480, 525, 650, 700, 800, 900, 950, 1000]
    note: a 20 cm rock ahead, slightly right
  - id: soil_left
    rover_m: [-0.30, -2.40, 4.50]
    range_m: [1.5, 8.0]
    block: {rows: 2, cols: 3, top_left_window: 19}
    note: a bright soil patch, aimed into an upper-left block
  - id: rock_site
    site_ned_m: [17.00, 1.20, 0.25]
    range_m: [1.5, 10.0]
    sigma_m: 0.05
    note: picked by site coordinates
  - id: far_outcrop
    rover_m: [-0.10, 3.00, 14.00]
    range_m: [1.5, 8.0]
    note: beyond the allowed range from here (cross-station flow)
