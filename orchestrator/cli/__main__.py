"""``python -m commflock.orchestrator.cli``: the command line."""

import sys

from commflock.orchestrator.cli import main

sys.exit(main())
