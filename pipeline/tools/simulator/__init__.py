"""Station simulator: synthetic Mars terrain, ray-cast navcam/MSCam images, station archives.

Ground truth for every stage: the terrain, the true rover config and pose are
known, so reconstructions, displacements and commands can be checked.

May import: the core only (never ``stages``, another tool or the app).
"""
