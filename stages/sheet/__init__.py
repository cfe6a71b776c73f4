"""The sheet and report stages (SPEC §9): the validated command sheet of the day, and its run report.

May import: the core only (never another stage, a tool or the app).
"""
