"""What a run makes and what passes between stages: typed load/save of every artifact of a workspace, the
terrain products, typed results, the command sheet, provenance, returned MSCam frames, the run context.

May import: any core package (not ``stages``, ``tools``, ``app``).
"""
