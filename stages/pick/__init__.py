"""Picking targets (SPEC §1 step 3): by DOM pixel, site coordinates, navcam pixel or targets file.

How a target is picked

A target is picked on the station's DEM (height interpolated), judged by the
measured support around it: within its footprint (`pick.footprint_m`, 4 cm;
or the DEM's resolution there; or two navcam pixel footprints on the ground,
the level-ground slant² / (f·h), less on a slope facing the navcams: the reach
of a 5-px SGBM block either side of its centre, about 10 cm at 14 m, so a gap
that narrow is the far field's sampling, not a hole) at least 30 % of the DEM
cells must be measured and the height σ must be below 10 cm, so a filled cell between measured ones is pickable while an
occlusion shadow is refused, the refusal stating the support found and the
nearest measured point (`--force` takes any DEM height). The accepted spot's
height then comes from the stereo points themselves, the median of those
within 1 cm of it (or one navcam pixel footprint; the nearest 8 where fewer
are that close), not from the gridded DEM, whose fit kernel rounds a rock's
top off (`pick.stereo_height`, `stereo_radius_m`, `stereo_min_points`;
`benchmarks/bench_terrain.py` prints both against the truth). A spot with
too few points of its own at a crest of the navcams' view (a rock's top
seen against the ground behind it: the stereo stage drops the band around
that occlusion edge, and the nearest points lie lower down the rock's face)
takes instead the height of the crest's own ray over it: the ray through
the dropped band's middle row, which grazes the rock's outline and bounds
the spot's height from above (a flat top is the grazing point; a rounded
one lies a few millimetres under it). It applies where the spot's image
lies on the band's near half or at most
`pick.crest_reach_px` (5, one SGBM block) rows below it, behind the band's
first match on the rock's face by at most `pick.crest_depth_m` (6 cm; not
ground far behind a fold or in a rock's shadow, nor in front of a ridge),
and where the ray is at most `pick.crest_raise_m` (12 mm) above the points
(the stereo's loss at a crest, not a ridge of the ground). By navcam pixel it
goes through that pair's disparity, on the clicked pixel's own ray; where the
clicked pixel has none and the pixels within `pick.navcam_snap_px` hold two
surfaces (an occlusion edge), the nearer one: a click on a rock's crest means
the rock, not the ground behind it; by coordinates as given.

May import: the core only (never another stage, a tool or the app).
"""
