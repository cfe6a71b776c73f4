"""The rover: its config contract, the kinematic model built from it (frames, cameras, mast joints), the
config's parts a stage reads, and fitting the config's survey parameters to observations.

May import: ``pipeline.errors``, ``files``, ``run``, ``geometry``, ``cameras``, ``inputs``.
"""
