"""Picking targets (SPEC §1 step 3): by DOM pixel, site coordinates, navcam pixel or targets file.

May import: the core only (never another stage, a tool or the app).
"""
