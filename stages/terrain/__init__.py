"""Terrain (SPEC §6): navcam stereo -> site point cloud -> DEM and DOM on a grid.

May import: the core only (never another stage, a tool or the app).
"""
