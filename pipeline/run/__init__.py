"""The run machinery: the keyed staged runner, code keys computed from the source, the workspace (staging,
atomic commits, manifests), the one-writer lock, fault injection, idle work, CPU and memory settings.

May import: ``pipeline.errors``, ``pipeline.files``.
"""
