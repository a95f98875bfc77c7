"""Run the drystack command line: ``python -m drystack``."""

from drystack.cli import main

raise SystemExit(main())
