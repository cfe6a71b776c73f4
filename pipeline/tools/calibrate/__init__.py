"""Calibration refinement from returned MSCam frames (SPEC §13), an offline tool like the simulator.

``register``: the predicted view of a command (DEM + DOM) registered against its frame, with a
quality gate; ``observations``: a workspace's commands and frames -> pixel observations;
``calibrate``: the fit of the rover's survey parameters and the calibrated config it writes.
Imports the core only.
"""
