"""``python -m gearjax``: the ``gearjax`` command line."""

from ._io.cli import run

run()
