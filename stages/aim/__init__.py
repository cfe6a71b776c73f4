"""The aim stage (SPEC §4, §11): visibility over the DEM, the mast solution and its predicted error per target.

May import: the core only (never another stage, a tool or the app).
"""
