"""Offline tools beside the day, never part of it: the station simulator, calibration from returned frames,
Monte Carlo error analysis, flight-label fitting and import.

May import: the core (``pipeline.*`` below ``app``); never ``stages`` or ``pipeline.app``.
"""
