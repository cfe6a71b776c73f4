"""``python -m pipeline.app.cli``: the ``mastaim`` command."""

from . import main

main()
