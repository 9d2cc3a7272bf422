"""``python -m evertcal``: the command line."""

from .cli import run

run()
