"""Real flight labels: a rover config fitted to labelled camera poses, mast-control error from requested vs
measured angles, and station archives built from labelled stereo pairs (``mastaim import-labels``).

Real rover data (Curiosity Navcam, SPEC §12)

Cameras are one interface (`pipeline/cameras/model.py`: project with its Jacobian,
unproject, ray origins, scaled) with three models: pinhole (OpenCV K and
distortion), CAHVOR and CAHVORE (`pipeline/cameras/cahvor.py`, JPL's conventions:
pixel (0, 0) the centre of the top-left pixel, C in metres, H and V in pixels;
a label's thermal C/H/V coefficients give the model at a temperature). A rover
config names each camera's `model` and its mast's `pan_joint`/`tilt_joint`, so
`yaw_deg`/`pitch_deg` drive Curiosity's RSM azimuth/elevation the same way as
Zhurong's mast. `pipeline/formats/pds3.py` reads PDS3 labels with pvl (camera model,
RSM angles requested and measured, rover pose in SITE, temperatures; a bad
label is exit 2 naming the keyword). `configs/rovers/msl-curiosity.yaml` was
fitted to the real labels in `../shared/real/msl_navcam` by
`python -m pipeline.tools.labels.fit` (`pipeline/rover/fitting.py`, the fitting module that
`mastaim calibrate` also uses: split by sol, every third sol held back).
`mastaim import-labels` turns a folder of labels into an index and stereo pairs
into station archives that `mastaim run` plans on. Rectification
(`pipeline/stereo/rectify.py`) works for any model (OpenCV's for pinholes).
`benchmarks/bench_real_cameras.py` prints, per camera string and for the fit
and held-back sols, the camera centre, pointing and 2–20 m reprojection
residuals against the labels (about 0.005 mm, 0.0003° and 0.002–0.004 px),
and the requested-versus-measured RSM angles (0.24–0.29° rms, mostly an
offset) that the mast control error (`configs/mast_control/`) comes from.

May import: the core; never ``stages`` or ``pipeline.app``.
"""
