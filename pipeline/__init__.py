"""mastaim shared core: frames, rover model, cameras, config, sheets, CLI."""

__version__ = "0.1.0"
