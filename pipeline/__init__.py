"""mastaim shared core: frames, rover model, cameras, config, sheets, CLI."""

from .memory import keep_freed_memory

__version__ = "0.1.0"

keep_freed_memory()  # before the first large array (see pipeline/memory.py)
