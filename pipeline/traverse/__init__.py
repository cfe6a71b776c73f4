"""The traverse: the ordered chain of a mission's station workspaces as one record (SPEC §15) -- every
station's pose with its 6x6 covariance in a named site frame, the site frames and the links between them
(coordinates move between frames only through the links), the catalogued targets, the odometry and
registration edges, and the pose graph that solves them (GTSAM, behind :mod:`.graph` alone).

May import: any core package below products and products (not ``stages``, ``tools``, ``app``).
"""
