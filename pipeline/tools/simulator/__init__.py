"""Station simulator: synthetic Mars terrain, ray-cast navcam/MSCam images, station archives.

Ground truth for every stage: the terrain, the true rover config and pose are
known, so reconstructions, displacements and commands can be checked.

The sample data

`sample_data/scenario.yaml` defines the sample: a seeded 48 m × 48 m terrain
(2 cm heightfield with gentle slopes, a few decimetres of relief and small
craters; about 1,700 faceted rocks of 5–60 cm as separate meshes; regolith
albedo from dust streaks down to mm-scale grains, band-limited per pixel),
station A with five navcam pairs over its front half, station B after a
~6.5 m drive toward A's out-of-range target with five front pairs and one
look-back pair toward A, and 21 science targets spread in bearing and range
(one hidden behind a rock from A, one picked on a navcam image, one out of
range from A; enough commands for the calibration refinement). The
rendering rover carries small survey errors the planning config does not
know; B's telemetry carries odometry error (7 % of the traverse, ~1–2° in
heading, 0.1° in attitude). `mastaim sample` builds it deterministically
into `sample_data/build/` on first use (only the scenario file is in git).
Frames look down; where they look far, the terrain continues as a coarse far
field to the horizon and the sky above it is a dark featureless band.
Each pixel is one ray through its centre; the regolith's detail textures are mip-mapped and sampled
trilinearly at the pixel's footprint, each coarse texel at the centre of the fine texels it averages, so
that a ground spot stays where it is whatever the range it is seen from (a spot matched across stations
does not slide with the change of mip level between the two views). `render_supersample: 2` in a
scenario averages 2 × 2 rays per pixel over the pixel's area, at 4× the rays; the sample and the
benchmarks keep one ray.

Every other scenario file under `sample_data/` is a scene of its own, built
and cached the same way into `sample_data/build_NAME/`
(`pipeline.tools.simulator.sample.ensure_scene("NAME")`; scripts that build a scene
need the `if __name__ == "__main__":` guard, as the renderer uses worker
processes). `sample_data/dunes.yaml` is a second terrain type for tests and
benchmarks: an 8.5° slope under 0.45 m dunes with sparse large rocks, the
rover pitched 8.6° and rolled −5.8°, eight pairs all around, looking up
enough that the far frames show the horizon and the sky (station A only).

May import: the core only (never ``stages``, another tool or the app).
"""
