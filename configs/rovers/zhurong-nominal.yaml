# zhurong-nominal: the planning model of a Zhurong-like rover (SPEC §3).
#
# The paper (Lu et al. 2023) gives no geometry.  Values here are public facts
# where they exist and stated assumptions elsewhere; each is commented.
# Frames: rover X up (normal to the base plate), Y right, Z forward; ground
# under the wheels is at about X = -0.3 m.  Lengths in metres, angles in
# degrees.  T_parent_child = Trans(xyz_m) . Rot(rpy_deg) . Rot(axis, q + zero_offset_deg),
# Rot(rpy) = Rz(yaw) Ry(pitch) Rx(roll).
#
# Survey misalignments ("precision survey", 精测): small rpy terms of
# 0.05-0.5 deg on the mast mount, the yaw and pitch axes and the cameras, and
# joint zero offsets; assumed values of the size a ground survey finds.
name: zhurong-nominal
description: >
  Zhurong-like rover with a deployable two-axis mast carrying the NaTeCam
  stereo pair and the multispectral camera (MSCam).  Geometry assumed from
  public dimensions (2.6 x 3.0 x 1.85 m deployed).
# The rover body (check rover_body: a target inside it is refused, it cannot be
# imaged): a box in the rover frame over the chassis, the deck and the
# deployed solar wings, not the mast.  Assumed from the public 2.6 m (Y) x
# 3.0 m (Z) footprint; from 0.2 m above the ground (X = -0.1, the ground
# clearance; the ground under the wheels is at X = -0.3) to the top of the deck
# (X = 0.35, where the mast stands).
body:
  min_m: [-0.10, -1.30, -1.50]
  max_m: [0.35, 1.30, 1.50]
frames:
  mast_base:
    parent: rover
    # assumed: mount on the front-left of the top deck, 0.65 m above ground
    # (X = 0.35), 0.30 m left of the centreline, 0.95 m ahead of the rover origin
    xyz_m: [0.35, -0.30, 0.95]
    # survey: mount plate misalignment relative to the rover frame
    rpy_deg: [0.12, -0.08, 0.15]
  mast_deploy:
    parent: mast_base
    # assumed: deploy hinge 5 cm forward of the mount reference
    xyz_m: [0.0, 0.0, 0.05]
    # stowed, the mast lies forward (deploy X = rover Z, as in the paper's
    # zero position); the deploy joint raises it by 90 deg about Y so that,
    # deployed, this frame is nominally parallel to the rover frame
    rpy_deg: [0.0, -90.0, 0.0]
    joint: {axis: [0, 1, 0], fixed_deg: 90.0}
  mast_yaw:
    parent: mast_deploy
    # assumed: yaw actuator at the top of a 0.85 m mast tube (along deploy X)
    xyz_m: [0.85, 0.0, 0.0]
    # survey: yaw-axis tilt (pitch/yaw terms tilt the X axis) and clocking
    rpy_deg: [0.15, 0.08, -0.12]
    # yaw about the mast's vertical axis; +yaw turns the head toward rover -Y
    # (left).  Limits assumed: +-175 deg (cable wrap)
    joint: {name: yaw, axis: [1, 0, 0], limits_deg: [-175.0, 175.0], zero_offset_deg: -0.03}
  mast_pitch:
    parent: mast_yaw
    # assumed: pitch axis 0.28 m above the yaw actuator, 4 cm forward of the yaw axis
    xyz_m: [0.28, 0.0, 0.04]
    # survey: pitch-axis non-orthogonality to the yaw axis (roll/yaw terms tilt Y)
    rpy_deg: [0.18, 0.0, -0.09]
    # pitch about the head's Y axis; +pitch looks up.  Limits assumed: +-80 deg
    joint: {name: pitch, axis: [0, 1, 0], limits_deg: [-80.0, 80.0], zero_offset_deg: 0.04}
  mscam:
    parent: mast_pitch
    # MSCam sits between the two NaTeCams (public); assumed 6 cm above the pitch
    # axis, 2 cm right, 13 cm forward: 0.17 m off the yaw axis
    xyz_m: [0.06, 0.02, 0.13]
    # survey: MSCam mounting (body reference vs. head), X up, Y right, Z optical axis
    rpy_deg: [0.21, -0.35, 0.12]
  mscam_optical:
    parent: mscam
    # assumed: perspective centre 4.5 cm ahead of the body reference along the axis.
    # rpy [.., .., 90] turns the body axes (X up, Y right, Z forward) into the
    # optical convention (x right = column, y down = row, z forward); the small
    # terms are the boresight error from the camera's geometric calibration
    xyz_m: [0.0, 0.0, 0.045]
    rpy_deg: [0.08, -0.11, 90.05]
  navcam_left_optical:
    parent: mast_pitch
    # NaTeCam stereo baseline about 0.27 m (public): +-0.135 m about the head
    # centre; assumed 10 cm above the pitch axis and 10 cm forward
    xyz_m: [0.10, -0.135, 0.10]
    rpy_deg: [0.05, -0.10, 90.10]
  navcam_right_optical:
    parent: mast_pitch
    xyz_m: [0.10, 0.135, 0.10]
    rpy_deg: [-0.07, 0.06, 89.92]
cameras:
  mscam:
    frame: mscam_optical
    # 2048 x 2048, 10 bit (public, and the paper); f = 4818 px (the paper)
    width_px: 2048
    height_px: 2048
    fx_px: 4818.0
    fy_px: 4818.0
    cx_px: 1023.5
    cy_px: 1023.5
    # assumed: a mild radial distortion, as a long-focus lens has
    distortion: [-0.031, 0.12, 0.0, 0.0, 0.0]
    bit_depth: 10
    # 8 x 8 grid of 256-px windows (the paper); default block 2 x 3 windows
    # = 512 x 768 px, about 6 x 9 deg (the paper's window)
    roi: {window_px: 256, block_windows: [2, 3]}
    # minimum imaging distance 1.5 m (public)
    min_range_m: 1.5
    # the eight bands (public)
    bands_nm: [480, 525, 650, 700, 800, 900, 950, 1000]
  navcam_left:
    frame: navcam_left_optical
    # NaTeCam 2048 x 2048, FOV about 46.5 deg (public): f = 1024 / tan(23.25 deg) px
    width_px: 2048
    height_px: 2048
    fx_px: 2383.9
    fy_px: 2383.9
    cx_px: 1023.5
    cy_px: 1023.5
    # assumed: typical wide-angle radial distortion and tiny decentring
    distortion: [-0.045, 0.018, 0.0001, -0.0002, 0.0]
    bit_depth: 8
  navcam_right:
    frame: navcam_right_optical
    width_px: 2048
    height_px: 2048
    fx_px: 2383.9
    fy_px: 2383.9
    cx_px: 1023.5
    cy_px: 1023.5
    distortion: [-0.043, 0.017, -0.0001, 0.0001, 0.0]
    bit_depth: 8
