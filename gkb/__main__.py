"""``python -m gkb`` is the ``gkb`` command."""

from gkb.app import main

main()
