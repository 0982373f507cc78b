"""`python -m activescale.cli`: the console script."""

from activescale.cli import run

run()
