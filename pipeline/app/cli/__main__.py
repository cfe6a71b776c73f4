"""``python -m pipeline.app.cli``: the ``mastaim`` command."""

from . import main

if __name__ == "__main__":  # imported (e.g. by .ci/compile-imports), it does nothing
    main()
