# msl-curiosity: Curiosity's Remote Sensing Mast (RSM) and Navcams (left A, B; right B), fitted to flight labels.
#
# Written by `python -m pipeline.tools.labels.fit` from the PDS3 labels of
# MSL-M-NAVCAM-2-EDR-V1.0 (1561 NAV_LEFT_A/B frames, 44 sols); see `provenance`.
# Frames: our root `rover` (X up, Y right, Z forward); `rover_nav` is MSL's
# ROVER_NAV_FRAME (X forward, Y right, Z down) at the rover origin; the labels'
# camera models are in ROVER_NAV_FRAME.
#
# Where the labels' angles enter: the joint `azimuth` (frame rsm_azimuth, about
# rover_nav +Z = down, so +azimuth turns clockwise seen from above) takes
# AZIMUTH-MEASURED, the joint `elevation` (frame rsm_elevation, about its +Y,
# +elevation looks up) takes ELEVATION-MEASURED, both converted rad -> deg.
# T_parent_child = Trans(xyz_m) . Rot(rpy_deg) . Rot(axis, q + zero_offset_deg).
# Measured vs requested: the labels' REQUESTED angles are what was commanded;
# the encoders (MEASURED) sit 0.24-0.29 deg rms (max 0.37) away from them,
# mostly a systematic offset (elevation -0.24 deg; azimuth -0.30 deg after a
# positive move, -0.11..-0.13 deg after a negative one, like backlash) with a
# random part of 0.015-0.04 deg; a chain refitted to the REQUESTED angles
# still misses by 0.05-0.10 deg rms on held-back sols
# (configs/mast_control/msl-rsm-navcam.yaml, benchmarks/bench_real_cameras.py).
# This config is fitted with the MEASURED angles, so it predicts where a camera
# looked given the encoders; a plan that uplinks angles must add the control
# error (or model its bias) in its error budget, in place of the paper's
# 0.2 deg (1 sigma) per axis.
#
# Cameras: one per string, CAHVOR in the camera's own frame (a = z; c_m = 0
# for A, a few micrometres for B): the median of the fit labels' models for
# the 256x256 frames (4x4 summed).  String B's flight models are
# temperature-compensated: its principal point moves ~0.27 px over
# -29..+4 degC and its centre ~5 um/degC; `thermal` gives C, H and V linear in
# the CCD temperature (the label's B_LEFT_NAV_CCD):
# RoverModel.camera(name, temperature_degc=T).
# Right Navcams (navcam_right_b; no right-A label in the data): fixed below
# rsm_elevation, their mount the right label's pose carried through the fitted
# chain at its measured angles (add_right_cameras; provenance.right_cameras);
# intrinsics the label's, summed 4x4; no thermal model (one label, one temperature).
# Full frames (1024 px): RoverModel.camera(name).upscaled(4); the summing
# convention is pixel centres: x_full = 4 x_summed + 1.5 (CahvorCamera.upscaled),
# which the 1024-px flight labels confirm to 0.01 px (a corner convention would be 0.375 px off).
# The aim camera is unset: Curiosity carries no MSCam in this config.
name: msl-curiosity
frames:
  rover_nav:
    parent: rover
    xyz_m: [0.0, 0.0, 0.0]
    rpy_deg: [0.0, -90.0, 0.0]
  rsm_azimuth:
    parent: rover_nav
    xyz_m: [0.8039959446624974, 0.5594195940558284, -1.4060755936277802]
    rpy_deg: [-2.54786547300183e-05, 0.057290698041214616, 180.0]
    joint:
      name: azimuth
      axis: [0, 0, 1]
      limits_deg: [0.0, 360.0]
      zero_offset_deg: 0.0
  rsm_elevation:
    parent: rsm_azimuth
    xyz_m: [-0.000447921409308151, -0.014052967311086231, -0.5]
    rpy_deg: [0.0, -90.0, -1.2604277090505591]
    joint:
      name: elevation
      axis: [0, 1, 0]
      limits_deg: [0.0, 180.0]
      zero_offset_deg: 0.0007382174926891565
  navcam_left_a:
    parent: rsm_elevation
    xyz_m: [0.11565554837318871, -0.2002990755680201, -0.08000708860128562]
    rpy_deg: [88.80664473202927, 0.4047222419366508, 90.52434970936596]
  navcam_left_b:
    parent: rsm_elevation
    xyz_m: [0.1149672979611269, -0.2, -0.03194173473165352]
    rpy_deg: [89.33991048712417, 0.02589196525192755, 89.96765139425476]
  navcam_right_b:
    parent: rsm_elevation
    xyz_m: [0.1154440917683155, 0.2232259955877971, -0.03216968931291175]
    rpy_deg: [88.7060368244715, 0.28830560325110627, 90.00357008648635]
cameras:
  navcam_left_a:
    model: cahvor
    frame: navcam_left_a
    width_px: 256
    height_px: 256
    c_m: [0.0, 0.0, 0.0]
    a: [0.0, 0.0, 1.0]
    h_px: [306.5820998892011, 1.11667853325925e-15, 125.48832667166708]
    v_px: [-0.04596880094487584, 306.5027497018545, 126.2487585931105]
    o: [0.016403416804478273, -0.0024115700314225716, 0.999862546676853]
    r: [0.000274, -0.004951, 0.021485]
  navcam_left_b:
    model: cahvor
    frame: navcam_left_b
    width_px: 256
    height_px: 256
    c_m: [2.07978036942748e-05, -9.710048534224541e-09, -2.9196758561228874e-06]
    a: [0.0, 0.0, 1.0]
    h_px: [306.182739703158, -2.6894016347615752e-17, 126.30962001923804]
    v_px: [-0.015162134976565877, 306.2113668952143, 125.26630240476123]
    o: [-2.999914527889348e-06, -5.439144736588223e-09, 0.9999999999955003]
    r: [0.0, 0.000127159, 0.006381909999999999]
    thermal:
      reference_degc: -19.1
      dh_px_per_degc: [-0.00021294490684311483, 1.5144527903386787e-17, 0.0078763410818734]
      dv_px_per_degc: [0.00023418689146833608, -0.0001750562370437222, -0.0073300297321102085]
      range_degc: [-29.4955, 4.36337]
      dc_m_per_degc: [-5.138383525606266e-06, 1.1464086011522913e-09, 6.917409424402683e-07]
  navcam_right_b:
    model: cahvor
    frame: navcam_right_b
    width_px: 256
    height_px: 256
    c_m: [0.0, 0.0, 0.0]
    a: [0.0, 0.0, 1.0]
    h_px: [305.0810688483961, -4.6558415377715185e-15, 126.976161028552]
    v_px: [0.009486465446685757, 304.98581153599235, 128.94211427263448]
    o: [-0.0006203821040183483, 0.0036788986755800384, 0.9999930403910718]
    r: [1.33978e-05, 0.00183708, -0.0057961]
mast: {pan_joint: azimuth, tilt_joint: elevation}
provenance:
  fitted_by: pipeline.tools.labels.fit.fit_msl (pipeline.rover.fitting.fit, soft-L1 robust least squares)
  date_utc: '2026-12-13T18:44:51Z'
  data_set: MSL-M-NAVCAM-2-EDR-V1.0 (Maki 2013), labels of ../shared/real/msl_navcam
  observations: camera pose per label (C, A, H' of the label CAHVOR in ROVER_NAV_FRAME) at AZIMUTH-MEASURED/ELEVATION-MEASURED
  fit_sols: [26, 41, 42, 50, 55, 60, 100, 123, 130, 163, 164, 340, 377, 388, 515, 527, 547, 548, 559, 568, 574, 588, 669,
    688, 733, 735, 797, 960, 995]
  validation_sols: [38, 45, 56, 121, 147, 344, 438, 538, 555, 569, 603, 714, 794, 987, 2218]
  n_fit_labels: 1010
  n_validation_labels: 551
  fit:
    after: {position_rms_m: 4.8330878553109236e-05, position_max_m: 9.82329945174178e-05, rotation_rms_deg: 0.0005138817794306703,
      rotation_max_deg: 0.0010572471100446527, n_pose: 1010}
    validation_after: {position_rms_m: 4.395496247950675e-05, position_max_m: 8.342090605379601e-05, rotation_rms_deg: 0.0004790172024925629,
      rotation_max_deg: 0.0009112714720107462, n_pose: 551}
  parameters:
  - {name: 'frames.rsm_azimuth.xyz_m[0]', group: lever_arms, value: 0.8039959446624974, sigma: 4.810842596688328e-07, held: false}
  - {name: 'frames.rsm_azimuth.xyz_m[1]', group: lever_arms, value: 0.5594195940558284, sigma: 4.86478424434797e-07, held: false}
  - {name: 'frames.rsm_azimuth.xyz_m[2]', group: lever_arms, value: -1.4060755936277802, sigma: 4.270807093839978e-06, held: false}
  - {name: 'frames.rsm_elevation.xyz_m[0]', group: lever_arms, value: -0.000447921409308151, sigma: 4.2205654863852325e-06,
    held: false}
  - {name: 'frames.rsm_elevation.xyz_m[1]', group: lever_arms, value: -0.014052967311086231, sigma: 4.976761689585213e-07,
    held: false}
  - {name: 'frames.navcam_left_a.xyz_m[0]', group: lever_arms, value: 0.11565554837318871, sigma: 0.0004470534592833849, held: false}
  - {name: 'frames.navcam_left_a.xyz_m[1]', group: lever_arms, value: -0.2002990755680201, sigma: 8.8573622024644e-07, held: false}
  - {name: 'frames.navcam_left_a.xyz_m[2]', group: lever_arms, value: -0.08000708860128562, sigma: 0.0006462768356321543,
    held: false}
  - {name: 'frames.navcam_left_b.xyz_m[0]', group: lever_arms, value: 0.1149672979611269, sigma: 0.00017849791983444845, held: false}
  - {name: 'frames.navcam_left_b.xyz_m[2]', group: lever_arms, value: -0.03194173473165352, sigma: 0.0006424248686698399,
    held: false}
  - {name: 'frames.rsm_azimuth.rpy_deg[0]', group: pan_axis, value: -2.54786547300183e-05, sigma: 9.139687906981744e-06, held: false}
  - {name: 'frames.rsm_azimuth.rpy_deg[1]', group: pan_axis, value: 0.057290698041214616, sigma: 9.172079231144743e-06, held: false}
  - {name: frames.rsm_elevation.joint.zero_offset_deg, group: zero_offsets, value: 0.0007382174926891565, sigma: 0.32016467246559205,
    held: false}
  - {name: 'frames.navcam_left_a.rpy_deg[0]', group: camera_rotation, value: 88.80664473202927, sigma: 0.32015915704976167,
    held: false}
  - {name: 'frames.navcam_left_a.rpy_deg[1]', group: camera_rotation, value: 0.4047222419366508, sigma: 0.00293008199563109,
    held: false}
  - {name: 'frames.navcam_left_a.rpy_deg[2]', group: camera_rotation, value: 90.52434970936596, sigma: 0.0022612116293940525,
    held: false}
  - {name: 'frames.navcam_left_b.rpy_deg[0]', group: camera_rotation, value: 89.33991048712417, sigma: 0.3201645542087775,
    held: false}
  - {name: 'frames.navcam_left_b.rpy_deg[1]', group: camera_rotation, value: 0.02589196525192755, sigma: 0.00018084604271348845,
    held: false}
  - {name: 'frames.navcam_left_b.rpy_deg[2]', group: camera_rotation, value: 89.96765139425476, sigma: 0.00014475657070562754,
    held: false}
  - {name: 'frames.rsm_elevation.xyz_m[2]', group: lever_arms, value: null, sigma: 0.5, held: true}
  - {name: 'frames.navcam_left_b.xyz_m[1]', group: lever_arms, value: null, sigma: 0.5, held: true}
  - {name: 'frames.rsm_elevation.rpy_deg[2]', group: tilt_axis, value: null, sigma: 3.0, held: true}
  - {name: frames.rsm_azimuth.joint.zero_offset_deg, group: zero_offsets, value: null, sigma: 3.0, held: true}
  - {name: 'frames.rsm_elevation.rpy_deg[0]', group: tilt_axis, value: null, sigma: 3.0, held: true}
  held_unobservable: ['frames.rsm_elevation.xyz_m[2]', 'frames.navcam_left_b.xyz_m[1]', 'frames.rsm_elevation.rpy_deg[2]',
    frames.rsm_azimuth.joint.zero_offset_deg, 'frames.rsm_elevation.rpy_deg[0]']
  singular_values: [529706.4316882573, 495606.2466644911, 466684.0621331461, 191753.30940280433, 184296.51927393588, 180686.66954523377,
    148927.10529962232, 147645.38581906233, 133931.7507440032, 131224.2438555244, 117888.0949216652, 57202.284119095806, 54299.7281193067,
    44883.35352893262, 40202.03818881539, 30710.484030859672, 14257.945120687435, 13184.281211778056, 4431.269179229156, 0.019970276864648504,
    0.01138259892523031, 0.0062688558113265964, 0.0025134703271832226, 5.079691519382527e-05]
  thermal: 'string B: H, V linear in the label''s CCD temperature (INSTRUMENT_TEMPERATURE B_LEFT_NAV_CCD), least squares over
    the fit labels; the centre''s drift (dc_m_per_degc) regressed on the fitted chain''s centre residuals of the fit labels'
  right_cameras:
    navcam_right_b:
      labels: [NRB_701384494RAD_F0933408NCAM00200M1]
      ccd_temperatures_degc: [-16.0221]
      mount_spread_m: 0.0
      mount_spread_deg: 5.508882304545857e-15
      note: mount = the label pose through the fitted chain at AZIMUTH/ELEVATION-MEASURED; intrinsics the label CAHVOR summed
        4x4 (CahvorCamera.scaled); no thermal model (one temperature)
