"""Geometry without cameras: rotations and transforms (``T_a_b`` maps b to a), vectorised kinematic chains,
the MSCam ROI window grid, the ground (the rover resting on a DEM, the ground two views share).

May import: ``pipeline.errors`` only.
"""
