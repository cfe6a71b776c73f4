"""Terrain (SPEC §6): navcam stereo -> site point cloud -> DEM and DOM on a grid.

How the terrain is built

Terrain (`stages/terrain/`): rectification from the rover model's navcam
intrinsics and right-from-left pose; OpenCV SGBM (3-way, 1/16-px disparity,
left-right check) run twice, on the pair and on the pair turned upside down,
the two passes averaged where they agree within 1 px (SGBM's paths all run
downward, which biases the ground's disparity low by 0.1–0.25 px, i.e. a DEM
low by millimetres near and centimetres far; the upside-down pass cancels it);
the sub-pixel part refined by one windowed Lucas-Kanade step on the rectified
pair (`subpixel.py`: SGBM's own sub-pixel step locks to whole pixels, which
terraced the far field's DEM);
the search starts at disparity 0, so the far field out to the horizon is
matched where it is (then cut at 20 m) instead of being forced into a nearer
disparity; matches in featureless windows (the sky), touching the images'
edges, or in the band SGBM's windows fatten around a near object's outline
(occlusion edges) are dropped. Those were the spikes: sky and horizon matches
of a pair landing ~2 m above its own near field, and points floating just
beyond rocks. Pairs are matched side by side on both cores. Triangulation with
per-point σz = z²·σd/(f·B), thinned to the pixel footprint; each pair through
the mast kinematics at its capture angles and the telemetry pose into `site`;
2-cm voxel means on the site grid (one sort of the voxel keys and sums per
voxel: the voxels and means of open3d's `voxel_down_sample(reduction="mean")`,
pinned by a test against it; the cloud stage in `bench_terrain.py` 1.1 s against
2.7 s with open3d's call on the sample, 1.8 s against 5.3 s on dunes; statistical
outlier removal is available, `terrain.cloud.sor_neighbors`, off by default: the
edges are cut at the source). The DEM is range-adaptive: each 2-cm node is a
local plane fit to the points around it, with the finest Gaussian kernel
(2, 4 or 8 cm) that has enough points on all sides and that the pixel
footprint there allows, so the far field is measured in every cell while the
near field keeps its detail. A fit wider than the finest must fit its points
as one plane (weighted RMS residual ≤ `terrain.grid.max_misfit`, 2, times
their σ): one that straddles a step, such as a rock's occluding edge, is
refused for measuring and for filling, so the ground behind a rock is never
given a height between the two levels. Nodes without such support within 10 cm
of measured ones are filled (`filled.tif`), their σz growing with the distance
to the data; wider gaps (occlusion shadows) stay nodata. Every node's σz
(`sigma_z.tif`) is the points' stereo σ combined with the fit's residual.

One convention for the cloud and the DEM: **x east, y north, z up, metres of
the site frame** (site NED (n, e, d) is (y, x, −z)). GeoTIFFs are north-up
with x = east, y = north (tag `frame=site`); the cloud `stages/cloud/cloud.ply`
is a binary PLY written and read through open3d's tensor I/O, with the axes
stated in its header comment, grey as red = green = blue, and `sigma_z` (m) as
a float scalar field (CloudCompare shows it as a scalar field).
`benchmarks/bench_terrain.py` compares both the sample and the dunes scene
with their truth.

May import: the core only (never another stage, a tool or the app).
"""
