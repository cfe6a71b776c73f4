"""The station's features (stage ``features``, after ``stereo``): SIFT keypoints of every navcam pair's left
image with their descriptors and, through the pair's own stereo, their rectified (u, v, d) and 3-D points in
the ``rover`` frame with their sigmas (``pipeline.products.features``), kept as a product of the station's
workspace (``WS/stages/features/``: ``features_<pair>.npz`` and the index ``features.json``).

Computed once per station: the displacement to the next station reads this product of both stations
instead of extracting again (a previous workspace without it, or made with other extraction parameters,
has its features extracted by the displacement as before).  The pairs are computed on this process and a
second one when a CPU is free (``MASTAIM_DISPLACEMENT_WORKERS``).

May import: the core only (never another stage, a tool or the app).
"""
