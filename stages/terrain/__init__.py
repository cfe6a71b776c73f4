"""Terrain (SPEC §6): navcam stereo -> site point cloud -> DEM and DOM on a grid."""
