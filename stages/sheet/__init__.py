"""The sheet and report stages (SPEC §9): the validated command sheet of the day, and its run report.

The run report

`WS/stages/report/report.md` says in words what each picture shows.
`dom_targets.png` and `hillshade.png` are maps in site metres (east right,
north up, in the frame the DEM was built in) with a scale bar, a north arrow
and a legend: the rover's origin and heading, each commanded target with its
ROI block footprint on the DEM, hand-overs from the previous station (magenta),
each refused target with its check (red X), and the advised drive spot of an
out-of-range target (orange star, heading arrow, dashed drive line). Nodata is
striped pale blue, never a grey that could pass for dark ground.
`mscam_ID_figure.png` is the predicted MSCam view of each command (of the first 20;
a day of more lists the others, which the picking page renders on demand) (rebuilt
DEM + DOM, never truth) on MSCam pixel axes with the 64 ROI windows numbered,
the block outlined, the aim point, the predicted target with its 3σ, and a title
with target, yaw/pitch and range; `mscam_ID.png` is the plain 1/4-scale view
the picking page shows. `benchmarks/bench_report.py` times the stage on the
sample.

May import: the core only (never another stage, a tool or the app).
"""
