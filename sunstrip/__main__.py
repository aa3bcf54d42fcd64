"""``python -m sunstrip``: the ``sunstrip`` program (:mod:`sunstrip.entry`)."""

from sunstrip.entry import main

main()
