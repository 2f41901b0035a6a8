"""``python -m commflock``: the ``commflock`` command line."""

from commflock.orchestrator.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
