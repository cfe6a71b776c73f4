"""Stereo geometry of a camera pair: rectification from the camera models, rectified pixel + disparity ->
3-D point with its sigma, the stored disparity's codec.

May import: ``pipeline.errors``, ``pipeline.geometry``, ``pipeline.cameras``.
"""
