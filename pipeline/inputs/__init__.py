"""What a user hands in, validated: the station archive, targets, settings, the physical bounds of every
number, the rover configs' folder, the workspace's target catalogue.

May import: ``pipeline.errors``, ``pipeline.files``, ``pipeline.geometry``.
"""
