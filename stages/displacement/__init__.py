"""Cross-station displacement (SPEC §7): the rover's motion between two stations from shared features.

May import: the core only (never another stage, a tool or the app).
"""
