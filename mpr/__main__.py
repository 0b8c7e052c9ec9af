"""``python -m mpr``: the same as the ``mpr`` command."""

from mpr.launcher import main

main()
