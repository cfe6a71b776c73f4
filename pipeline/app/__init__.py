"""The top of the program: the CLI (``cli``), the planning day wired in one place (``day``), replay, the demo,
ad-hoc aiming and picking, rendering for people, and the picking page (``server``).

May import: everything (stages, tools, the core); nothing imports it.
"""
