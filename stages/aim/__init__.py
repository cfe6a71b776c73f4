"""The aim stage (SPEC §4, §11): visibility over the DEM, the mast solution and its predicted error per target.

Same-station aim, visibility and drive advice

A picked target's location sigma comes from the DEM's σz. Inside its allowed MSCam range it is aimed at
this station (same-station flow) after a line-of-sight check from the MSCam
over the DEM, judged against the DEM's σz and the target's σ along the ray (a
blocked line reports how much of it is blocked by how much and names the
blocker by its real height and place). A target whose own spot has no DEM
lies in ground the navcams did not see (the pick may still snap to ground
they saw beside it): the line's last stretch without DEM is taken as high as
the last measured sample before it, the crest casting that shadow, and a ray
passing below it is refused as unconfirmed (the MSCam sits beside the
navcams and may not see past the crest they saw past); outside, it is refused with advice on where to drive (a place
on the DEM, gentle enough to drive, from which it is in range and visible),
as text and as the refusal's `suggested_pose` in the sheet (rover origin and
heading in the sheet's site frame, the same origin in the current rover frame,
drive distance, MSCam range, ground slope and roughness).

May import: the core only (never another stage, a tool or the app).
"""
