"""``python -m oslecs``: the command line."""

from .cli import main

raise SystemExit(main())
