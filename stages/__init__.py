"""mastaim stages: one package per pipeline stage.

Each stage is a package of its own and may import the core (``pipeline.*`` below ``app`` and ``tools``), never
another stage, a tool or the app; ``pipeline/app/day.py`` wires them.
"""
