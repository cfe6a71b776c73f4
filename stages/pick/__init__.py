"""Picking targets (SPEC §1 step 3): by DOM pixel, site coordinates, navcam pixel or targets file."""
