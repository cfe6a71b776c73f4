"""How the program reads and writes one file: the strict loader every YAML/JSON input goes through, atomic
writes, the rules of where output may go (SPEC §10), file digests.

May import: ``pipeline.errors`` only.
"""
