"""``python -m granpde``: the command line (see :mod:`granpde.cli`)."""

from .cli import main

raise SystemExit(main())
