"""``python -m spheremap``: the command line (see :mod:`spheremap.cli`)."""

from spheremap.cli import main

raise SystemExit(main())
