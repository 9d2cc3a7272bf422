"""``python -m evertcal``: the command line."""

from .cli import main

raise SystemExit(main())
