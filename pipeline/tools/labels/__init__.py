"""Real flight labels: a rover config fitted to labelled camera poses, mast-control error from requested vs
measured angles, and station archives built from labelled stereo pairs (``mastaim import-labels``).

May import: the core; never ``stages`` or ``pipeline.app``.
"""
