"""``python -m covpath.cli``: the ``covpath`` command."""

from covpath.cli import run

run()
