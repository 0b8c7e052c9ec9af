"""``python -m mpr``: the same as the ``mpr`` command."""

from mpr.cli import main

main()
