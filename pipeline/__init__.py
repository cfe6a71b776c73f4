"""mastaim: the core (``geometry``, ``cameras``, ``rover``, ``pointing``, ``inputs``, ``products``, ``formats``,
``run``), the offline ``tools`` and the ``app`` on top; the day's stages are the sibling package ``stages``.

Importing it has no side effects: the process-wide allocator setting
(:func:`pipeline.run.memory.keep_freed_memory`) is made by the entry points that want it (the CLI's ``main``,
the worker processes the pipeline spawns, the test and benchmark processes).
"""

__version__ = "0.1.0"
